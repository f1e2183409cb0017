"""mpm-testbed: find which channels of an MPC's model no longer match the plant, and which parameter changed.

The project's packages live under this one import namespace, so installing it never shadows another
distribution (PyPI's ``identify``, for one):

- :mod:`mpm_testbed.sim` -- plant models, exact discretisation, plant stepping, signals, closed loop;
- :mod:`mpm_testbed.mpc` -- linear MPC on the control model, solved by OSQP;
- :mod:`mpm_testbed.identify` -- Markov parameters from closed-loop ``(r, u, y)`` arrays;
- :mod:`mpm_testbed.diagnose` -- the mismatch indices, significance and verdicts;
- :mod:`mpm_testbed.scenarios` -- TOML scenarios, Monte Carlo studies, recorded data and the ``mpm`` CLI.

Subpackages are imported on first use, so ``import mpm_testbed`` stays cheap.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("mpm-testbed")
except PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

from ._warnings import EstimateWarning, FloorCacheWarning, MPMWarning, RecordWarning

__all__ = ["EstimateWarning", "FloorCacheWarning", "MPMWarning", "RecordWarning", "__version__"]
