"""A prediction-error fit of FOPTD channels: the Markov parameters of the model structure refitted.

Where the control model is a matrix of first-order-plus-time-delay channels, the data can be asked
for just three numbers per channel (gain K, time constant T, delay θ between samples) instead of
``lags`` free coefficients.  On closed-loop records whose inputs move together (an ill-conditioned
plant, an MPC that moves every input at once), a nonparametric estimate cannot tell which input
caused what at low frequency and its error spreads over all of an output's channels; the fitted
structure separates them by their dynamics and comes close to the Cramér-Rao bound of the record
(``benchmarks/oracle_bound.py``).  The price is the structure: a plant channel that is not FOPTD
(a higher-order or inverse response) is fitted by the nearest FOPTD, so a change of shape shows
only through the fitted parameters.

All outputs are fitted jointly: the fit minimises the one-step prediction errors of
``v = y - G(q) u`` under a VAR noise model (``v`` regressed on the past of every output's ``v`` and a
constant, of order ``noise_order``) over every channel's ``(K, log T, θ)``, weighted by the inverse
of the innovations' covariance (the concentrated Gaussian likelihood, ``log det`` of that
covariance, in ``passes`` reweighted fits).  The noise model is profiled out: every evaluation
refits it for the channels at hand (variable projection, with Kaufman's Jacobian: output k's
innovation moves with output i's channels through the VAR polynomial ``A_ki(q)``), so it cannot
absorb a misfit that a noise model fitted once, at the start, would take for noise.  This is the
prediction-error method with an ARX-type noise model: consistent under feedback when the noise
model can whiten the disturbance, which a high order does for a disturbance through stable
dynamics; every output's past is part of it because a disturbance the outputs share moved the
inputs through the controller.  The outputs are not fitted one at a time: with the other outputs'
residuals held, each output's best fit is not the joint one (on a 5x3 plant, 7 % of nominal
records settled with a weak channel's time constant at half its value, 20 standard errors off,
however many passes over the outputs were made).

The fit starts from the given structure (the control model): the weakest channels then stay in the
basin of the optimum rather than wandering to bounds.  A channel with model gain 0 (absent) gets one
free gain on the dynamics typical of its output (the median time constant and the smallest delay
of the output's channels), enough to tell a response that appeared from none.

References
----------
Ljung, L. (1999). System Identification: Theory for the User, 2nd ed., chapters 7 and 13
(prediction-error methods; closed-loop consistency with a flexible noise model).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_triangular

from ._common import Run, whole
from ._lm import levenberg_marquardt
from .errors import IdentifyError, InsufficientExcitation
from .foptd_channel import foptd_impulse, foptd_response, foptd_sensitivities, unit_pulse
from .hankel import past

__all__ = ["foptd"]

_OPTIONS = {
    "gain": None,
    "time_constant": None,
    "delay": None,
    "noise_order": None,
    "max_delay": None,
    "passes": 1,
    "prior_time_constant": 1.0,
    "prior_delay": 3.0,
    "stderr": True,
}
# Bounds of the time constant, in samples: below 0.05 a channel is a pure gain and delay.
_MIN_TC = 0.05


def _whiten(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A(q) x`` for samples ``len(A)-1 ..`` (the FIR noise-model filter; x 1-D or 2-D)."""
    order = A.size - 1
    n = x.shape[0]
    out = A[0] * x[order:]
    tmp = np.empty_like(out)
    for k in range(1, order + 1):
        np.multiply(x[order - k : n - k], A[k], out=tmp)
        out += tmp
    return out


