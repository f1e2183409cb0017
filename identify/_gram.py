"""Lag cross-product matrices: ``H'H`` and ``H'y`` of lagged regressors without forming ``H``.

The "fir" structure of :mod:`identify.kernel` (and its VARX order search and
stage 1) regresses on lagged copies of a few signals.  Their Gram matrices follow
from lag cross-products (:func:`lag_gram`) in O(samples log samples + lags²)
instead of O(samples lags²), and :func:`gram_parts` turns them into the
``(R, Z, E'E)`` a QR factor of the explicit regressor would give - or reports that
the Gram route is too inexact (the caller then QR-factors, :func:`qr_parts`).
"""

from __future__ import annotations

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft
from scipy.linalg import LinAlgError, cholesky, qr, solve_triangular

__all__ = ["GRAM_TOL", "lag_gram", "gram_parts", "qr_parts"]

# The Gram route computes the residual outside the regressors as y'y - z'z; it is
# used only while that cancellation costs less than this relative accuracy
# (~ eps cond(R)² z'z / residual), else - noise-free data, near-collinear
# regressors - the explicit regressor is QR-factored as before.
GRAM_TOL = 1e-8


def qr_parts(X: np.ndarray, Y: np.ndarray):
    """``(R, Z, E'E diagonal)`` of ``X = QR``: ``Z = Q'Y``, ``E = Y - QZ``.

    Parameters
    ----------
    X : (rows, n) ndarray
    Y : (rows, p) ndarray

    Returns
    -------
    R : (n, n) ndarray
    Z : (n, p) ndarray
    ee : (p,) ndarray
    """
    Q, R = qr(X, mode="economic", check_finite=False)
    Z = Q.T @ Y
    E = Y - Q @ Z
    return R, Z, np.einsum("ti,ti->i", E, E)


def lag_gram(s: np.ndarray, lags: int, start: int, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``H'H`` and ``H'y`` for the lagged regressor ``H = past(s, lags, start, samples)``, without ``H``.

    ``C[k, l] = Σ_{t=start}^{n-1} s[t-k] s[t-l]`` obeys
    ``C[k+1, l+1] = C[k, l] + s[start-1-k] s[start-1-l] - s[n-1-k] s[n-1-l]``: the
    first block row (and ``H'y``) by FFT correlation, the rest by sums along the
    diagonals - O(samples log samples + lags² m²) instead of O(samples lags² m²).
    A stack of ``q`` signals gives the sums ``Σ_i H_i'H_i`` and ``Σ_i H_i'y_i`` (the
    Gram of equations stacked one below the other) with one recursion.

    Parameters
    ----------
    s : (samples, m) or (q, samples, m) ndarray
    lags : int
    start : int
        First row ``t`` of ``H`` (``start >= lags``).
    y : (samples - start, p) or (q, samples - start, p) ndarray
        Targets on the rows ``t = start .. samples-1`` (one set per signal of the stack).

    Returns
    -------
    G : (lags * m, lags * m) ndarray
        Lag-major (the column order of :func:`identify.hankel.past`).
    Hy : (lags * m, p) ndarray
    """
    if s.ndim == 2:
        s, y = s[None], y[None]
    q, n, m = s.shape
    size = next_fast_len(n + lags, real=True)
    # correlation partners on the rows t >= start: s[t-1] (the first block row), then y[t]
    partner = np.zeros((q, n, m + y.shape[2]))
    partner[:, start:, :m] = s[:, start - 1 : n - 1]
    partner[:, start:, m:] = y
    spec = np.einsum("qfa,qfj->faj", np.conj(rfft(s, size, axis=1)), rfft(partner, size, axis=1))
    corr = irfft(spec, size, axis=0)[1 : lags + 1]  # corr[k-1, a, j] = Σ_i Σ_t s_i[t-k, a] partner_i[t, j]
    first = corr[:, :, :m]  # C[k, 1][a, b]
    C = np.empty((lags, m, lags, m))
    C[:, :, 0, :] = first
    C[0] = first.transpose(2, 0, 1)
    # α⊗α - β⊗β summed over the stack: columns [α_1 .. α_q, β_1 .. β_q]
    alpha, beta = s[:, start - 2 :: -1][:, : lags - 1], s[:, n - 2 :: -1][:, : lags - 1]
    ab = np.concatenate([alpha.reshape(q, -1), beta.reshape(q, -1)]).T
    sign = np.repeat([1.0, -1.0], q)
    step = (ab @ (ab * sign).T).reshape(lags - 1, m, lags - 1, m)
    for k in range(lags - 1):
        np.add(C[k, :, :-1, :], step[k], out=C[k + 1, :, 1:, :])
    return C.reshape(lags * m, lags * m), corr[:, :, m:].reshape(lags * m, -1)


def gram_parts(G: np.ndarray, B: np.ndarray, YY: np.ndarray):
    """``(R, Z, E'E)`` as :func:`qr_parts` would give them from ``X'X, X'Y, Y'Y``; None if inexact.

    Parameters
    ----------
    G : (n, n) ndarray
        ``X'X``.
    B : (n, p) ndarray
        ``X'Y``.
    YY : (p, p) ndarray
        ``Y'Y``.

    Returns
    -------
    (R, Z, E'E) or None
        ``R (n, n)`` upper triangular with ``R'R = G``, ``Z = R^{-T} B (n, p)``,
        ``E'E = Y'Y - Z'Z (p, p)`` (the full matrix, not only its diagonal);
        None where ``G`` is not positive definite or the cancellation in
        ``E'E`` costs more than ``GRAM_TOL``.
    """
    try:
        R = cholesky(G, lower=False, check_finite=False)
    except LinAlgError:
        return None
    Z = solve_triangular(R, B, trans="T", check_finite=False)
    EE = YY - Z.T @ Z
    d = np.abs(np.diag(R))
    err = np.finfo(float).eps * (d.max() / d.min()) ** 2 * np.einsum("ij,ij->j", Z, Z)
    return (R, Z, EE) if np.all(err <= GRAM_TOL * np.diag(EE)) else None
