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

from .hankel import past

__all__ = [
    "GRAM_TOL",
    "BLOCK_ENTRIES",
    "LONG_RECORD",
    "is_long",
    "block_rows",
    "past_blocks",
    "lag_gram",
    "gram_parts",
    "qr_parts",
    "qr_parts_blocked",
]

# The Gram route computes the residual outside the regressors as y'y - z'z; it is
# used only while that cancellation costs less than this relative accuracy
# (~ eps cond(R)² z'z / residual), else - noise-free data, near-collinear
# regressors - the explicit regressor is QR-factored as before.
GRAM_TOL = 1e-8
# The blocked routes (``blocked=True``, :func:`qr_parts_blocked`) hold one block of
# about this many regressor entries at a time, whatever the record length.
BLOCK_ENTRIES = 262_144
# Records longer than this many samples take the blocked routes: Gram matrices,
# QR fallbacks and filtered signals accumulated over blocks of rows, so the extra
# memory is O(samples x channels) instead of O(samples x regressors).  Shorter
# records keep the FFT lag Gram and the one-piece QR (the same results up to rounding).
LONG_RECORD = 20_000


def is_long(samples: int) -> bool:
    """True where a record of ``samples`` takes the blocked routes (``LONG_RECORD``)."""
    return samples > LONG_RECORD


def block_rows(width: int) -> int:
    """Rows per block of a ``width``-column regressor so one block holds about ``BLOCK_ENTRIES`` entries."""
    return max(BLOCK_ENTRIES // max(width, 1), 1)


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


def past_blocks(x: np.ndarray, lags: int, start: int, stop: int, Y: np.ndarray):
    """Row blocks ``(past(x, lags, a, b), Y[a - start : b - start])`` covering rows ``start .. stop-1``."""
    step = block_rows(lags * x.shape[1])
    for a in range(start, stop, step):
        b = min(a + step, stop)
        yield past(x, lags, a, b), Y[a - start : b - start]


def qr_parts_blocked(blocks, n: int):
    """``(R, Z, E'E)`` of :func:`qr_parts` from row blocks of ``X`` and ``Y``, never the whole ``X``.

    The triangular factor of ``[X | Y]`` is updated one block of rows at a time
    (the QR of the previous factor stacked on the next block): its leading
    ``n x n`` block is ``R``, the block beside it ``Z = Q'Y`` and the trailing
    block ``T`` has ``T'T = E'E``.  Memory is one block plus the factor; the
    result equals the QR of the stacked rows up to rounding (and the signs of
    ``R``'s rows, which no caller depends on).

    Parameters
    ----------
    blocks : iterable of ((rows_b, n) ndarray, (rows_b, p) ndarray)
        The row blocks of ``X`` and ``Y``, in any order (the factor does not depend on it).
    n : int
        Columns of ``X``.

    Returns
    -------
    R : (n, n) ndarray
    Z : (n, p) ndarray
    EE : (p, p) ndarray
        The full residual cross-product (not only its diagonal).
    """
    acc = None
    for X, Y in blocks:
        M = np.hstack([X, Y])
        if acc is not None:
            M = np.vstack([acc, M])
        acc = qr(M, mode="r", check_finite=False)[0][: min(M.shape)]
    if acc is None:
        raise ValueError("qr_parts_blocked: no row blocks")  # an internal error: callers give rows
    T = acc[n:, n:]
    return acc[:n, :n], acc[:n, n:], T.T @ T


def _corr_blocked(s: np.ndarray, lags: int, start: int, y: np.ndarray) -> np.ndarray:
    """The first block row and ``H'y`` of :func:`lag_gram` by direct sums over blocks of rows.

    ``corr[k-1, a, j] = Σ_i Σ_t s_i[t-k, a] partner_i[t, j]`` with the same
    partners as the FFT route; one block of the lagged regressor at a time.
    """
    q, n, m = s.shape
    p = y.shape[2]
    corr = np.zeros((lags * m, m + p))
    step = block_rows(lags * m)
    for a in range(start, n, step):
        b = min(a + step, n)
        for i in range(q):
            H = past(s[i], lags, a, b)
            corr += H.T @ np.hstack([s[i, a - 1 : b - 1], y[i, a - start : b - start]])
    return corr.reshape(lags, m, m + p)


def lag_gram(
    s: np.ndarray, lags: int, start: int, y: np.ndarray, blocked: bool = False
) -> tuple[np.ndarray, np.ndarray]:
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
    blocked : bool
        Sum the first block row and ``H'y`` directly over blocks of rows instead of
        by FFT: memory independent of the record length (the FFT route holds
        ``samples x m x (m + p)`` spectra), equal up to rounding.

    Returns
    -------
    G : (lags * m, lags * m) ndarray
        Lag-major (the column order of :func:`identify.hankel.past`).
    Hy : (lags * m, p) ndarray
    """
    if s.ndim == 2:
        s, y = s[None], y[None]
    q, n, m = s.shape
    if blocked:
        corr = _corr_blocked(s, lags, start, y)
    else:
        size = next_fast_len(n + lags, real=True)
        # correlation partners on the rows t >= start: s[t-1] (the first block row), then y[t]
        partner = np.zeros((q, n, m + y.shape[2]))
        partner[:, start:, :m] = s[:, start - 1 : n - 1]
        partner[:, start:, m:] = y
        spec = np.einsum("qfa,qfj->faj", np.conj(rfft(s, size, axis=1)), rfft(partner, size, axis=1))
        # corr[k-1, a, j] = Σ_i Σ_t s_i[t-k, a] partner_i[t, j]
        corr = irfft(spec, size, axis=0)[1 : lags + 1]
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
