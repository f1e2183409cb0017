"""The joint FOPTD fit of every output: the concentrated Gaussian likelihood of the prediction errors.

All outputs' channels ``(K, log T, θ)`` are fitted together under a VAR noise model (the past of every
output's ``v = y - G(q) u`` and a constant, profiled out at every evaluation: variable projection),
weighted by the inverse innovation covariance.  The Jacobian is the variable projection's exact one
(Golub and Pereyra): output k's innovation moves with output i's channels through the VAR polynomial
``A_ki(q)`` and through the regression itself, whose regressors are the outputs' past.  Steps by
:func:`identify._lm.levenberg_marquardt`.
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np
from scipy.linalg import solve_triangular

from ._foptd_outputs import OutputFit, whiten
from ._lm import levenberg_marquardt
from .hankel import past

__all__ = ["JointFit", "criterion", "refine"]


class JointFit:
    """The joint fit of every output: free parameters, their bounds and the whitened prediction errors.

    Built from the per-output fits of :mod:`identify._foptd_outputs` (the same parameters, bounds,
    scales and prior, output by output): the parameters of output i's channels are ``(K, log T, θ)``
    per channel, its present channels first, then its absent ones (:attr:`channels`), in blocks per
    output (:attr:`blocks`)."""

    def __init__(self, y: np.ndarray, outs: list[OutputFit], order: int):
        self.y, self.order, self.outs = y, order, outs
        self.channels = [o.channels for o in outs]
        sizes = np.cumsum([0] + [o.p0.size for o in outs])
        self.blocks = [slice(int(a), int(b)) for a, b in pairwise(sizes)]
        self.p0, self.lo, self.hi, self.scale = (
            np.concatenate([getattr(o, k) for o in outs]) for k in ("p0", "lo", "hi", "scale")
        )
        # the prior's rows: log T and θ of each channel, in units of its width
        self.prior_at = np.concatenate([o.prior_at + b.start for o, b in zip(outs, self.blocks, strict=True)])
        self.prior_width = np.concatenate([o.prior_width for o in outs])
        self.W = np.eye(y.shape[1])  # innovations whitening (inverse Cholesky factor of their covariance)
        self.Q = self.R = self.B = self.E = np.zeros((0, 0))
        self.at = np.full(self.p0.shape, np.nan)
        self.noise = 1.0  # the whitened innovations' scale the prior's rows are weighted by

    def predict(self, p: np.ndarray) -> np.ndarray:
        """``Σ_j G_ij u_j`` of every output, ``(samples, outputs)``."""
        return np.column_stack([o.predict(p[blk]) for o, blk in zip(self.outs, self.blocks, strict=True)])

    def innovations(self, p: np.ndarray) -> np.ndarray:
        """The one-step prediction errors ``(samples - order, outputs)``, profiled: ``v = y - Σ G u``
        regressed on the past of every output's ``v`` and a constant (the VAR noise model, least
        squares for these channels: variable projection); the regression is kept for the Jacobian."""
        v = self.y - self.predict(p)
        n = v.shape[0]
        F = np.column_stack([past(v, self.order, self.order, n), np.ones(n - self.order)])
        self.Q, self.R = np.linalg.qr(F)
        t = v[self.order :]
        c = self.Q.T @ t
        self.B = np.linalg.lstsq(self.R, c, rcond=None)[0]
        self.E = t - self.Q @ c
        self.at = p.copy()
        return self.E

    def residual(self, p: np.ndarray) -> np.ndarray:
        """Whitened innovations (output-major) and the prior's rows: each channel's log T and θ from
        the start over the prior's width, on the scale of the whitened innovations (so they add
        ``Σ (Δ/width)^2`` to the cost in units of the innovations' variance, a Gaussian prior; on
        noise-free data it vanishes at the exact fit)."""
        e = self.innovations(p) @ self.W.T
        self.noise = float(np.sqrt(np.mean(e * e)))
        return np.r_[e.T.ravel(), self.noise * (p[self.prior_at] - self.p0[self.prior_at]) / self.prior_width]

    def weigh(self, p: np.ndarray) -> None:
        """Whiten by the innovations' covariance at ``p`` (the concentrated likelihood's weights)."""
        self.W = np.linalg.inv(np.linalg.cholesky(_covariance(self.innovations(p))))

    def jacobian(self, p: np.ndarray) -> np.ndarray:
        """d residual / d p, the variable projection's exact derivative (Golub and Pereyra): output
        k's innovation moves with output i's channels through the VAR polynomial ``A_ki(q)``
        projected off the regressors, and through the regression itself (the regressors are the
        outputs' past, which the channels move; Kaufman's approximation drops this part, and where
        the noise model can predict a misfit, on records with little noise, that stalls the fit)."""
        if not np.array_equal(p, self.at):
            self.innovations(p)
        ny, order = self.y.shape[1], self.order
        rows = self.y.shape[0] - order
        J = np.zeros((ny, rows, p.size))
        Z = np.zeros((self.Q.shape[1], ny, p.size))  # (d regressors)^T E, per parameter
        for i, blk in enumerate(self.blocks):
            S = self.outs[i].sensitivities(p[blk])
            if not S.shape[1]:
                continue
            for k in range(ny):
                taps = np.r_[float(k == i), -self.B[i : order * ny : ny, k]]
                J[k, :, blk] = -whiten(taps, S)
            X = (past(S, order, order, S.shape[0]).T @ self.E).reshape(order, S.shape[1], ny)
            Z[i : order * ny : ny, :, blk] = np.swapaxes(X, 1, 2)
        # with J holding -D: -P⊥ D + Q G = J + Q (G - Q^T J), G = R^-T (d regressors)^T E
        G = solve_triangular(self.R, Z.reshape(Z.shape[0], -1), trans="T").reshape(Z.shape)
        C = G - np.swapaxes(self.Q.T @ J, 0, 1)  # (regressors, outputs, parameters)
        J += np.swapaxes((self.Q @ C.reshape(C.shape[0], -1)).reshape(rows, ny, p.size), 0, 1)
        J = np.tensordot(self.W, J, axes=(1, 0)).reshape(-1, p.size)
        P = np.zeros((self.prior_at.size, p.size))
        P[np.arange(self.prior_at.size), self.prior_at] = self.noise / self.prior_width
        return np.vstack([J, P])

    def fit(self, p: np.ndarray) -> tuple[np.ndarray, bool]:
        """Refit every channel from ``p`` under the current weights."""
        return levenberg_marquardt(self.residual, self.jacobian, p, self.lo, self.hi, self.scale)

    def covariance(self, p: np.ndarray) -> np.ndarray:
        """Gauss-Newton covariance of ``p`` under the noise model at ``p``."""
        e = self.residual(p)
        J = self.jacobian(p)
        ny = self.y.shape[1]
        data = e[: ny * (self.y.shape[0] - self.order)]
        dof = max(data.size - p.size - ny * self.Q.shape[1], 1)
        return np.linalg.pinv(J.T @ J) * max(float(data @ data) / dof, 1e-300)


def refine(joint: JointFit, p: np.ndarray, passes: int) -> tuple[np.ndarray, bool]:
    """``(params, converged)``: ``passes`` fits from ``p``, each weighted by the innovations'
    covariance where the last one ended."""
    converged = True
    for _ in range(passes):
        joint.weigh(p)
        p, converged = joint.fit(p)
    return p, converged


def criterion(joint: JointFit, p: np.ndarray) -> float:
    """The negative log likelihood the fit minimises, concentrated (up to a constant): samples x
    ``log det`` of the innovations' covariance, plus the prior's ``Σ (Δ/width)^2``."""
    e = joint.innovations(p)
    logdet = np.linalg.slogdet(_covariance(e))[1]
    prior = (p[joint.prior_at] - joint.p0[joint.prior_at]) / joint.prior_width
    return float(e.shape[0] * logdet + prior @ prior)


def _covariance(e: np.ndarray) -> np.ndarray:
    """The innovations' sample covariance, with a ridge of 1e-12 of its trace (so an exact fit of
    noise-free data still factors)."""
    cov = e.T @ e / e.shape[0]
    return cov + max(1e-12 * float(np.trace(cov)), 1e-300) * np.eye(cov.shape[0])
