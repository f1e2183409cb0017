"""From a VARX predictor to the plant's Markov parameters, with linearised standard errors.

A VARX ``y_t = Σ_{k=1}^{n} A_k y_{t-k} + Σ_{k=1}^{n} B_k u_{t-k} + e_t`` is the
one-step predictor of the plant in innovation form; its deterministic part is
``G(q) = (I - A(q))^{-1} B(q)``, whose Markov parameters obey

    h_k = B_k + Σ_{i=1}^{min(k-1, n)} A_i h_{k-i}       (B_k = 0 for k > n).

Parameters are stored as ``theta`` of shape ``(n * (ny + nu), ny)``: column
``a`` is output ``a``'s regression, rows lag-major ``[y_{t-1}, u_{t-1}, y_{t-2}, ...]``
(the column order of :func:`identify.hankel.past` applied to ``[y, u]``).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

__all__ = ["split", "markov", "markov_jacobian", "stderr_shared", "stderr_per_output"]


def split(theta: np.ndarray, ny: int, nu: int) -> tuple[np.ndarray, np.ndarray]:
    """``theta (n*(ny+nu), ny)`` -> ``A (n, ny, ny)``, ``B (n, ny, nu)``."""
    w = ny + nu
    n = theta.shape[0] // w
    blocks = theta.reshape(n, w, ny).transpose(0, 2, 1)  # (n, ny, w): row a of [A_k B_k]
    return blocks[:, :, :ny], blocks[:, :, ny:]


def markov(A: np.ndarray, B: np.ndarray, lags: int) -> np.ndarray:
    """Markov parameters of ``(I - A(q))^{-1} B(q)``.

    Parameters
    ----------
    A : (n, outputs, outputs) ndarray
    B : (n, outputs, inputs) ndarray
    lags : int

    Returns
    -------
    h : (lags, outputs, inputs) ndarray
    """
    n, ny, _ = A.shape
    nu = B.shape[2]
    # Time runs backwards through ``rev``: h_k at row lags - k, then n rows of zeros (h_0, h_-1, ...),
    # so h_{k-1}, ..., h_{k-n} are the contiguous rows lags-k+1 .. lags-k+n and the whole
    # Σ_i A_i h_{k-i} is one product with [A_1 ... A_n].
    rev = np.zeros((lags + n, ny, nu))
    a_cat = A.transpose(1, 0, 2).reshape(ny, n * ny)
    for k in range(1, lags + 1):
        row = lags - k
        acc = a_cat @ rev[row + 1 : row + 1 + n].reshape(n * ny, nu)
        if k <= n:
            acc += B[k - 1]
        rev[row] = acc
    return rev[lags - 1 :: -1][:lags].copy()


def markov_jacobian(A: np.ndarray, B: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Derivative of ``h`` with respect to ``theta``.

    Returns
    -------
    J : (lags, outputs, inputs, outputs, n*(ny+nu)) ndarray
        ``J[k-1, i, j, a, p] = ∂h_k[i, j] / ∂theta[p, a]``.
    """
    n, ny, _ = A.shape
    nu = B.shape[2]
    w = ny + nu
    lags = h.shape[0]
    npar = n * w
    # backwards in time as in markov: J_k at row lags - k, then n zero rows (J_0, J_-1, ...)
    rev = np.zeros((lags + n, ny, nu, ny, npar))
    hrev = np.zeros((lags + n, ny, nu))
    hrev[lags - 1 :: -1][:lags] = h
    a_cat = A.transpose(1, 0, 2).reshape(ny, n * ny)
    ia = np.arange(ny)
    for k in range(1, lags + 1):
        row = lags - k
        Jk = rev[row]
        # Σ_i A_i ∂h_{k-i}: one product with [A_1 ... A_n] over the n previous rows
        Jk[:] = (a_cat @ rev[row + 1 : row + 1 + n].reshape(n * ny, -1)).reshape(Jk.shape)
        if k <= n:
            for b in range(nu):
                Jk[ia, b, ia, (k - 1) * w + ny + b] += 1.0
        # ∂(A_i h_{k-i})[a, b] / ∂A_i[a, c] = h_{k-i}[c, b], i = 1..n (h_j = 0 for j <= 0)
        hk = hrev[row + 1 : row + 1 + n].transpose(2, 0, 1)  # (b, i, c)
        J5 = Jk.reshape(ny, nu, ny, n, w)
        for a in range(ny):
            J5[a, :, a, :, :ny] += hk
    return rev[lags - 1 :: -1][:lags].copy()


def stderr_shared(J: np.ndarray, R: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Standard errors for least squares with a shared regressor matrix.

    ``cov(theta[:, a], theta[:, b]) = sigma[a, b] (R'R)^{-1}`` with ``R`` the
    triangular factor of the regressor matrix (never inverted explicitly).

    Parameters
    ----------
    J : (lags, outputs, inputs, outputs, params) ndarray
    R : (params, params) upper-triangular ndarray
    sigma : (outputs, outputs) ndarray
        Residual covariance.

    Returns
    -------
    se : (lags, outputs, inputs) ndarray
    """
    lags, ny, nu, _, npar = J.shape
    G = [solve_triangular(R, J[:, :, :, a, :].reshape(-1, npar).T, trans="T") for a in range(ny)]
    var = np.zeros(lags * ny * nu)
    for a in range(ny):
        for b in range(ny):
            var += sigma[a, b] * np.einsum("px,px->x", G[a], G[b])
    return np.sqrt(np.maximum(var, 0.0)).reshape(lags, ny, nu)


def stderr_per_output(J: np.ndarray, factors: list[tuple[np.ndarray, float]], perm: np.ndarray) -> np.ndarray:
    """Standard errors when output ``a``'s parameters have covariance ``s2_a (L_a L_a')^{-1}``.

    ``factors[a] = (L_a, s2_a)`` with ``L_a`` lower triangular in the parameter
    order ``perm`` (``theta_perm = theta[perm]``); outputs are taken as
    independent (cross-output covariance ignored).

    Returns
    -------
    se : (lags, outputs, inputs) ndarray
    """
    lags, ny, nu, _, npar = J.shape
    var = np.zeros(lags * ny * nu)
    for a, (L, s2) in enumerate(factors):
        Ja = J[:, :, :, a, :].reshape(-1, npar)[:, perm]
        G = solve_triangular(L, Ja.T, lower=True)
        var += s2 * np.einsum("px,px->x", G, G)
    return np.sqrt(np.maximum(var, 0.0)).reshape(lags, ny, nu)
