"""The start of the joint FOPTD fit: each output's channels fitted in turn (Gauss-Seidel).

Each output's one-step prediction errors are minimised over its own channels, under a VAR noise model
of its own past, the other outputs' latest residuals and a constant; first each output alone (its own
past and a constant), then ``sweeps`` passes over the outputs.  Such a pass settles where no output
can improve its own fit with the others held, which is not the joint optimum (on a 5x3 plant 7 % of
nominal records held a weak channel's time constant at half its value, 20 standard errors off), but
it lands in the optimum's basin where a joint fit from the control model does not (a changed strong
channel's misfit, which the noise model predicts from the outputs' past, takes a joint fit from the
model to a weak neighbour's sign flipped).  :mod:`identify.structured` refines it jointly.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from .foptd_channel import foptd_response, foptd_sensitivities
from .hankel import past

__all__ = ["MIN_TC", "OutputFit", "fit_outputs", "whiten"]

# Bounds of the time constant, in samples: below 0.05 a channel is a pure gain and delay.
MIN_TC = 0.05


def whiten(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A(q) x`` for samples ``len(A)-1 ..`` (the FIR noise-model filter; x 1-D or 2-D)."""
    order = A.size - 1
    n = x.shape[0]
    out = A[0] * x[order:]
    tmp = np.empty_like(out)
    for k in range(1, order + 1):
        np.multiply(x[order - k : n - k], A[k], out=tmp)
        out += tmp
    return out


def _others(v: np.ndarray, i: int, order: int) -> np.ndarray:
    """Orthonormal basis of the other outputs' past residuals and a constant, samples ``order ..``.

    Part of output i's noise model (see :meth:`OutputFit.residual`): under feedback a disturbance the
    outputs share moved the inputs through the controller, so a noise model of output i's own past
    alone leaves an innovation that the inputs' past can predict, and the fitted channels absorb it
    (biased gains and time constants)."""
    n = v.shape[0]
    rest = np.delete(v, i, axis=1)
    cols = [past(rest, order, order, n)] if rest.shape[1] else []
    F = np.column_stack([*cols, np.ones(n - order)])
    q, _ = np.linalg.qr(F)
    return q


