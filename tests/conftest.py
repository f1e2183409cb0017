"""Test-session set-up.

One BLAS thread per process, as the ``mpm`` command sets too: the regressions
here are small, and threaded BLAS on a 2-core machine was measured 10-50x
slower.  Set before numpy is first imported; an explicit setting wins.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
