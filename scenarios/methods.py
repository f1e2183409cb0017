"""Which identification method a scenario or model file runs: named, or the default for its model.

One entry point, :func:`choose_method`, for a file's ``[identification] method`` and for ``--method``:
the name must be a known method (or ``package.module:function``), ``foptd`` needs an FOPTD model and
no measured disturbances, and a file that names none gets :func:`default_method`.
"""

from __future__ import annotations

import re

import numpy as np

from mpm_testbed import sim

from .errors import ScenarioError
from .toml_io import show

__all__ = ["FOPTD_DEFAULT_CHANNELS", "choose_method", "default_method"]

# The most present channels an FOPTD model may have for foptd to be its default estimator.  The joint
# fit's cost per step grows with samples x outputs x (3 x channels)^2 (an estimate of 3000 samples on
# one core: 1.4 s at 5x3, 7 s at 8x8, 11 s at 10x10, against kernel's 3 s at 10x10), so beyond 8x8
# the default is kernel; either can be named at any size.
FOPTD_DEFAULT_CHANNELS = 64


def default_method(model, *, measured: bool = False) -> str:
    """The identification method of a scenario or model file that names none.

    ``"foptd"`` for an FOPTD matrix of at most :data:`FOPTD_DEFAULT_CHANNELS` present channels: it
    refits the model's own structure and comes close to the Cramér-Rao bound of the record
    (``benchmarks/oracle_bound.py``), where the structure-free ``kernel`` loses most on plants whose
    inputs the MPC moves together.  ``"kernel"`` for other channel kinds (foptd has no structure to
    fit), for larger FOPTD plants (its cost) and for records with ``measured`` disturbances (foptd
    has no structure for them)."""
    small = isinstance(model, sim.FOPTDModel) and int(np.count_nonzero(model.gain)) <= FOPTD_DEFAULT_CHANNELS
    return "foptd" if small and not measured else "kernel"


def choose_method(where: str, value, model, *, measured: bool = False) -> str:
    """The method ``value`` names (None: :func:`default_method`), checked against ``model`` and
    whether the record has ``measured`` disturbances; ScenarioError naming ``where`` otherwise."""
    from mpm_testbed.identify import METHODS

    if value is None:
        return default_method(model, measured=measured)
    if not isinstance(value, str) or not (value in METHODS or re.fullmatch(r"[\w.]+:\w+", value)):
        raise ScenarioError(
            f"{where}: unknown method {show(value)}; use one of {', '.join(METHODS)}"
            " or package.module:function"
        )
    if value == "foptd" and not isinstance(model, sim.FOPTDModel):
        raise ScenarioError(
            f"{where} = 'foptd' refits FOPTD channels and needs an FOPTD model ([model] gain,"
            " time_constant, delay); this model has other channel kinds: use 'kernel'"
        )
    if value == "foptd" and measured:
        raise ScenarioError(
            f"{where} = 'foptd' does not take measured disturbances ([columns] measured); use 'kernel',"
            " or drop the measured columns"
        )
    return value
