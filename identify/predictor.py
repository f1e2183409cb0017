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
    n = A.shape[0]
    h = np.zeros((lags, A.shape[1], B.shape[2]))
    for k in range(1, lags + 1):
        acc = B[k - 1].copy() if k <= n else np.zeros_like(h[0])
        m = min(k - 1, n)
        if m:
            # Σ_i A_i h_{k-i}, i = 1..m  (h_{k-i} stored at index k-i-1)
            acc += np.einsum("iac,icb->ab", A[:m], h[k - 2 :: -1][:m])
        h[k - 1] = acc
    return h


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
    J = np.zeros((lags, ny, nu, ny, n * w))
    ia = np.arange(ny)
    for k in range(1, lags + 1):
        Jk = J[k - 1]
        if k <= n:
            for b in range(nu):
                Jk[ia, b, ia, (k - 1) * w + ny + b] = 1.0
        m = min(k - 1, n)
        for i in range(1, m + 1):
            # ∂(A_i h_{k-i})[a, b] / ∂A_i[a, c] = h_{k-i}[c, b]
            Jk[ia, :, ia, (i - 1) * w : (i - 1) * w + ny] += h[k - i - 1].T[None]
        if m:
            Jk += np.einsum("iac,icbxp->abxp", A[:m], J[k - 2 :: -1][:m])
    return J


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
