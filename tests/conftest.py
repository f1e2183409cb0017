"""Test-session set-up.

One BLAS thread per process, as the ``mpm`` command sets too: the regressions
here are small, and threaded BLAS on a 2-core machine was measured 10-50x
slower.  Set before numpy is first imported; an explicit setting wins.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def _session_floor_cache(tmp_path_factory):
    """A floor cache for the fixtures of wider scope too (they run before a test's own fixtures):
    no ``mpm run`` of the tests ever writes to the user's cache."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MPM_FLOOR_CACHE", str(tmp_path_factory.mktemp("session-floors")))
        yield


@pytest.fixture(autouse=True)
def _own_floor_cache(tmp_path_factory, monkeypatch):
    """Every test's ``mpm run`` keeps its noise floors in a directory of its own, never the user's
    cache (nor another test's: a test that patches the estimator must not get a floor from before)."""
    monkeypatch.setenv("MPM_FLOOR_CACHE", str(tmp_path_factory.mktemp("floors")))