class OutputFit:
    """The fit of one output: free parameters, their bounds and the whitened prediction error."""

    def __init__(self, u, y, gain, tc, delay, order: int, max_delay: float, prior: tuple[float, float]):
        self.u, self.y, self.order = u, y, order
        self.present = np.flatnonzero(gain != 0)
        self.absent = np.flatnonzero(gain == 0)
        self.channels = np.r_[self.present, self.absent]  # the fitted channels, in parameter order
        t_typ = float(np.median(tc[self.present])) if self.present.size else 10.0
        d_typ = float(np.min(delay[self.present])) if self.present.size else 0.0
        # an absent channel starts at gain 0 on its output's typical dynamics
        typical = (np.log(max(t_typ, MIN_TC)), min(d_typ, max_delay))
        rows = [(gain[j], np.log(max(tc[j], MIN_TC)), min(delay[j], max_delay)) for j in self.present]
        rows += [(0.0, *typical)] * self.absent.size
        self.p0 = np.array([x for row in rows for x in row], dtype=float)
        m = self.channels.size
        inf = np.inf
        self.lo = np.array([-inf, np.log(MIN_TC), 0.0] * m)
        self.hi = np.array([inf, np.log(100.0 * y.shape[0]), max_delay] * m)
        spread = float(np.std(y)) / max(float(np.std(u)), 1e-12)
        gains = [max(abs(gain[j]), 1e-12) for j in self.present] + [spread] * self.absent.size
        self.scale = np.array([x for g in gains for x in (0.1 * g, 0.1, 0.5)])
        # the prior's rows: log T and θ of each channel, in units of its width
        self.prior_at = np.array([3 * n + c for n in range(m) for c in (1, 2)], dtype=int)
        self.prior_width = np.array([prior[0], prior[1]] * m, dtype=float)
        self.noise = 1.0  # the innovation scale the prior's rows are weighted by (set by residual)
        self.A = np.r_[1.0, np.zeros(order)]
        self.Q = np.full((y.shape[0] - order, 1), 1.0 / np.sqrt(y.shape[0] - order))

    def predict(self, p: np.ndarray) -> np.ndarray:
        """``Σ_j G_ij u_j``: this output's channels' response to the inputs."""
        out = np.zeros_like(self.y)
        for (k, lt, th), j in zip(p.reshape(-1, 3), self.channels, strict=True):
            out += foptd_response(self.u[:, j], k, np.exp(lt), th)
        return out

    def sensitivities(self, p: np.ndarray) -> np.ndarray:
        """d :meth:`predict` / d ``p``, ``(samples, parameters)``."""
        cols = [
            foptd_sensitivities(self.u[:, j], k, np.exp(lt), th)[1]
            for (k, lt, th), j in zip(p.reshape(-1, 3), self.channels, strict=True)
        ]
        return np.hstack(cols) if cols else np.zeros((self.y.shape[0], 0))

    def residual(self, p: np.ndarray) -> np.ndarray:
        """The prediction errors of output i under its noise model, profiled: ``v = y - Σ G u``
        regressed on its own past and on :attr:`Q` (the other outputs' past and a constant), so
        the noise model is the best one for these channels (variable projection); its own-past
        polynomial ``A(q)`` is kept for the Jacobian."""
        v = self.y - self.predict(p)
        t = v[self.order :]
        own = past(v[:, None], self.order, self.order, v.shape[0])
        t = t - self.Q @ (self.Q.T @ t)
        own = own - self.Q @ (self.Q.T @ own)
        beta, *_ = np.linalg.lstsq(own, t, rcond=None)
        self.A = np.r_[1.0, -beta]
        e = t - own @ beta
        self.noise = float(np.sqrt(np.mean(e * e)))
        return np.r_[e, self._prior(p)]

    def _prior(self, p: np.ndarray) -> np.ndarray:
        """The prior's residuals: each channel's log T and θ from the start, over the prior's width,
        on the scale of the current innovations (so they add ``Σ (Δ/width)^2`` to the cost in units
        of the noise variance, a Gaussian prior; on noise-free data it vanishes at the exact fit)."""
        return self.noise * (p[self.prior_at] - self.p0[self.prior_at]) / self.prior_width

    def jacobian(self, p: np.ndarray) -> np.ndarray:
        """d residual / d p with the noise model held (Kaufman's variable-projection approximation:
        the own-past polynomial of the last :meth:`residual` call, the projection off :attr:`Q`)."""
        D = whiten(self.A, self.sensitivities(p))
        P = np.zeros((self.prior_at.size, p.size))
        P[np.arange(self.prior_at.size), self.prior_at] = self.noise / self.prior_width
        return np.vstack([-(D - self.Q @ (self.Q.T @ D)), P])

    def fit(self, p: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, bool]:
        """Refit the channels from ``p`` with the other outputs' past residuals ``Q`` (:func:`_others`)."""
        self.Q = Q
        self.residual(p)  # the noise model and scale at the start, for the first Jacobian
        sol = least_squares(
            self.residual, p, jac=self.jacobian, bounds=(self.lo, self.hi), x_scale=self.scale, method="trf"
        )
        return sol.x, bool(sol.status > 0)


def fit_outputs(outs: list[OutputFit], order: int, sweeps: int):
    """``(params, converged, residuals)`` of every output's fit.

    First each output alone (its own past and a constant as noise model: the other outputs'
    residuals at the start still hold their channels' misfit, which the inputs drove, and would
    explain this output's misfit away), then ``sweeps`` Gauss-Seidel passes, each output refitted
    with the other outputs' latest residuals in its noise model."""
    params = [np.clip(o.p0, o.lo, o.hi) for o in outs]
    v = np.column_stack([o.y - o.predict(p) for o, p in zip(outs, params, strict=True)])
    converged = [True] * len(outs)
    for i, out in enumerate(outs):
        params[i], converged[i] = out.fit(params[i], _others(v[:, [i]], 0, order))
    v = np.column_stack([o.y - o.predict(p) for o, p in zip(outs, params, strict=True)])
    for _ in range(sweeps):
        for i, out in enumerate(outs):
            params[i], converged[i] = out.fit(params[i], _others(v, i, order))
            v[:, i] = out.y - out.predict(params[i])
    return params, converged, v
