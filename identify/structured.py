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

Per output ``i`` the fit minimises the one-step prediction errors of ``v_i = y_i - Σ_j G_ij(q) u_j``
under a VAR noise model (``v_i`` regressed on its own past, the other outputs' past residuals and a
constant, of order ``noise_order``) over the channels' ``(K, log T, θ)``.  The noise model is
profiled out: every evaluation refits it for the channels at hand (variable projection, with
Kaufman's Jacobian), so it cannot absorb a misfit of the channels that a noise model fitted once,
at the start, would take for noise.  The outputs are fitted in turn, each with the others' latest
residuals, for ``sweeps`` passes (Gauss-Seidel).  This is the prediction-error method with an
ARX-type noise model: consistent under feedback when the noise model can whiten the disturbance,
which a high order does for a disturbance through stable dynamics; the other outputs' past is part
of it because a disturbance they share moved the inputs through the controller.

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
from scipy.optimize import least_squares

from ._common import Run, whole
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
    "sweeps": 2,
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


def _others(v: np.ndarray, i: int, order: int) -> np.ndarray:
    """Orthonormal basis of the other outputs' past residuals and a constant, samples ``order ..``.

    Part of output i's noise model (see :meth:`_Output.residual`): under feedback a disturbance the
    outputs share moved the inputs through the controller, so a noise model of output i's own past
    alone leaves an innovation that the inputs' past can predict, and the fitted channels absorb it
    (biased gains and time constants)."""
    n = v.shape[0]
    rest = np.delete(v, i, axis=1)
    cols = [past(rest, order, order, n)] if rest.shape[1] else []
    F = np.column_stack([*cols, np.ones(n - order)])
    q, _ = np.linalg.qr(F)
    return q


class _Output:
    """The fit of one output: free parameters, their bounds and the whitened prediction error."""

    def __init__(self, u, y, gain, tc, delay, order: int, max_delay: float, prior: tuple[float, float]):
        self.u, self.y, self.order = u, y, order
        self.present = np.flatnonzero(gain != 0)
        self.absent = np.flatnonzero(gain == 0)
        t_typ = float(np.median(tc[self.present])) if self.present.size else 10.0
        d_typ = float(np.min(delay[self.present])) if self.present.size else 0.0
        self.fixed = (max(t_typ, _MIN_TC), min(d_typ, max_delay))  # the absent channels' dynamics
        p0 = [[gain[j], np.log(max(tc[j], _MIN_TC)), min(delay[j], max_delay)] for j in self.present]
        self.p0 = np.array([x for row in p0 for x in row] + [0.0] * self.absent.size)
        m = self.present.size
        inf = np.inf
        self.lo = np.array([-inf, np.log(_MIN_TC), 0.0] * m + [-inf] * self.absent.size)
        self.hi = np.array([inf, np.log(100.0 * y.shape[0]), max_delay] * m + [inf] * self.absent.size)
        scale = [[max(abs(gain[j]), 1e-12) * 0.1, 0.1, 0.5] for j in self.present]
        spread = float(np.std(y)) / max(float(np.std(u)), 1e-12)
        self.scale = np.array([x for row in scale for x in row] + [spread] * self.absent.size)
        self.absent_unit = [foptd_response(u[:, j], 1.0, *self.fixed) for j in self.absent]
        # the prior's rows: log T and θ of each present channel, in units of its width
        self.prior_at = np.array([3 * n + c for n in range(m) for c in (1, 2)], dtype=int)
        self.prior_width = np.array([prior[0], prior[1]] * m, dtype=float)
        self.noise = 1.0  # the innovation scale the prior's rows are weighted by (set by residual)
        self.A = np.r_[1.0, np.zeros(order)]
        self.Q = np.full((y.shape[0] - order, 1), 1.0 / np.sqrt(y.shape[0] - order))

    def _split(self, p: np.ndarray):
        m = self.present.size
        return p[: 3 * m].reshape(m, 3), p[3 * m :]

    def predict(self, p: np.ndarray) -> np.ndarray:
        fo, ab = self._split(p)
        out = np.zeros_like(self.y)
        for (k, lt, th), j in zip(fo, self.present, strict=True):
            out += foptd_response(self.u[:, j], k, np.exp(lt), th)
        for g, unit in zip(ab, self.absent_unit, strict=True):
            out += g * unit
        return out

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
        fo, _ = self._split(p)
        cols = [
            foptd_sensitivities(self.u[:, j], k, np.exp(lt), th)[1]
            for (k, lt, th), j in zip(fo, self.present, strict=True)
        ]
        cols += [unit[:, None] for unit in self.absent_unit]
        D = _whiten(self.A, np.hstack(cols))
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

    def covariance(self, p: np.ndarray) -> np.ndarray:
        """Gauss-Newton covariance of ``p`` under the current noise model."""
        r = self.data_residual(p)
        J = self.jacobian(p)
        dof = max(r.size - p.size - self.order - self.Q.shape[1], 1)
        return np.linalg.pinv(J.T @ J) * float(r @ r) / dof

    def data_residual(self, p: np.ndarray) -> np.ndarray:
        """The prediction errors alone (without the prior's rows)."""
        return self.residual(p)[: self.y.shape[0] - self.order]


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
        ``max_delay`` (samples, default ``lags - 1``); ``sweeps`` (int, default 2: passes over the
        outputs after a first fit of each alone); ``prior_time_constant`` (default 1.0) and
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
        and ``converged`` per output.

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
    sweeps = whole("foptd", "sweeps", o["sweeps"])
    max_delay = float(run.lags - 1 if o["max_delay"] is None else o["max_delay"])
    if not max_delay >= 0:
        raise IdentifyError(f"foptd: max_delay = {o['max_delay']!r}; give a number of samples >= 0")
    h = np.zeros((run.lags, rec.ny, rec.nu))
    se = np.zeros_like(h) if o["stderr"] else None
    fitted = {k: np.full(shape, np.nan) for k in ("gain", "time_constant", "delay")}
    prior = (_width("prior_time_constant", o["prior_time_constant"]), _width("prior_delay", o["prior_delay"]))
    outs = [
        _Output(rec.u, rec.y[:, i], gain[i], tc[i], delay[i], order, max_delay, prior) for i in range(rec.ny)
    ]
    params, converged, v = _fit_outputs(outs, order, sweeps)
    resid = np.zeros(rec.ny)
    for i, out in enumerate(outs):
        out.Q = _others(v, i, order)
        resid[i] = float(np.std(out.data_residual(params[i])))
        _store(out, params[i], out.covariance(params[i]), i, h, se, fitted)
    if not all(converged):
        bad = ", ".join(rec.output_names[i] for i, ok in enumerate(converged) if not ok)
        run.warnings.append(f"foptd: the fit of {bad} did not converge; its channels may be off")
    return run.result(
        h,
        se,
        {"noise_order": order, "sweeps": sweeps, "max_delay": max_delay},
        residual_std=resid,
        info={**fitted, "converged": converged},
    )


def _fit_outputs(outs: list[_Output], order: int, sweeps: int):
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


def _store(out: _Output, p, cov, i: int, h, se, fitted) -> None:
    """Write output ``i``'s fitted impulse responses, their delta-method errors and parameters."""
    lags = h.shape[0]
    m = out.present.size
    for n, j in enumerate(out.present):
        k, lt, th = p[3 * n : 3 * n + 3]
        h[:, i, j] = foptd_impulse(lags, k, np.exp(lt), th)
        fitted["gain"][i, j], fitted["time_constant"][i, j], fitted["delay"][i, j] = k, np.exp(lt), th
        if se is not None:
            G = foptd_sensitivities(unit_pulse(lags), k, np.exp(lt), th)[1][1:]
            block = cov[3 * n : 3 * n + 3, 3 * n : 3 * n + 3]
            se[:, i, j] = np.sqrt(np.maximum(np.einsum("ka,ab,kb->k", G, block, G), 0.0))
    for n, j in enumerate(out.absent):
        g = p[3 * m + n]
        unit = foptd_impulse(lags, 1.0, *out.fixed)
        h[:, i, j] = g * unit
        fitted["gain"][i, j] = g
        if se is not None:
            se[:, i, j] = np.sqrt(max(cov[3 * m + n, 3 * m + n], 0.0)) * np.abs(unit)
