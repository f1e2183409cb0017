"""TC and DC (stable-spline) kernels and the marginal likelihood of a kernel-regularised regression.

For ``y = Φ θ + e``, ``e ~ N(0, σ² I)``, prior ``θ ~ N(0, K)`` with ``K``
block-diagonal, one kernel per block - TC ``K_b[k, l] = c_b λ_b^max(k, l)`` or
DC ``K_b[k, l] = c_b λ_b^((k+l)/2) ρ_b^|k-l|`` (Chen, Ohlsson & Ljung 2012;
TC is DC with ``ρ = √λ``) - and ``P = Φ'Φ + σ² K^{-1}``:

    -2 log L = (N - n) log σ² + log det K + log det P + (||y - Φθ̂||² + σ² θ̂'K^{-1}θ̂) / σ².

``K^{-1}`` of both kernels is tridiagonal in closed form (:mod:`identify.priors`),
so each evaluation costs one Cholesky of ``P``,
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
from scipy.linalg import LinAlgError
from scipy.linalg.lapack import dpotrf, dpotrs, dtrtrs
from scipy.optimize import minimize

from ._triangular import inv_upper
from .priors import dc_kernel, dc_precision, precision_parts, tc_kernel, tc_precision

__all__ = ["tc_kernel", "tc_precision", "dc_kernel", "dc_precision", "Marginal", "fit_hyper", "KERNELS"]

LAMBDA_BOUNDS = (0.5, 0.995)
# DC correlation between neighbouring lags; ρ -> 1 makes the prior a single
# scaled exponential (singular), so it stops just short.
RHO_BOUNDS = (-0.99, 0.999)
KERNELS = ("tc", "dc")
RHO0 = 0.9  # DC start for ρ
GAMMA_BOUNDS = (-80.0, 80.0)  # log(c / σ²) when σ² is profiled out
# Units of the profiled search: the objective is ~10x flatter in log γ than in
# log(1 - λ), log(1 - ρ).  Wood-Berry benchmark (20 seeds, start from the stage-1
# estimate): 7.5 L-BFGS-B iterations instead of 19, lower mean -2 log L (5706.01
# vs 5706.07), same η0; mostly the ratio matters (2/0.2, 5/0.5 alike; 3/1: 11.9,
# 10/0.1: 16.7 iterations).
STEP_GAMMA = 3.0
STEP_SHAPE = 0.3
S2_FLOOR = float(np.exp(-60.0))  # the lower bound of log σ²
# DC stopping rule: relative change of the per-row objective below FTOL / rows, i.e.
# a change below FTOL in -2 log L (statistically nothing).  With σ² profiled out
# (the "fir" structure) 1e-3 and 1e-2 give the same Wood-Berry η0 (20 seeds) within
# 0.0003; 1e-2 saves ~15 % of the iterations.  0.1 saves another 10 % (16.7 -> 15.1
# evaluations per estimate with the per-output search) at the same mean η0, but the
# time-constant statistic gets noisier: its 1 % noise-floor band on Table 1 widened
# (p12 [-0.018, +0.023] -> [-0.022, +0.024]) and the power at a 10 % change fell from
# 97 to 93 % on p11 and from 81 to 69 % on p12 (mpm thresholds, 200 runs per size).
FTOL = 1e-3
FTOL_PROFILED = 1e-2


def _band_trace(diag, off, E_diag, E_off) -> float:
    """``tr(Q E)`` for symmetric tridiagonal ``Q`` and symmetric ``E`` (only E's band needed)."""
    return float(diag @ E_diag + 2.0 * off @ E_off)


class Marginal:
    """-2 log marginal likelihood (divided by N) and its gradient in ``x = [log c, λ, (ρ,) log σ²]``.

    ``log c``, ``λ`` and (DC only) ``ρ`` have one entry per block.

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
        Block sizes (consecutive parameters sharing one kernel).
    kernel : {"tc", "dc"}
    """

    def __init__(self, RtR, Pty, yty, zres, n_rows, sizes, kernel: str = "tc"):
        self.RtR, self.Pty, self.yty, self.zres = np.ascontiguousarray(RtR, dtype=float), Pty, yty, zres
        self.N = n_rows
        self.sizes = [int(m) for m in sizes]
        self.starts = np.concatenate([[0], np.cumsum(self.sizes)[:-1]]).astype(int)
        self.nb = len(self.sizes)
        self.n = int(sum(self.sizes))
        self.kernel = kernel
        self.n_shape = 2 if kernel == "dc" else 1
        # P's off-diagonal neighbours (k, k+1) that lie inside one block (the rest stay 0)
        self._inner = np.ones(max(self.n - 1, 0), dtype=bool)
        self._inner[self.starts[1:] - 1] = False
        # (x bytes, factor) of the last profiled evaluation
        self._last: tuple[bytes | None, tuple | None] = (None, None)

    def _band(self, pre, c, s2):
        """``s2 K^{-1}``'s diagonal and first off-diagonal over all blocks, and ``log det K``."""
        d = np.concatenate([diag / c[b] for b, (diag, *_) in enumerate(pre)])
        o = np.zeros(max(self.n - 1, 0))
        o[self._inner] = np.concatenate([off / c[b] for b, (_, off, *_) in enumerate(pre)])
        logdetK = float(np.dot(self.sizes, np.log(c)) + sum(p[2] for p in pre))
        return s2 * d, s2 * o, logdetK

    def _prior(self, x):
        """``(c, s2, pre, d, o, logdetK)``: ``σ² K^{-1}``'s band ``d, o`` at ``x``, ``pre`` per block."""
        nb = self.nb
        logc, logs2 = x[:nb], x[-1]
        shape = np.reshape(x[nb : nb * (1 + self.n_shape)], (self.n_shape, nb))
        c, s2 = np.exp(logc), np.exp(logs2)
        pre = [precision_parts(self.kernel, m, shape[:, b]) for b, m in enumerate(self.sizes)]
        return (c, s2, pre, *self._band(pre, c, s2))

    def _factor(self, x):
        """``(c, s2, pre, U, logdetK)`` with ``P = U'U`` (``U`` upper triangular, Fortran order)."""
        c, s2, pre, d, o, logdetK = self._prior(x)
        # P is symmetric, so the transpose of a C-ordered copy is the Fortran array LAPACK wants
        P = self.RtR.copy()
        flat = P.reshape(-1)
        n = self.n
        flat[:: n + 1] += d
        flat[1 :: n + 1] += o
        flat[n :: n + 1] += o
        U, info = dpotrf(P.T, lower=0, clean=1, overwrite_a=1)
        if info != 0:
            raise LinAlgError(f"P is not positive definite (dpotrf info {info})")
        return c, s2, pre, U, logdetK

    def parts(self, x):
        """``(c, s2, pre, L, theta, log det K)`` at ``x``; ``L`` lower triangular with ``L L' = P``."""
        key, hit = self._last
        if hit is not None and key == np.asarray(x, dtype=float).tobytes():
            c, s2, pre, U, logdetK, theta = hit
        else:
            c, s2, pre, U, logdetK = self._factor(x)
            theta = dpotrs(U, self.Pty, lower=0)[0]
        return c, s2, pre, U.T, theta, logdetK

    def _fit_quad(self, theta, c, pre):
        """``(||y - Φθ||² in range(Φ), θ'K^{-1}θ)`` for the kernel scales ``c``."""
        fit = max(self.yty - 2.0 * theta @ self.Pty + theta @ (self.RtR @ theta), 0.0)
        quad = 0.0
        for b, (diag, off, *_) in enumerate(pre):
            tb = theta[self.starts[b] : self.starts[b] + self.sizes[b]]
            quad += (diag @ tb**2 + 2.0 * off @ (tb[1:] * tb[:-1])) / c[b]
        return fit, quad

    def _logdets(self, log_s2, logdetK, U):
        """``(N - n) log σ² + log det K + log det P``: the part of ``-2 log L`` without the data fit."""
        return (self.N - self.n) * log_s2 + logdetK + 2.0 * np.sum(np.log(np.diag(U)))

    def _value(self, x, c, s2, U, logdetK, theta, pre):
        """``(-2 log L, ||y - Φθ||² in range(Φ), θ'K^{-1}θ)``."""
        fit, quad = self._fit_quad(theta, c, pre)
        val = self._logdets(np.log(s2), logdetK, U) + (fit + self.zres) / s2 + quad
        return val, fit, quad

    def value(self, x) -> float:
        """The objective alone (one Cholesky, no inverse); ``inf`` where ``P`` is not positive definite."""
        try:
            c, s2, pre, U, logdetK = self._factor(x)
        except LinAlgError:
            return np.inf
        theta = dpotrs(U, self.Pty, lower=0)[0]
        return float(self._value(x, c, s2, U, logdetK, theta, pre)[0] / self.N)

    def value_at(self, x, U: np.ndarray, theta: np.ndarray) -> float:
        """The objective at ``x`` from a factor ``P = U'U`` and ``θ̂ = P^{-1} Φ'y`` computed elsewhere.

        ``U (n, n)`` upper triangular with a positive diagonal, e.g. assembled block by
        block; equals :meth:`value` up to rounding.
        """
        c, s2, pre, _, _, logdetK = self._prior(np.asarray(x, dtype=float))
        return float(self._value(x, c, s2, U, logdetK, theta, pre)[0] / self.N)

    def value_grad(self, x):
        try:
            c, s2, pre, U, logdetK = self._factor(x)
        except LinAlgError:
            return np.inf, np.zeros_like(x)
        theta = dpotrs(U, self.Pty, lower=0)[0]
        return self._value_grad(x, c, s2, pre, U, logdetK, theta)

    def profiled(self, xr, grad: bool = True):
        """Value and gradient in ``xr = [log(c/σ²), shape]``, ``σ²`` at its optimum; and the full ``x``.

        With ``c_b = σ² γ_b``, ``P = Φ'Φ + K(γ)^{-1}`` does not depend on ``σ²``, and
        ``-2 log L = N log σ² + log det K(γ) + log det P + (||y - Φθ̂||² + θ̂'K(γ)^{-1}θ̂) / σ²``
        is minimised by ``σ² = (||y - Φθ̂||² + θ̂'K(γ)^{-1}θ̂) / N``.  The gradient in
        ``log γ`` is the full one in ``log c`` there (its ``log σ²`` part along fixed
        ``γ`` vanishes).  ``grad=False``: one Cholesky, gradient ``None``.
        """
        x = np.append(xr, 0.0)
        try:
            gam, _, pre, U, logdetK = self._factor(x)  # c = γ, σ² = 1
        except LinAlgError:
            return np.inf, (np.zeros_like(xr) if grad else None), x
        theta = dpotrs(U, self.Pty, lower=0)[0]
        fit, quad = self._fit_quad(theta, gam, pre)  # θ'K(γ)^{-1}θ = σ² θ'K(c)^{-1}θ
        s2 = max((fit + self.zres + quad) / self.N, S2_FLOOR)
        log_s2 = np.log(s2)
        x[: self.nb] += log_s2
        x[-1] = log_s2
        c, logdetK = gam * s2, logdetK + self.n * log_s2
        # the search ends at an evaluated point: keep its factor for parts()
        self._last = (x.tobytes(), (c, s2, pre, U, logdetK, theta))
        val = self._logdets(log_s2, logdetK, U) + (fit + self.zres + quad) / s2
        if not grad:
            return float(val / self.N), None, x
        val, g = self._value_grad(x, c, s2, pre, U, logdetK, theta, vf=(val, fit))
        return val, g[:-1], x

    def whiten(self, xr, cross: np.ndarray):
        """``(C, z, U, logdet) = (U^{-T} cross, U^{-T} Φ'y, U, log det K + log det P)`` at ``xr``.

        ``P = Φ'Φ + K(γ)^{-1} = U'U`` at ``xr = [log(c/σ²), shape]`` (σ² = 1).
        Integrates this problem's parameters out of a larger one: for regressors
        ``[Ψ, Φ]`` with ``cross (n, m) = Φ'Ψ``, the parameters of ``Ψ`` see the Gram
        ``Ψ'Ψ - C'C``, right side ``Ψ'y - C'z`` and ``||y||² - z'z`` (a Schur
        complement of the joint ``P``), and the joint ``-2 log L`` is that reduced
        problem's plus ``logdet = log det K(γ) + log det P`` (the same ``σ²``
        optimum).  ``LinAlgError`` where ``P`` is not positive definite.  ``xr``
        (blocks * (1 + shapes),); ``C`` (n, m); ``z`` (n,); ``U`` (n, n) upper.
        """
        _, _, _, U, logdetK = self._factor(np.append(np.asarray(xr, dtype=float), 0.0))
        C = dtrtrs(U, np.column_stack([cross, self.Pty]), lower=0, trans=1)[0]
        return C[:, :-1], C[:, -1], U, logdetK + 2.0 * float(np.sum(np.log(np.diag(U))))

    def _value_grad(self, x, c, s2, pre, U, logdetK, theta, vf=None):
        nb, N, n = self.nb, self.N, self.n
        # ||Q'y - Rθ||² = y'y - 2θ'Φ'y + θ'R'Rθ (in range(Φ)); vf: (value, fit) already known
        val, fit = self._value(x, c, s2, U, logdetK, theta, pre)[:2] if vf is None else vf
        # only the band of P^{-1} = U^{-1} U^{-T} is needed: row products of U^{-1}
        Ui, info = inv_upper(U)
        if info != 0:
            return np.inf, np.zeros_like(x)
        Pd = np.einsum("ij,ij->i", Ui, Ui)
        Po = np.einsum("ij,ij->i", Ui[1:], Ui[:-1])
        g = np.zeros_like(x)
        tr_PinvKinv = 0.0
        for b, (diag, off, _, ders) in enumerate(pre):
            m, s = self.sizes[b], self.starts[b]
            tb = theta[s : s + m]
            ed = s2 * Pd[s : s + m] + tb**2  # band of E = Σ_post + θθ'
            eo = s2 * Po[s : s + m - 1] + tb[1:] * tb[:-1]
            g[b] = m - _band_trace(diag, off, ed, eo) / c[b]  # ∂/∂log c_b
            for j, (ddiag, doff, dld) in enumerate(ders):  # ∂/∂λ_b, ∂/∂ρ_b
                g[nb * (1 + j) + b] = dld + _band_trace(ddiag, doff, ed, eo) / c[b]
            tr_PinvKinv += _band_trace(diag, off, Pd[s : s + m], Po[s : s + m - 1]) / c[b]
        g[-1] = (N - n) + s2 * tr_PinvKinv - (fit + self.zres) / s2
        return val / N, g / N


def _default_start(obj: Marginal, theta_ls: np.ndarray, s2: float) -> np.ndarray:
    """``λ_b = 0.9`` (DC: ``ρ_b = 0.9``), ``c_b`` from block ``b``'s first least-squares coefficients."""
    nb, lam0 = obj.nb, 0.9
    blocks = [theta_ls[s : s + m] for s, m in zip(obj.starts, obj.sizes, strict=True)]
    floor = 1e-12 * max(float(np.max(theta_ls**2)), 1e-300)
    c0 = np.array([max(float(np.mean(tb[:5] ** 2)) / lam0**3, floor) for tb in blocks])
    x0 = [np.log(c0), np.full(nb, lam0)] + [np.full(nb, RHO0)] * (obj.n_shape - 1)
    return np.concatenate([*x0, [np.log(s2)]])


def fit_hyper(
    obj: Marginal,
    theta_ls: np.ndarray | None,
    s2: float,
    max_iter: int,
    x0=None,
    profile: bool = False,
):
    """Maximise the marginal likelihood from a least-squares start; return ``(result, parts)``.

    Start: ``x0`` when given (a warm start), else ``λ_b = 0.9`` (DC: ``ρ_b = 0.9``),
    ``c_b`` from the first least-squares coefficients of block ``b``, ``σ²`` the
    least-squares residual variance.  ``profile``: search ``c / σ²`` and the shape
    with ``σ²`` in closed form (:meth:`Marginal.profiled`; one dimension fewer and
    no stiff ``σ²`` direction); ``result.x`` is the full ``[log c, shape, log σ²]``.
    """
    nb = obj.nb
    bounds = [(-40.0, 20.0)] * nb + [LAMBDA_BOUNDS] * nb + [RHO_BOUNDS] * nb * (obj.n_shape - 1)
    bounds += [(-60.0, 20.0)]
    if x0 is None:
        if theta_ls is None:
            raise ValueError("fit_hyper: give x0 or theta_ls")
        x0 = _default_start(obj, theta_ls, s2)
    x0 = np.asarray(x0, dtype=float)
    x0 = np.clip(x0, [b[0] for b in bounds], [b[1] for b in bounds])
    if obj.kernel == "tc" and not profile:
        res = minimize(
            obj.value_grad, x0, jac=True, method="L-BFGS-B", bounds=bounds, options={"maxiter": max_iter}
        )
        return res, obj.parts(res.x)
    # DC: the optimum sits near λ, ρ -> 1, where the objective is steep in λ, ρ;
    # searching in log(1 - λ), log(1 - ρ) makes it well scaled (TC iterations:
    # ~50; DC in (λ, ρ): > 200 on the Wood-Berry benchmark).  The value is a
    # per-row mean, so the stopping rule is set in -2 log L (FTOL, FTOL_PROFILED).
    shape = slice(nb, nb * (1 + obj.n_shape)) if obj.kernel == "dc" else slice(0, 0)
    if profile:  # search [log γ, shape] with γ = c / σ², σ² in closed form
        x0 = np.concatenate([x0[:nb] - x0[-1], x0[nb:-1]])
        bounds = [GAMMA_BOUNDS] * nb + bounds[nb:-1]
    last = {}

    # L-BFGS-B starts from an identity Hessian; the profiled search runs in units of
    # log γ / STEP_GAMMA and log(1 - λ) / STEP_SHAPE (see the constants)
    sc = np.ones(x0.size)
    if profile:
        sc[:nb], sc[shape] = STEP_GAMMA, STEP_SHAPE

    def to_x(w):
        z = w * sc
        x = z.copy()
        x[shape] = 1.0 - np.exp(z[shape])
        return x

    def fun(w):
        z = w * sc
        x = to_x(w)
        if profile:
            val, g, last[w.tobytes()] = obj.profiled(x)
        else:
            val, g = obj.value_grad(x)
        g = g.copy()
        g[shape] *= -np.exp(z[shape])
        return val, g * sc

    z0 = x0.copy()
    z0[shape] = np.log1p(-x0[shape])
    inside = range(shape.start, shape.stop)
    zb = [(np.log1p(-b[1]), np.log1p(-b[0])) if i in inside else b for i, b in enumerate(bounds)]
    zb = [(lo_ / sc[i], hi_ / sc[i]) for i, (lo_, hi_) in enumerate(zb)]
    opts = {"maxiter": max_iter}
    if obj.kernel == "dc":
        opts["ftol"] = (FTOL_PROFILED if profile else FTOL) / obj.N
    res = minimize(fun, z0 / sc, jac=True, method="L-BFGS-B", bounds=zb, options=opts)
    if profile:
        full = last.get(res.x.tobytes())
        res.x = obj.profiled(to_x(res.x))[2] if full is None else full
    else:
        res.x = to_x(res.x)
    return res, obj.parts(res.x)
