"""Significance levels I of a signature against its nominal value (Section 4.3, Eq. 19)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DiagnoseError

__all__ = ["significance"]


def significance(x: ArrayLike, x0: ArrayLike) -> NDArray[np.float64]:
    """Normalised significance level ``I = (|x| - |x0|) / (|x| + |x0|)``, with 0/0 = 0.

    Eq. (19) as printed omits the absolute values, but only this form keeps
    I in [-1, 1] for negative α, β and reproduces the levels quoted in
    Section 5 (e.g. Table 2 against Table 1: I^η11 = 29 %, I^α11 = 75 %).
    I > 0 means x is larger in magnitude than its nominal value; it is
    antisymmetric, ``I(x, x0) = -I(x0, x)``.

    Parameters
    ----------
    x, x0 : array_like
        Monitored and nominal values of one signature, broadcastable, finite.

    Returns
    -------
    I : ndarray
        The broadcast shape of ``x`` and ``x0``, in [-1, 1].

    Raises
    ------
    DiagnoseError
        An entry is not finite, or the shapes do not broadcast.

    Examples
    --------
    >>> round(float(significance(0.1456, 0.0793)), 4)
    0.2948
    """
    try:
        a = np.abs(np.asarray(x, dtype=float))
        b = np.abs(np.asarray(x0, dtype=float))
        a, b = np.broadcast_arrays(a, b)
    except (TypeError, ValueError) as exc:
        raise DiagnoseError(f"significance: x and x0 must be broadcastable numeric arrays ({exc})") from None
    for name, v in (("x", a), ("x0", b)):
        if not np.all(np.isfinite(v)):
            raise DiagnoseError(
                f"significance: {name} contains {v[~np.isfinite(v)][0]}; values must be finite"
            )
    total = a + b
    return np.where(total > 0, (a - b) / np.where(total > 0, total, 1.0), 0.0)
