"""TC (stable-spline) kernels and the marginal likelihood of a kernel-regularised regression.

For ``y = Φ θ + e``, ``e ~ N(0, σ² I)``, prior ``θ ~ N(0, K)`` with ``K``
block-diagonal, one TC kernel ``K_b[k, l] = c_b λ_b^max(k, l)`` per block
(Chen, Ohlsson & Ljung 2012), and ``P = Φ'Φ + σ² K^{-1}``:

    -2 log L = (N - n) log σ² + log det K + log det P + (||y - Φθ̂||² + σ² θ̂'K^{-1}θ̂) / σ².

``K^{-1}`` of a TC kernel is tridiagonal in closed form (a Brownian-motion
covariance at times ``λ^k``), so each evaluation costs one Cholesky of ``P``,
and the gradient follows in closed form from the band of the posterior moments.
The data enter only through ``Φ'Φ`` (as ``R'R`` from a QR factor), ``Φ'y``,
``y'y`` and the residual outside ``range(Φ)``.

References
----------
Chen, T., Ohlsson, H. and Ljung, L. (2012). On the estimation of transfer
functions, regularizations and Gaussian processes - Revisited. Automatica 48(8).
Chen, T. and Ljung, L. (2013). Implementation of algorithms for tuning parameters
in regularized least squares problems in system identification. Automatica 49(7).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import LinAlgError, cho_solve, cholesky, solve_triangular
from scipy.optimize import minimize

__all__ = ["tc_kernel", "tc_precision", "Marginal", "fit_hyper"]

LAMBDA_BOUNDS = (0.5, 0.995)


def tc_kernel(m: int, c: float, lam: float) -> np.ndarray:
    """TC kernel ``K[k, l] = c λ^max(k, l)``, ``k, l = 1..m``; shape ``(m, m)``."""
    k = np.arange(1, m + 1)
    return c * lam ** np.maximum.outer(k, k).astype(float)


def _tc_precision_parts(m: int, lam: float):
    """Tridiagonal inverse of ``λ^max(k,l)`` and its λ-derivative, plus log det and its derivative.

    ``λ^max(k,l) = min(t_k, t_l)`` with ``t_k = λ^k``: a Brownian-motion
    covariance, whose precision is tridiagonal with increments
    ``d_k = t_k - t_{k+1} = λ^k (1 - λ)`` (k < m) and ``d_m = λ^m``.
    """
    k = np.arange(1, m + 1, dtype=float)
    d = lam**k * (1.0 - lam)
    d[-1] = lam**m
    dd = k * lam ** (k - 1) * (1.0 - lam) - lam**k
    dd[-1] = m * lam ** (m - 1)
    inv = 1.0 / d
    dinv = -dd / d**2
    diag = inv.copy()
    diag[1:] += inv[:-1]
    ddiag = dinv.copy()
    ddiag[1:] += dinv[:-1]
    off = -inv[:-1]  # Q[k, k-1] for k = 2..m
    doff = -dinv[:-1]
    logdet = float(np.sum(np.log(d)))
    dlogdet = float(np.sum(dd / d))
    return diag, off, ddiag, doff, logdet, dlogdet


def tc_precision(m: int, c: float, lam: float) -> np.ndarray:
    """Closed-form inverse of :func:`tc_kernel`, shape ``(m, m)`` (tridiagonal)."""
    diag, off, *_ = _tc_precision_parts(m, lam)
    Q = np.diag(diag) + np.diag(off, -1) + np.diag(off, 1)
    return Q / c


def _band_trace(diag, off, E_diag, E_off) -> float:
    """``tr(Q E)`` for symmetric tridiagonal ``Q`` and symmetric ``E`` (only E's band needed)."""
    return float(diag @ E_diag + 2.0 * off @ E_off)


class Marginal:
    """-2 log marginal likelihood (divided by N) and its gradient in ``x = [log c (nb), λ (nb), log σ²]``.

    Parameters
    ----------
    RtR : (n, n) ndarray
        ``Φ'Φ``, formed as ``R'R`` from a QR factor of ``Φ``.
    Pty : (n,) ndarray
        ``Φ'y``.
    yty : float
        ``||Q'y||²`` (the part of ``y`` in ``range(Φ)``).
    zres : float
        ``||y - QQ'y||²``.
    n_rows : int
        N, the number of equations.
    sizes : sequence of int
        Block sizes (consecutive parameters sharing one TC kernel).
    """

    def __init__(self, RtR, Pty, yty, zres, n_rows, sizes):
        self.RtR, self.Pty, self.yty, self.zres = RtR, Pty, yty, zres
        self.N = n_rows
        self.sizes = [int(m) for m in sizes]
        self.starts = np.concatenate([[0], np.cumsum(self.sizes)[:-1]]).astype(int)
        self.nb = len(self.sizes)
        self.n = int(sum(self.sizes))

    def parts(self, x):
        nb = self.nb
        logc, lam, logs2 = x[:nb], x[nb : 2 * nb], x[-1]
        c, s2 = np.exp(logc), np.exp(logs2)
        pre = [_tc_precision_parts(m, float(lam_b)) for m, lam_b in zip(self.sizes, lam, strict=True)]
        P = self.RtR.copy()
        logdetK = 0.0
        for b, (diag, off, _, _, ld, _) in enumerate(pre):
            m, s = self.sizes[b], self.starts[b]
            idx = np.arange(s, s + m)
            P[idx, idx] += s2 * diag / c[b]
            P[idx[1:], idx[:-1]] += s2 * off / c[b]
            P[idx[:-1], idx[1:]] += s2 * off / c[b]
            logdetK += m * logc[b] + ld
        L = cholesky(P, lower=True, check_finite=False)
        theta = cho_solve((L, True), self.Pty, check_finite=False)
        return c, s2, pre, L, theta, logdetK

    def value_grad(self, x):
        nb, N, n = self.nb, self.N, self.n
        try:
            c, s2, pre, L, theta, logdetK = self.parts(x)
        except LinAlgError:
            return np.inf, np.zeros_like(x)
        # ||Q'y - Rθ||² = y'y - 2θ'Φ'y + θ'R'Rθ (in range(Φ))
        fit = max(self.yty - 2.0 * theta @ self.Pty + theta @ (self.RtR @ theta), 0.0)
        quad = 0.0
        Linv = solve_triangular(L, np.eye(n), lower=True, check_finite=False)
        # only the band of P^{-1} = Linv' Linv is needed
        Pd = np.einsum("ij,ij->j", Linv, Linv)
        Po = np.einsum("ij,ij->j", Linv[:, 1:], Linv[:, :-1])
        g = np.zeros_like(x)
        tr_PinvKinv = 0.0
        for b, (diag, off, ddiag, doff, _, dld) in enumerate(pre):
            m, s = self.sizes[b], self.starts[b]
            tb = theta[s : s + m]
            quad += (diag @ tb**2 + 2.0 * off @ (tb[1:] * tb[:-1])) / c[b]
            ed = s2 * Pd[s : s + m] + tb**2  # band of E = Σ_post + θθ'
            eo = s2 * Po[s : s + m - 1] + tb[1:] * tb[:-1]
            g[b] = m - _band_trace(diag, off, ed, eo) / c[b]  # ∂/∂log c_b
            g[nb + b] = dld + _band_trace(ddiag, doff, ed, eo) / c[b]  # ∂/∂λ_b
            tr_PinvKinv += _band_trace(diag, off, Pd[s : s + m], Po[s : s + m - 1]) / c[b]
        logdetP = 2.0 * np.sum(np.log(np.diag(L)))
        val = (N - n) * np.log(s2) + logdetK + logdetP + (fit + self.zres) / s2 + quad
        g[-1] = (N - n) + s2 * tr_PinvKinv - (fit + self.zres) / s2
        return val / N, g / N


def fit_hyper(obj: Marginal, theta_ls: np.ndarray, s2: float, max_iter: int):
    """Maximise the marginal likelihood from a least-squares start; return ``(x, result, parts)``.

    Start: ``λ_b = 0.9``, ``c_b`` from the first least-squares coefficients of
    block ``b``, ``σ²`` the least-squares residual variance.
    """
    nb = obj.nb
    lam0 = 0.9
    blocks = [theta_ls[s : s + m] for s, m in zip(obj.starts, obj.sizes, strict=True)]
    floor = 1e-12 * max(float(np.max(theta_ls**2)), 1e-300)
    c0 = np.array([max(float(np.mean(tb[:5] ** 2)) / lam0**3, floor) for tb in blocks])
    bounds = [(-40.0, 20.0)] * nb + [LAMBDA_BOUNDS] * nb + [(-60.0, 20.0)]
    x0 = np.concatenate([np.log(c0), np.full(nb, lam0), [np.log(s2)]])
    x0 = np.clip(x0, [b[0] for b in bounds], [b[1] for b in bounds])
    res = minimize(
        obj.value_grad, x0, jac=True, method="L-BFGS-B", bounds=bounds, options={"maxiter": max_iter}
    )
    return res, obj.parts(res.x)
