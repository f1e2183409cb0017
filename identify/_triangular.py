"""The inverse of an upper-triangular matrix, blocked so that most of the work is matrix products.

The marginal-likelihood gradient (:mod:`identify._tc`) needs the band of ``P^{-1} = U^{-1} U^{-T}``
at every evaluation, i.e. ``U^{-1}`` for a factor of a few hundred columns.  Splitting
``U = [[U11, U12], [0, U22]]`` gives

    U^{-1} = [[V1, -V1 U12 V2], [0, V2]],   V1 = U11^{-1},  V2 = U22^{-1},

two half-size inverses (recursively) and two triangular products (``dtrmm``).

Notes
-----
LAPACK's ``dtrtri`` as shipped with numpy/scipy's OpenBLAS runs well below the speed
of a matrix product at these sizes; the split leaves the bulk of the work to
``dtrmm``.  The result agrees with ``dtrtri`` to rounding (the same operations,
re-associated); it is what LAPACK's own blocked ``dtrtri`` does.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.blas import dtrmm
from scipy.linalg.lapack import dtrtri

__all__ = ["inv_upper"]

# Below this size dtrtri itself is as fast as the split.
LEAF = 96


def inv_upper(U: np.ndarray, leaf: int = LEAF) -> tuple[np.ndarray, int]:
    """``(U^{-1}, info)`` for upper-triangular ``U``, as ``dtrtri(U, lower=0)``.

    Only the upper triangle of ``U`` is read; as with ``dtrtri``, the strict lower part
    of the result is not zeroed (it holds ``U``'s within the diagonal blocks), so pass a
    clean factor (``dpotrf(..., clean=1)``) where the whole array is used.  ``info`` as
    LAPACK's: 0, or the 1-based index of the first zero on the diagonal (the returned
    array is then not the inverse).  The result is a new Fortran-ordered array; ``U`` is
    not modified.
    """
    n = U.shape[0]
    if n <= leaf:
        V, info = dtrtri(U, lower=0)
        return V, int(info)
    h = n // 2
    V1, info = inv_upper(U[:h, :h], leaf)
    if info:
        return V1, info
    V2, info = inv_upper(U[h:, h:], leaf)
    if info:
        return V2, h + info
    V = np.zeros((n, n), order="F")
    V[:h, :h] = V1
    V[h:, h:] = V2
    V[:h, h:] = dtrmm(1.0, V2, dtrmm(-1.0, V1, U[:h, h:]), side=1)  # -V1 U12 V2
    return V, 0
