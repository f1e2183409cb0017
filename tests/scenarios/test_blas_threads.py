"""One BLAS thread for in-process runs, restored afterwards (the bits of a pinned worker)."""

from __future__ import annotations

import os

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from mpm_testbed.scenarios.montecarlo.executors import BLAS_VARIABLES, single_blas_thread_here


def _blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_single_blas_thread_here_limits_the_loaded_blas_and_restores_it():
    np.ones((2, 2)) @ np.ones((2, 2))  # numpy's BLAS is loaded
    assert _blas_threads(), "numpy's BLAS is not visible to threadpoolctl"
    with threadpool_limits(limits=2, user_api="blas"):
        before, env = _blas_threads(), {k: os.environ.get(k) for k in BLAS_VARIABLES}
        with single_blas_thread_here():
            assert _blas_threads() == [1] * len(before)
            assert all(os.environ[k] == "1" for k in BLAS_VARIABLES)
        assert _blas_threads() == before
        assert {k: os.environ.get(k) for k in BLAS_VARIABLES} == env
