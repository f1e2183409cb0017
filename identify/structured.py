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
of the innovations' covariance (the concentrated Gaussian likelihood, ``log det`` of that covariance;
:mod:`identify._foptd_joint`).  The noise model is profiled out: every evaluation refits it for the
channels at hand (variable projection), so it cannot absorb a misfit that a noise model fitted once,
at the start, would take for noise.  This is the prediction-error method with an ARX-type noise
model: consistent under feedback when the noise model can whiten the disturbance, which a high order
does for a disturbance through stable dynamics; every output's past is part of it because a
disturbance the outputs share moved the inputs through the controller.

The joint fit starts where each output's own fit in turn settles (:mod:`identify._foptd_outputs`:
each output alone, then ``sweeps`` Gauss-Seidel passes with the other outputs' latest residuals in
its noise model).  Each alone is not enough: such passes stop where no output can improve its own fit
with the others held, not at the joint optimum (on a 5x3 plant 7 % of nominal records held a weak
channel's time constant at half its value, 20 standard errors off, however many passes were made).
The joint fit alone is not enough either: from the control model, a changed strong channel's misfit
that the noise model predicts from the outputs' past can take it to a local optimum (a weak
neighbour's gain with its sign flipped), where the passes over the outputs find the basin.
Nor do the passes always find it for a weak channel beside changed ones: their misfit, not yet
fitted, can take the weak channel's time constant to a few percent of its start, a collapsed
response the joint fit then keeps (on a 4x4 plant, 3 of 100 mismatch records put an unchanged weak
channel's gain at -0.03 for 0.48, T at 0.6 for 15).  So a channel the joint fit leaves more than
``RESET_WIDTHS`` prior widths from its start, in log time constant or delay, is fitted once more
jointly from its own start with the others where they are, and the higher likelihood kept: a large
real change comes back to itself, a collapsed channel returns to its basin (those three records:
gain 0.45-0.47, T 14.0-15.0, the criterion 600-660 lower).  A change within the widths never pays
for it.

The fit starts from the given structure (the control model): the weakest channels then stay in the
basin of the optimum rather than wandering to bounds.  A channel with model gain 0 (absent) is fitted
like the others, from gain 0 on the dynamics typical of its output (the median time constant and the
smallest delay of the output's channels), under the same prior around them.  It once had a free gain
on those dynamics alone, and a response that appeared with other dynamics was then fitted by a
fraction of its gain while the rest of its misfit bent the channels the inputs' moves correlate with:
on five of the plant suite's 4x4 and 3x3 plants, an appeared channel at half its output's median gain
on the output's median dynamics flagged unchanged channels in every run.

A second start is read off the data (:mod:`identify._foptd_start`: each channel's FOPTD nearest to the
record's high-order VARX estimate) and fitted jointly the same way; the higher likelihood is kept
(``info["start"]`` says which).  The model's start alone kept three strong channels' dead times at the
model's when the plant's were two samples shorter, a confidently wrong fit the likelihood rejects by
far.

References
----------
Ljung, L. (1999). System Identification: Theory for the User, 2nd ed., chapters 7 and 13
(prediction-error methods; closed-loop consistency with a flexible noise model).
"""

from __future__ import annotations

import numpy as np

from ._common import Run, whole
from ._foptd_joint import JointFit, criterion, refine
from ._foptd_outputs import MIN_TC, OutputFit, fit_outputs
from ._foptd_start import data_start
from .errors import IdentifyError, InsufficientExcitation
from .foptd_channel import foptd_impulse, foptd_sensitivities, unit_pulse

__all__ = ["foptd"]

_OPTIONS = {
    "gain": None,
    "time_constant": None,
    "delay": None,
    "noise_order": None,
    "max_delay": None,
    "sweeps": 2,
    "passes": 1,
    "prior_time_constant": 1.0,
    "prior_delay": 3.0,
    "data_start": True,
    "stderr": True,
}
# Rows per fitted number (noise-model coefficients and channel parameters of one output).
_ROWS_PER_PARAM = 5
# A fit this many prior widths from its start (log time constant or delay) is refitted from the
# start once (see the module doc): twice the prior's width is beyond any change a maintenance
# tolerance is about (a time constant 7.4 times or 0.14 times its start at the default width 1).
RESET_WIDTHS = 2.0
# The fit from the data's start refits from the model's start every channel left more than this many
# prior widths from it (see _settle): the data's start, unlike the model's, is noisy on weak channels,
# and one width (a time constant 2.7 or 0.37 times the model's, 3 samples of dead time) is beyond what
# the noise moves a channel the prior holds; a real change that large stays, as the likelihood decides.
DATA_RESET_WIDTHS = 1.0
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
        ``max_delay`` (samples, default ``lags - 1``); ``sweeps`` (int, default 2: Gauss-Seidel passes
        over the outputs after a first fit of each alone, the joint fit's start); ``passes`` (int,
        default 1: joint fits, each weighted by the innovations' covariance where the last ended);
        ``prior_time_constant`` (default 1.0) and
        ``prior_delay`` (default 3.0 samples): the widths of a Gaussian prior on each channel's
        log time constant and delay around the start (None: none), which keeps a channel whose
        response is within the noise from wandering to the bounds while the data move the others;
        at the maintenance tolerances (25 %, 1 sample) it shrinks a resolvable channel's change by
        well under 1 %; ``data_start`` (default True: also fit from the data's start and keep the
        higher likelihood; False: from the model's alone); and the common options.

    Returns
    -------
    MarkovEstimate
        ``h`` the fitted channels' impulse responses; ``stderr`` by the delta method from the
        Gauss-Newton covariance of each output's parameters; ``info`` holds the fitted ``gain``,
        ``time_constant``, ``delay`` (an absent channel's: of the response fitted to it),
        ``converged`` per output (the joint fit's flag for every output), ``start``
        ("model" or "data": the start whose fit was kept) and ``data_start`` ("fitted"; "skipped"
        where the fit from the model's start explains every channel's VARX estimate about as well;
        "unavailable" where the record carries no VARX; "off").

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
    rec = run.rec
    st = _settings(run)
    order, passes, max_delay = st["noise_order"], st["passes"], st["max_delay"]
    h = np.zeros((run.lags, rec.ny, rec.nu))
    se = np.zeros_like(h) if run.opts["stderr"] else None
    fitted = {k: np.full((rec.ny, rec.nu), np.nan) for k in ("gain", "time_constant", "delay")}
    outs = _outputs(run, st)
    joint = JointFit(rec.y, outs, order)
    p, converged = _fit(outs, joint, order, st["sweeps"], passes)
    start, tried = "model", "off"
    if st["data_start"]:
        p, converged, start, tried = _from_data(run, joint, p, converged, passes, max_delay)
    cov = joint.covariance(p)
    resid = np.std(joint.innovations(p), axis=0)
    for i in range(rec.ny):
        _store(joint, p, cov, i, h, se, fitted)
    if not converged:
        run.warnings.append("foptd: the fit did not converge; the channels may be off")
    return run.result(
        h,
        se,
        {k: st[k] for k in ("noise_order", "sweeps", "passes", "max_delay")},
        residual_std=resid,
        info={**fitted, "converged": [converged] * rec.ny, "start": start, "data_start": tried},
    )


_STRUCTURE = ("gain", "time_constant", "delay")


def _outputs(run: Run, st: dict) -> list[OutputFit]:
    """Each output's fit, from the checked settings ``st`` (:func:`_settings`)."""
    rec = run.rec
    return [
        OutputFit(
            rec.u,
            rec.y[:, i],
            st["gain"][i],
            st["time_constant"][i],
            st["delay"][i],
            st["noise_order"],
            st["max_delay"],
            st["prior"],
        )
        for i in range(rec.ny)
    ]


def _settings(run: Run) -> dict:
    """The fit's options, checked (each bad one a one-line IdentifyError naming it): the structure, the
    noise order, the passes, the largest delay, the prior's widths and whether to start from the data."""
    rec, o = run.rec, run.opts
    shape = (rec.ny, rec.nu)
    out: dict = {k: _structure(k, o[k], shape, positive=k != "gain") for k in _STRUCTURE}
    out["noise_order"] = _noise_order(o["noise_order"], rec.n, rec.ny, rec.nu)
    out["sweeps"] = whole("foptd", "sweeps", o["sweeps"])
    out["passes"] = whole("foptd", "passes", o["passes"])
    out["max_delay"] = float(run.lags - 1 if o["max_delay"] is None else o["max_delay"])
    if not out["max_delay"] >= 0:
        raise IdentifyError(f"foptd: max_delay = {o['max_delay']!r}; give a number of samples >= 0")
    out["prior"] = (
        _width("prior_time_constant", o["prior_time_constant"]),
        _width("prior_delay", o["prior_delay"]),
    )
    if not isinstance(o["data_start"], (bool, np.bool_)):
        raise IdentifyError(f"foptd: data_start = {o['data_start']!r}; give True or False")
    out["data_start"] = bool(o["data_start"])
    return out


def _fit(outs: list[OutputFit], joint: JointFit, order: int, sweeps: int, passes: int):
    """``(params, converged)``: the Gauss-Seidel start (:func:`fit_outputs`, each output in turn, which
    lands in the optimum's basin), refined by ``passes`` joint fits (:func:`refine`, the joint
    optimum, which the passes over the outputs do not reach), then any channel left far from its
    start refitted from there (:func:`_restart_far`)."""
    params, converged, _ = fit_outputs(outs, order, sweeps)
    p0 = np.concatenate(params)
    p0 = np.clip(p0, joint.lo, joint.hi)
    p, ok = refine(joint, p0, passes)
    c, c0 = criterion(joint, p), criterion(joint, p0)
    if not c <= c0:
        # the joint fit lowers its cost under the weights of its start; should the likelihood itself
        # be lower at the start (the weights moved), the start is the better estimate
        p, ok, c = p0, True, c0
    p, ok = _restart_far(joint, p, ok, passes, c)
    return p, ok and all(converged)


def _from_data(run: Run, joint: JointFit, p: np.ndarray, ok: bool, passes: int, max_delay: float):
    """``(params, converged, start, tried)``: the joint fit from the data's start
    (:mod:`identify._foptd_start`: the channels whose VARX estimate stands out of its errors at their
    nearest FOPTD, the others at the model's start) kept where its likelihood is higher than the fit
    ``p`` from the model's (``start`` "data"), else ``p`` ("model"); ``tried`` "skipped" where ``p``
    explains every channel's VARX estimate about as well as the data's start, "unavailable" where the
    record carries no VARX, else "fitted"."""
    rec = run.rec
    ds = data_start(rec.r, rec.u, rec.y, run.lags, joint.channels, max_delay)
    if ds is None:
        return p, ok, "model", "unavailable"
    q0, elsewhere = joint.p0.copy(), False
    for i, blk in enumerate(joint.blocks):
        for n, j in enumerate(joint.channels[i]):
            at = slice(blk.start + 3 * n, blk.start + 3 * n + 3)
            k, lt, th = p[at]
            elsewhere = elsewhere or ds.elsewhere(i, j, n, foptd_impulse(run.lags, k, np.exp(lt), th))
            if ds.stands_out(i, n):
                k, t, d, _ = ds.fits[i][n]
                q0[at] = (k, np.log(max(t, MIN_TC)), d)
    if not elsewhere:
        return p, ok, "model", "skipped"
    q, ok_q = refine(joint, np.clip(q0, joint.lo, joint.hi), passes)
    q, ok_q = _settle(joint, q, ok_q, passes)
    if criterion(joint, q) < criterion(joint, p):
        return q, ok_q, "data", "fitted"
    return p, ok, "model", "fitted"


def _settle(joint: JointFit, q: np.ndarray, ok: bool, passes: int) -> tuple[np.ndarray, bool]:
    """The fit from the data's start with its channels more than ``DATA_RESET_WIDTHS`` prior widths from
    the model's start refitted from the model's: all at once, then one by one, each kept where the
    likelihood is higher.  A weak channel's start read off a noisy estimate can lie in another basin
    (s09 with three dead times shortened, one record: a weak gain 25 times its value on a time constant
    23 times, the criterion 1270 above the plant's basin, which these restarts reach)."""
    best = criterion(joint, q)
    far = _far(joint, q, DATA_RESET_WIDTHS)
    if not far.any():
        return q, ok
    firsts = joint.prior_at[0::2] - 1
    r, ok_r = refine(joint, _reset(joint, q, firsts[far]), passes)
    c = criterion(joint, r)
    if c < best:
        q, ok, best = r, ok_r, c
    return _restart_far(joint, q, ok, passes, best, DATA_RESET_WIDTHS)


def _far(joint: JointFit, p: np.ndarray, widths: float = RESET_WIDTHS) -> np.ndarray:
    """Per channel (in the order of ``joint.prior_at``'s pairs), whether its log time constant
    or delay lies more than ``widths`` prior widths from its start (never without a prior)."""
    dist = np.abs(p[joint.prior_at] - joint.p0[joint.prior_at]) / joint.prior_width
    return (dist[0::2] > widths) | (dist[1::2] > widths)


def _restart_far(
    joint: JointFit, p: np.ndarray, ok: bool, passes: int, best: float, widths: float = RESET_WIDTHS
) -> tuple[np.ndarray, bool]:
    """Each channel still more than ``widths`` prior widths from its start refitted jointly from its
    start (the other channels where they are); the result of higher likelihood (lower
    :func:`criterion`; ``best`` at ``p``) kept, channel by channel."""
    firsts = joint.prior_at[0::2] - 1  # each channel's gain: the index before its log T
    for n, k in enumerate(firsts):
        if not _far(joint, p, widths)[n]:
            continue
        q, ok_q = refine(joint, _reset(joint, p, [k]), passes)
        c = criterion(joint, q)
        if c < best:
            p, ok, best = q, ok_q, c
    return p, ok


def _reset(joint: JointFit, p: np.ndarray, firsts) -> np.ndarray:
    """``p`` with the channels whose gains sit at ``firsts`` back at their start."""
    q0 = p.copy()
    for k in firsts:
        q0[k : k + 3] = joint.p0[k : k + 3]
    return np.clip(q0, joint.lo, joint.hi)


def _store(joint: JointFit, p, cov, i: int, h, se, fitted) -> None:
    """Write output ``i``'s fitted impulse responses, their delta-method errors and parameters."""
    lags = h.shape[0]
    blk = joint.blocks[i]
    q, c = p[blk], cov[blk, blk]
    for n, j in enumerate(joint.channels[i]):
        k, lt, th = q[3 * n : 3 * n + 3]
        h[:, i, j] = foptd_impulse(lags, k, np.exp(lt), th)
        fitted["gain"][i, j], fitted["time_constant"][i, j], fitted["delay"][i, j] = k, np.exp(lt), th
        if se is not None:
            G = foptd_sensitivities(unit_pulse(lags), k, np.exp(lt), th)[1][1:]
            block = c[3 * n : 3 * n + 3, 3 * n : 3 * n + 3]
            se[:, i, j] = np.sqrt(np.maximum(np.einsum("ka,ab,kb->k", G, block, G), 0.0))