class _Joint:
    """The joint fit of every output: free parameters, their bounds and the whitened prediction errors.

    The parameters of output i's channels are ``(K, log T, θ)`` per present channel and one gain per
    absent one, in blocks per output (:attr:`blocks`)."""

    def __init__(self, u, y, gain, tc, delay, order: int, max_delay: float, prior: tuple[float, float]):
        self.u, self.y, self.order = u, y, order
        ny = y.shape[1]
        self.present = [np.flatnonzero(gain[i] != 0) for i in range(ny)]
        self.absent = [np.flatnonzero(gain[i] == 0) for i in range(ny)]
        p0, lo, hi, scale, self.fixed, self.blocks = [], [], [], [], [], []
        inf = np.inf
        spread = np.std(y, axis=0) / max(float(np.max(np.std(u, axis=0))), 1e-12)
        for i in range(ny):
            pr, ab = self.present[i], self.absent[i]
            t_typ = float(np.median(tc[i, pr])) if pr.size else 10.0
            d_typ = float(np.min(delay[i, pr])) if pr.size else 0.0
            self.fixed.append((max(t_typ, _MIN_TC), min(d_typ, max_delay)))  # absent channels' dynamics
            first = len(p0)
            for j in pr:
                p0 += [gain[i, j], np.log(max(tc[i, j], _MIN_TC)), min(delay[i, j], max_delay)]
                lo += [-inf, np.log(_MIN_TC), 0.0]
                hi += [inf, np.log(100.0 * y.shape[0]), max_delay]
                scale += [max(abs(gain[i, j]), 1e-12) * 0.1, 0.1, 0.5]
            p0 += [0.0] * ab.size
            lo += [-inf] * ab.size
            hi += [inf] * ab.size
            scale += [float(spread[i])] * ab.size
            self.blocks.append(slice(first, len(p0)))
        self.p0, self.lo, self.hi, self.scale = (np.array(x, dtype=float) for x in (p0, lo, hi, scale))
        self.absent_unit = [
            [foptd_response(u[:, j], 1.0, *self.fixed[i]) for j in self.absent[i]] for i in range(ny)
        ]
        # the prior's rows: log T and θ of each present channel, in units of its width
        at = [
            b.start + 3 * n + c
            for b, pr in zip(self.blocks, self.present, strict=True)
            for n in range(pr.size)
            for c in (1, 2)
        ]
        self.prior_at = np.array(at, dtype=int)
        self.prior_width = np.tile(np.array(prior, dtype=float), self.prior_at.size // 2)
        self.W = np.eye(ny)  # innovations whitening (inverse Cholesky factor of their covariance)
        self.Q = self.R = self.B = self.E = np.zeros((0, 0))
        self.at = np.full(self.p0.shape, np.nan)
        self.noise = 1.0  # the whitened innovations' scale the prior's rows are weighted by

    def predict(self, p: np.ndarray) -> np.ndarray:
        """``Σ_j G_ij u_j`` of every output, ``(samples, outputs)``."""
        out = np.zeros_like(self.y)
        for i, blk in enumerate(self.blocks):
            q = p[blk]
            for n, j in enumerate(self.present[i]):
                out[:, i] += foptd_response(self.u[:, j], q[3 * n], np.exp(q[3 * n + 1]), q[3 * n + 2])
            for g, unit in zip(q[3 * self.present[i].size :], self.absent_unit[i], strict=True):
                out[:, i] += g * unit
        return out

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
        e = self.innovations(p)
        cov = e.T @ e / e.shape[0]
        ridge = 1e-12 * max(float(np.trace(cov)), 1e-300)
        self.W = np.linalg.inv(np.linalg.cholesky(cov + ridge * np.eye(cov.shape[0])))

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
            S = self._sensitivities(p, i)
            if S is None:
                continue
            for k in range(ny):
                taps = np.r_[float(k == i), -self.B[i : order * ny : ny, k]]
                J[k, :, blk] = -_whiten(taps, S)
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

    def _sensitivities(self, p: np.ndarray, i: int) -> np.ndarray | None:
        """d (Σ_j G_ij u_j) / d (output i's parameters), ``(samples, parameters)``; None: none."""
        q = p[self.blocks[i]]
        cols = [
            foptd_sensitivities(self.u[:, j], q[3 * n], np.exp(q[3 * n + 1]), q[3 * n + 2])[1]
            for n, j in enumerate(self.present[i])
        ]
        cols += [unit[:, None] for unit in self.absent_unit[i]]
        return np.hstack(cols) if cols else None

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


# Rows per fitted number (noise-model coefficients and channel parameters of one output).
_ROWS_PER_PARAM = 5
# The noise model's largest default order: enough to whiten a disturbance through lags of tens of
# samples (the high-order VARX of :mod:`identify.varx` rarely chooses more).
_MAX_NOISE_ORDER = 20


def _noise_order(value, n: int, ny: int, nu: int) -> int:
    """The VAR order of the noise model: ``value``, or the largest up to 20 that leaves 5 rows per
    fitted number; InsufficientExcitation when not even order 1 does."""
    fit = (n // _ROWS_PER_PARAM - 3 * nu - 1) // ny
    if value is None:
        if fit < 1:
            raise InsufficientExcitation(
                f"foptd: {n} samples are too few for {ny} outputs and {nu} channels per output;"
                f" at least {_ROWS_PER_PARAM * (ny + 3 * nu + 1)} needed"
            )
        return int(min(_MAX_NOISE_ORDER, fit))
    order = whole("foptd", "noise_order", value)
    if order > fit:
        raise InsufficientExcitation(
            f"foptd: noise_order = {order} is too high for {n} samples of {ny} outputs;"
            f" at most {max(fit, 0)} (or more samples)"
        )
    return order


def _width(name: str, value) -> float:
    """A prior width: a positive number, or None/inf for no prior."""
    if value is None:
        return np.inf
    try:
        w = float(value)
    except (TypeError, ValueError):
        raise IdentifyError(
            f"foptd: {name} = {value!r}; give a positive number (or None: no prior)"
        ) from None
    if not w > 0:
        raise IdentifyError(f"foptd: {name} = {value!r}; give a positive number (or None: no prior)")
    return w


def _structure(name: str, value, shape: tuple[int, int], positive: bool = False) -> np.ndarray:
    if value is None:
        raise IdentifyError(
            f"foptd: option {name} is missing; give the model's {name} as an (outputs, inputs) array"
        )
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise IdentifyError(f"foptd: {name} is not a numeric array") from None
    if a.shape != shape:
        raise IdentifyError(f"foptd: {name} has shape {a.shape}; expected {shape} (outputs, inputs)")
    if not np.all(np.isfinite(a)):
        raise IdentifyError(f"foptd: {name} has NaN or infinite entries; give finite numbers")
    if positive and np.any(a < 0):
        raise IdentifyError(f"foptd: {name} has negative entries; it is in samples, >= 0")
    return a


def foptd(r, u, y, *, lags: int = 80, measured=None, u_limits=None, **options):
    """Markov parameters of FOPTD channels refitted to closed-loop data by prediction error.

    Parameters
    ----------
    r, u, y : (samples, channels) array_like
        Setpoints (used by the excitation check), plant inputs and measured outputs.
    lags : int
        Number N of Markov parameters returned.
    measured : None
        Measured disturbances are not supported (they have no structure to start from).
    u_limits : (u_min, u_max), optional
        Per-input bounds for the saturation share.
    **options
        ``gain``, ``time_constant``, ``delay`` (required, ``(outputs, inputs)`` arrays, time
        constant and delay in samples): the structure the fit starts from, normally the control
        model's (gain 0 marks an absent channel); ``noise_order`` (int, default: up to 20 while
        every output keeps 5 samples per fitted number: the order of the VAR noise model);
        ``max_delay`` (samples, default ``lags - 1``); ``passes`` (int, default 1: fits, each weighted by
        the innovations' covariance where the last ended); ``prior_time_constant`` (default 1.0) and
        ``prior_delay`` (default 3.0 samples): the widths of a Gaussian prior on each channel's
        log time constant and delay around the start (None: none), which keeps a channel whose
        response is within the noise from wandering to the bounds while the data move the others;
        at the maintenance tolerances (25 %, 1 sample) it shrinks a resolvable channel's change by
        well under 1 %; and the common options.

    Returns
    -------
    MarkovEstimate
        ``h`` the fitted channels' impulse responses; ``stderr`` by the delta method from the
        Gauss-Newton covariance of each output's parameters; ``info`` holds the fitted ``gain``,
        ``time_constant``, ``delay`` (NaN time constant and delay where the channel is absent)
        and ``converged`` per output (the joint fit's flag for every output).

    Raises
    ------
    IdentifyError
        Missing or malformed structure, measured disturbances, bad options.
    InsufficientExcitation
        Too few samples for the noise model and the parameters.
    """
    run = Run("foptd", r, u, y, lags, measured, u_limits, options, _OPTIONS)
    if measured is not None:
        raise IdentifyError("foptd: measured disturbances are not supported; use method 'kernel'")
    rec, o = run.rec, run.opts
    shape = (rec.ny, rec.nu)
    gain = _structure("gain", o["gain"], shape)
    tc = _structure("time_constant", o["time_constant"], shape, positive=True)
    delay = _structure("delay", o["delay"], shape, positive=True)
    order = _noise_order(o["noise_order"], rec.n, rec.ny, rec.nu)
    passes = whole("foptd", "passes", o["passes"])
    max_delay = float(run.lags - 1 if o["max_delay"] is None else o["max_delay"])
    if not max_delay >= 0:
        raise IdentifyError(f"foptd: max_delay = {o['max_delay']!r}; give a number of samples >= 0")
    h = np.zeros((run.lags, rec.ny, rec.nu))
    se = np.zeros_like(h) if o["stderr"] else None
    fitted = {k: np.full(shape, np.nan) for k in ("gain", "time_constant", "delay")}
    prior = (_width("prior_time_constant", o["prior_time_constant"]), _width("prior_delay", o["prior_delay"]))
    start = _Joint(rec.u, rec.y, gain, tc, delay, 0, max_delay, prior)
    joint = _Joint(rec.u, rec.y, gain, tc, delay, order, max_delay, prior)
    p, converged = _fit(joint, passes, start)
    cov = joint.covariance(p)
    resid = np.std(joint.innovations(p), axis=0)
    for i in range(rec.ny):
        _store(joint, p, cov, i, h, se, fitted)
    if not converged:
        run.warnings.append("foptd: the fit did not converge; the channels may be off")
    return run.result(
        h,
        se,
        {"noise_order": order, "passes": passes, "max_delay": max_delay},
        residual_std=resid,
        info={**fitted, "converged": [converged] * rec.ny},
    )


def _fit(joint: _Joint, passes: int, start: _Joint) -> tuple[np.ndarray, bool]:
    """``(params, converged)``: an output-error fit from the given structure (``start``, no noise
    model but a constant), then ``passes`` fits of the prediction error, each weighted by the
    innovations' covariance where the last one ended.

    The output-error fit finds the basin: from a start far from the data (a changed plant, a noise
    model that can predict the misfit from the outputs' past) the prediction error's profile is flat
    along the channels the noise model explains, and on records with little noise its fit stalls
    there.  Output error is biased under feedback by the disturbance the controller fed back, which
    the prediction-error passes then remove."""
    p = np.clip(start.p0, start.lo, start.hi)
    start.weigh(p)
    p, converged = start.fit(p)
    for _ in range(passes):
        joint.weigh(p)
        p, converged = joint.fit(p)
    return p, converged


def _store(joint: _Joint, p, cov, i: int, h, se, fitted) -> None:
    """Write output ``i``'s fitted impulse responses, their delta-method errors and parameters."""
    lags = h.shape[0]
    blk = joint.blocks[i]
    q, c = p[blk], cov[blk, blk]
    m = joint.present[i].size
    for n, j in enumerate(joint.present[i]):
        k, lt, th = q[3 * n : 3 * n + 3]
        h[:, i, j] = foptd_impulse(lags, k, np.exp(lt), th)
        fitted["gain"][i, j], fitted["time_constant"][i, j], fitted["delay"][i, j] = k, np.exp(lt), th
        if se is not None:
            G = foptd_sensitivities(unit_pulse(lags), k, np.exp(lt), th)[1][1:]
            block = c[3 * n : 3 * n + 3, 3 * n : 3 * n + 3]
            se[:, i, j] = np.sqrt(np.maximum(np.einsum("ka,ab,kb->k", G, block, G), 0.0))
    for n, j in enumerate(joint.absent[i]):
        g = q[3 * m + n]
        unit = foptd_impulse(lags, 1.0, *joint.fixed[i])
        h[:, i, j] = g * unit
        fitted["gain"][i, j] = g
        if se is not None:
            se[:, i, j] = np.sqrt(max(c[3 * m + n, 3 * m + n], 0.0)) * np.abs(unit)
