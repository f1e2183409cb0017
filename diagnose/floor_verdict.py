"""Verdicts against a measured noise floor (see :mod:`diagnose.verdict` for the rules).

Each statistic of :class:`diagnose.null.VerdictStatistics` is compared with the spread of
independent nominal records: a flag needs the statistic more than q spreads (the family-wise
level) from the nominal mean **and** beyond its tolerance; every channel gets its detectability
figures ((q + z_power) spreads, in the parameter's units), and what is not resolvable at its
tolerance is "inconclusive" with the reason.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from statistics import NormalDist
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from ._signatures import Signatures
from ._validate import channel_name, finite_or_none
from .absent import AbsentChannel, ChannelStatus
from .channel_verdict import (
    ChannelVerdict,
    DelayVerdict,
    GainVerdict,
    TimeConstantVerdict,
    channel_record,
    delay_verdict,
    levels,
    parameter_verdicts,
    shape_not_gain,
)
from .critical import floor_levels
from .errors import DiagnoseError
from .null import (
    RESPONSE_STATISTICS,
    NullSpread,
    VerdictStatistics,
    family_quantile,
    information_factor,
    power_level,
    z_scores,
)
from .settings import Thresholds
from .tolerance import Tolerance

__all__ = ["WEAK_GAIN_RESPONSE", "floor_diagnosis"]

# the least response of α (VerdictStatistics.response) with which a channel nothing resolves may be
# flagged by its gain (_weak_gain)
WEAK_GAIN_RESPONSE = 0.5


@dataclass(frozen=True, eq=False)
class _Floor:
    """A measured noise floor applied to one record: its z-scores, the family-wise level q and the
    power quantile z, the bias-corrected changes and the detectability figures."""

    z: dict[str, NDArray[np.float64]]
    q: dict[str, NDArray[np.float64]]  # per statistic and channel (heavy tails raise it)
    zp: float
    gain: NDArray[np.float64]  # (α - μ) / (1 + μ)
    shape: NDArray[np.float64]  # β statistic - μ
    tc: NDArray[np.float64]  # fitted time constant against its nominal geometric mean, relative (NaN: β)
    delay: NDArray[np.float64]  # fitted delay change - μ (NaN: use σ)
    sigma: NDArray[np.int_]  # σ - round(μ_σ)
    dc_gap: NDArray[np.float64]  # α relative to the DC gain, against its nominal mean (NaN: no check)
    delay_se: NDArray[np.float64]  # the delay's standard error from the record's own fit (NaN: none)
    detectable: dict[str, NDArray[np.float64]]  # the change found with the power asked for
    limits: dict[str, NDArray[np.float64]]  # each parameter's tolerance, in the figure's units
    resolvable: dict[str, NDArray[np.bool_]]  # figure <= limit: a tolerance-sized change would show
    figure: dict[str, NDArray[np.float64]]  # (q + z_power) spreads: what more data must bring under limit
    diagnosable: NDArray[np.bool_]  # some parameter resolvable; a channel that is not is never flagged
    tc_size: float  # the relative time-constant change the tolerance stands for
    factor: NDArray[np.float64]  # the floor's spreads widened by this per channel (information_factor)
    response: dict[str, NDArray[np.float64]]  # per statistic, the share of a change the estimate shows
    z_family: float = np.inf  # the normal quantile at the family-wise level (for model-based errors)
    attribution: bool = True


def _floor(
    stats: VerdictStatistics, null: NullSpread, tolerance: Tolerance, thresholds: Thresholds
) -> _Floor:
    q = floor_levels(null, thresholds)
    zp = power_level(thresholds.power)
    m = null.mean
    factor = information_factor(stats, null)  # a record that says less than the floor's scatters more
    sp = {k: v * factor for k, v in null.spread.items()}
    r = _response(stats)  # what fraction of a change this record's estimate shows, per statistic
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # a given q may be huge
        gain = np.where(1 + m["gain"] > 0, (stats.gain - m["gain"]) / (1 + m["gain"]), np.nan)
        tol = tolerance.broadcast(null.shape)
        bound = np.minimum(tol["beta_hi"], -tol["beta_lo"])
        tc_size = 1.0 if tolerance.time_constant_change is None else tolerance.time_constant_change
        figure = _figures(stats, q, sp, zp, bound, tc_size, r)
        beyond = _figures(stats, q, sp, 2 * zp, bound, tc_size, r)
    limits = {
        "gain": np.minimum(tol["alpha_hi"], -tol["alpha_lo"]),
        "time_constant": np.full(null.shape, tc_size),
        "delay": np.full(null.shape, float(tolerance.delay)),
    }
    resolvable = {p: figure[p] <= limits[p] for p in limits}  # NaN figure: not resolvable
    # what a flag needs where the figure exceeds the tolerance (see _beyond): (q + z) spreads, so 95 %
    # power takes (q + 2 z); a refitted delay there is never flagged (no figure: infinite)
    detectable = {p: np.where(resolvable[p], figure[p], beyond[p]) for p in limits}
    detectable["delay"] = np.where(resolvable["delay"] | np.isnan(stats.delay), detectable["delay"], np.inf)
    # a channel with no parameter resolvable is never flagged (see _floor_channel): no change shows
    diagnosable = resolvable["gain"] | resolvable["time_constant"] | resolvable["delay"]
    detectable = {p: np.where(diagnosable, v, np.inf) for p, v in detectable.items()}
    return _Floor(
        z_family=NormalDist().inv_cdf(family_quantile(thresholds.false_alarm, null.tests())),
        attribution=thresholds.attribution,
        limits=limits,
        resolvable=resolvable,
        figure=figure,
        diagnosable=diagnosable,
        tc_size=tc_size,
        z=z_scores(stats, null, factor),
        factor=factor,
        q=q,
        zp=zp,
        gain=gain,
        shape=stats.time_constant - m["time_constant"],
        tc=np.expm1(stats.fitted_time_constant - m["fitted_time_constant"]),
        delay=stats.delay - m["delay"],
        response=r,
        sigma=(np.nan_to_num(stats.sigma) - np.rint(np.nan_to_num(m["sigma"]))).astype(int),
        dc_gap=stats.dc_gap - m["dc_gap"],
        delay_se=np.full(null.shape, np.nan) if stats.delay_stderr is None else stats.delay_stderr,
        detectable=detectable,
    )


def _figures(stats: VerdictStatistics, q, sp, z: float, bound, tc_size: float, r) -> dict[str, np.ndarray]:
    """``(q + z)`` spreads of each parameter's statistic, in the parameter's units (relative gain and
    time-constant change, samples of delay), divided by the statistic's response ``r``
    (:func:`_response`: a change the estimate shows at a fraction of its size must be that much
    larger to move the statistic by as many spreads)."""
    fitted = np.isfinite(stats.fitted_time_constant)
    sigma_sp = np.where(sp["sigma"] > 0, sp["sigma"], 0.0)
    return {
        "gain": _scaled((q["gain"] + z) * sp["gain"], r["gain"]),
        "time_constant": np.where(
            fitted,
            np.expm1(
                _scaled(
                    (q["fitted_time_constant"] + z) * sp["fitted_time_constant"], r["fitted_time_constant"]
                )
            ),
            _scaled((q["time_constant"] + z) * sp["time_constant"] / bound * tc_size, r["time_constant"]),
        ),
        "delay": np.where(
            np.isfinite(stats.delay),
            _scaled((q["delay"] + z) * sp["delay"], r["delay"]),
            _scaled((q["sigma"] + z) * sigma_sp, r["sigma"]),
        ),
    }


def _response(stats: VerdictStatistics) -> dict[str, np.ndarray]:
    """Per statistic, the record's response (:attr:`VerdictStatistics.response`) in [0, 1]; 1 (the
    statistic moves with the change) where it was not measured or not known."""
    shape = stats.gain.shape
    given = stats.response or {}
    out = {}
    for name in RESPONSE_STATISTICS:
        r = np.asarray(given.get(name, np.full(shape, np.nan)), dtype=float)
        out[name] = np.where(np.isnan(r), 1.0, np.clip(r, 0.0, 1.0))
    return out


def _partly_shown(fl: _Floor, tol: dict, i: int, j: int) -> list[str]:
    """The parameters whose statistic moved beyond q spreads by a change within the tolerance that,
    read at full size (over the record's response r < 1), would be beyond it.

    Such a move may be a small change of the channel shown whole, a tolerance-sized one shown in
    part, or (the response is the channel's own) a neighbour's change leaking into this estimate: the
    record cannot tell, so the parameter is inconclusive rather than "unchanged" (before the response,
    a +2 sample delay shown as 0.46 samples, 14 spreads out, was called unchanged) or flagged (read at
    full size, a neighbour's delay change that moved p85's 0.15 samples flagged it on s15)."""
    t = fl.tc[i, j]
    tc_read = ("fitted_time_constant", t) if np.isfinite(t) else ("time_constant", fl.shape[i, j])
    reads = {"gain": ("gain", fl.gain[i, j]), "time_constant": tc_read, "delay": ("delay", fl.delay[i, j])}
    out = []
    for parameter, (statistic, x) in reads.items():
        r = fl.response[statistic][i, j]
        if not np.isfinite(x) or r >= 1 or _outside(fl, tol, statistic, x, i, j):
            continue
        if not _beyond(fl, statistic, parameter, i, j, False):
            continue
        if r == 0 or _outside(fl, tol, statistic, _full_size(statistic, x, r), i, j):
            out.append(parameter)
    return out


def _outside(fl: _Floor, tol: dict, statistic: str, x: float, i: int, j: int) -> bool:
    """Whether a change read as ``x`` of ``statistic`` is beyond the maintenance tolerance: α relative
    to its nominal mean (``gain``) outside ``[alpha_lo, alpha_hi]``; the refit's relative time-constant
    change (``fitted_time_constant``) beyond the tolerance's size; β (``time_constant``) outside
    ``[beta_lo, beta_hi]``; a delay change of at least the tolerance less half a sample.  The one
    gate of the parameter tests, the delay test and :func:`_partly_shown` (NaN: outside)."""
    if statistic == "gain":
        return not tol["alpha_lo"][i, j] <= x <= tol["alpha_hi"][i, j]
    if statistic == "fitted_time_constant":
        return not abs(x) <= fl.tc_size
    if statistic == "time_constant":
        return not tol["beta_lo"][i, j] <= x <= tol["beta_hi"][i, j]
    return not abs(x) < fl.limits["delay"][i, j] - 0.5


def _full_size(statistic: str, x: float, r: float) -> float:
    """A change read as ``x`` that the estimate shows at the fraction ``r > 0``, at full size: the
    refit's relative time constant scales in log units (its response is of ``log(1 + t)``)."""
    if statistic == "fitted_time_constant":
        return float(np.expm1(np.log1p(x) / r))
    return x / r


def _scaled(figure: np.ndarray, response: np.ndarray) -> np.ndarray:
    """``figure / response``, infinite where the statistic does not respond at all."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        return np.where(response > 0, figure / np.where(response > 0, response, 1.0), np.inf)


def _floor_delay(fl: _Floor, tol: dict, i: int, j: int, tol_delay: int) -> DelayVerdict:
    """The delay test against the floor: the fitted delay change beyond ``tol_delay - 1/2`` samples and
    beyond q spreads (and beyond the normal family-wise quantile times the record's own standard
    error, where known: else inconclusive); σ (whole samples) where no delay was fitted."""
    d = fl.delay[i, j]
    if np.isfinite(d):
        if not fl.resolvable["delay"][i, j]:
            # a delay the data cannot resolve at its tolerance: the fit of a response near the noise
            # has heavy tails (on an ill-conditioned plant nominal records reach 10 spreads), so no
            # change is claimed; the verdict becomes "inconclusive"
            return DelayVerdict.UNCHANGED
        if abs(fl.z["delay"][i, j]) <= fl.q["delay"][i, j] or not _outside(fl, tol, "delay", d, i, j):
            return DelayVerdict.UNCHANGED
        if abs(d) <= fl.z_family * fl.delay_se[i, j]:
            # this record's own fit cannot place the delay that well (its misfit is large whatever
            # the shift): the nominal spread does not describe it, so no change is claimed.  Its
            # error is a model-based (least-squares) one, so the normal quantile at the same
            # family-wise level applies, not the nominal draws' tail-matched t
            return DelayVerdict.INCONCLUSIVE
        return DelayVerdict.INCREASED if d > 0 else DelayVerdict.DECREASED
    if abs(fl.z["sigma"][i, j]) <= fl.q["sigma"][i, j]:
        return DelayVerdict.UNCHANGED
    return delay_verdict(int(fl.sigma[i, j]), tol_delay)


_TOL_NAMES = {"gain": "gain", "time_constant": "time-constant", "delay": "delay"}


def _reason(fl: _Floor, i: int, j: int, unresolved: list[str]) -> str:
    """Why ``unresolved`` parameters are inconclusive and what would resolve the worst of them."""
    if not unresolved:
        return ""
    limits = {p: float(fl.limits[p][i, j]) for p in unresolved}
    ratio = {p: fl.figure[p][i, j] / limits[p] for p in unresolved}
    worst = max(ratio, key=lambda p: ratio[p] if np.isfinite(ratio[p]) else np.inf)
    r = ratio[worst]
    what = ", ".join(_TOL_NAMES[p] for p in unresolved)
    if not np.isfinite(r) or r > 30:
        # beyond ~1000 times the samples no record of this kind resolves it: say so plainly
        return f"{what}: not resolved by records of this kind (more samples or movement will not do)"
    unit = "samples" if worst == "delay" else ""
    size = f"{limits[worst]:g} {unit}".strip() if unit else f"{limits[worst]:.0%}"
    return (
        f"{what}: within the noise of these data; about {r * r:.1f} times the samples, or {r:.1f} times"
        f" the input movement, would resolve a {size} {_TOL_NAMES[worst]} change"
    )


def _floor_dc_disagrees(fl: _Floor, tol: dict, dc_change, i: int, j: int) -> bool:
    """Whether a gain verdict is a shape change, tested against the floor.

    A pure gain change moves α and the DC gain alike; a shape change (a moved zero) moves α alone.
    α relative to the DC gain (``dc_gap``, ``(1 + α) Σh0 / Σh - 1``) is read against its nominal
    mean and spread: the estimator biases α and Σh differently (a regularised tail shrinks Σh) and
    estimation error scatters their ratio on every record.  It is a shape change when that ratio is
    beyond q spreads **and** either outside the tolerance's [``dc_lo``, ``dc_hi``] (the ratio a
    time-constant change at the maintenance tolerance gives on this channel; the gain tolerance
    where those are not set) or the DC-gain change it implies does not itself pass the gain
    tolerance in the verdict's direction (α moved, the gain did not).  ``dc_change`` NaN (not asked
    for) or no nominal value: no check."""
    g = fl.dc_gap[i, j]
    if np.isnan(dc_change[i, j]) or not np.isfinite(g):
        return False
    if abs(fl.z["dc_gap"][i, j]) <= fl.q["dc_gap"][i, j]:
        return False
    return shape_not_gain(fl.gain[i, j], g, tol, i, j)


def _beyond(fl: _Floor, statistic: str, parameter: str, i: int, j: int, strict: bool) -> bool:
    """Whether ``statistic`` is more than q spreads from its nominal mean; ``strict``: more than
    ``q + z_power`` spreads (its detectability figure) where ``parameter`` is not resolvable."""
    level = fl.q[statistic][i, j] + (fl.zp if strict and not fl.resolvable[parameter][i, j] else 0.0)
    return bool(abs(fl.z[statistic][i, j]) > level)


def _parameter_tests(fl: _Floor, tol: dict, dc_change, i: int, j: int, strict: bool):
    """``(gain_up, gain_down, tc_beyond)`` of one channel: each statistic beyond its level (see
    :func:`_beyond`) and its change beyond the tolerance."""
    a, b, t = fl.gain[i, j], fl.shape[i, j], fl.tc[i, j]
    sig_gain = _beyond(fl, "gain", "gain", i, j, strict)
    gain_up = bool(sig_gain and a > tol["alpha_hi"][i, j])
    gain_down = bool(sig_gain and a < tol["alpha_lo"][i, j])
    if np.isfinite(t):  # an FOPTD channel: the refit's time constant, in relative units
        big = _outside(fl, tol, "fitted_time_constant", t, i, j)
        tc_beyond = bool(_beyond(fl, "fitted_time_constant", "time_constant", i, j, strict) and big)
    else:
        outside = not np.isnan(b) and _outside(fl, tol, "time_constant", b, i, j)
        tc_beyond = bool(_beyond(fl, "time_constant", "time_constant", i, j, strict) and outside)
    if (gain_up or gain_down) and _floor_dc_disagrees(fl, tol, dc_change, i, j):
        tc_beyond = True  # α disagrees with the DC gain: the shape changed, not the gain
    return gain_up, gain_down, tc_beyond


def _floor_channel(sig, fl: _Floor, tolerance: Tolerance, tol: dict, dynamics, dc_change, i: int, j: int):
    """Verdicts of one channel against a measured noise floor (see :func:`diagnose`)."""
    delay = _floor_delay(fl, tol, i, j, tolerance.delay)
    gain_up, gain_down, tc_beyond = _parameter_tests(fl, tol, dc_change, i, j, strict=False)
    # with attribution the calibrated parameter tests decide (η's nominal spread on a weak channel
    # would hide a change they find); without it η alone, against its own spread
    attribution = fl.attribution
    eta_sig = attribution or (fl.z["eta"][i, j] > fl.q["eta"][i, j] and sig.eta[i, j] > tol["eta"][i, j])
    mismatch, tc, gain = parameter_verdicts(delay, bool(eta_sig), tc_beyond, gain_up, gain_down, attribution)
    if tc == TimeConstantVerdict.CHANGED and dynamics[i, j]:
        tc = TimeConstantVerdict.DYNAMICS
    ok = {p: bool(r[i, j]) for p, r in fl.resolvable.items()}
    moved = delay in (DelayVerdict.INCREASED, DelayVerdict.DECREASED)
    if (
        fl.attribution
        and mismatch
        and not moved
        and not any(_parameter_tests(fl, tol, dc_change, i, j, strict=True))
    ):
        # A channel is flagged only by a parameter beyond what the record resolves of it: on a
        # resolvable one the tolerance gate already asks for its figure, (q + z) spreads; on one whose
        # figure exceeds its tolerance, q spreads alone would make the noisiest estimates the easiest
        # to flag, and there the floor's few records say least about the tail (on a weak channel the
        # spread of 30 records errs by up to half).  Once flagged, the parameters beyond q share the
        # blame: a +60 % time constant at 5 spreads beside an α 12 spreads out is a time-constant
        # change, not a gain one.
        mismatch, tc, gain = False, TimeConstantVerdict.UNCHANGED, GainVerdict.UNCHANGED
    if not fl.diagnosable[i, j]:
        # the whole channel is within the noise: its statistics' tails are not to be trusted (a weak
        # channel's refit now and then collapses its time constant 11 spreads out), so no flag but a
        # gain far beyond its detectability figure (_weak_gain)
        gain = _weak_gain(fl, tol, i, j)
        mismatch, delay, tc = (
            gain != GainVerdict.UNCHANGED,
            DelayVerdict.UNCHANGED,
            TimeConstantVerdict.UNCHANGED,
        )
    if delay == DelayVerdict.UNCHANGED and not ok["delay"]:
        delay = DelayVerdict.INCONCLUSIVE
    if tc == TimeConstantVerdict.UNCHANGED and not ok["time_constant"]:
        tc = TimeConstantVerdict.INCONCLUSIVE
    if gain == GainVerdict.UNCHANGED and not ok["gain"]:
        gain = GainVerdict.INCONCLUSIVE
    unresolved = [p for p in ("gain", "time_constant", "delay") if not ok[p]]
    status = ChannelStatus.INCONCLUSIVE if len(unresolved) == 3 and not mismatch else ChannelStatus.DIAGNOSED
    detectable = {p: finite_or_none(fl.detectable[p][i, j]) for p in ("gain", "time_constant", "delay")}
    reason = _reason(fl, i, j, unresolved)
    partly = [p for p in _partly_shown(fl, tol, i, j) if p not in unresolved] if fl.diagnosable[i, j] else []
    delay, tc, gain = _unsettled(partly, delay, tc, gain)
    if partly:
        what = ", ".join(_TOL_NAMES[p] for p in partly)
        more = (
            f"{what}: moved beyond the noise within the tolerance, but this estimate shows a change in part"
        )
        reason = f"{reason}; {more}" if reason else more
    if gain in (GainVerdict.INCREASED, GainVerdict.DECREASED) and tc == TimeConstantVerdict.INCONCLUSIVE:
        # Proposition 4: a time-constant change moves α too, and these data cannot rule one out
        # (on the suite a +60 % time constant read so as a gain decrease in up to a quarter of runs)
        reason = f"gain {gain.value} or time constant changed: the time constant is not resolved; {reason}"
    return mismatch, delay, tc, gain, status, detectable, reason


def _weak_gain(fl: _Floor, tol: dict, i: int, j: int) -> GainVerdict:
    """The gain verdict of a channel with no parameter resolvable: a change only where α is beyond
    ``q + 2 z`` spreads (its detectability figure, :func:`_floor`) and beyond the gain tolerance.

    α is a least-squares slope, whose tails the floor's level q follows; a channel that nothing
    resolves at its tolerance can still change far beyond it (s15's p23, gain -0.34 under outputs of
    gains up to 2, ten times larger: α 82 spreads out, and "inconclusive" in 2 of 5 runs where only
    its delay had made it diagnosable).  Only where α shows at least ``WEAK_GAIN_RESPONSE`` of a gain
    change of its own channel: one that shows less moves mostly by what is not that channel (s15's
    p25, response 0.04, had α 10 spreads out in 2 of 100 nominal runs)."""
    level = fl.q["gain"][i, j] + 2.0 * fl.zp
    a = fl.gain[i, j]
    if fl.response["gain"][i, j] < WEAK_GAIN_RESPONSE or not abs(fl.z["gain"][i, j]) > level:
        return GainVerdict.UNCHANGED
    if a > tol["alpha_hi"][i, j]:
        return GainVerdict.INCREASED
    return GainVerdict.DECREASED if a < tol["alpha_lo"][i, j] else GainVerdict.UNCHANGED


def _unsettled(partly: list[str], delay, tc, gain):
    """``(delay, tc, gain)`` with each "unchanged" of a parameter in ``partly`` made inconclusive."""
    if "delay" in partly and delay == DelayVerdict.UNCHANGED:
        delay = DelayVerdict.INCONCLUSIVE
    if "time_constant" in partly and tc == TimeConstantVerdict.UNCHANGED:
        tc = TimeConstantVerdict.INCONCLUSIVE
    if "gain" in partly and gain == GainVerdict.UNCHANGED:
        gain = GainVerdict.INCONCLUSIVE
    return delay, tc, gain


def _floor_verdicts(sig, fl: _Floor, tolerance, dynamics, dc_change, nominal) -> dict[str, ChannelVerdict]:
    """Every present channel's verdicts against the floor applied to this record, in row-major order."""
    lv = levels(sig, nominal)
    tol = tolerance.broadcast(sig.shape)
    channels: dict[str, ChannelVerdict] = {}
    for i, j in np.argwhere(sig.present):
        mismatch, delay, tc, gain, status, detectable, reason = _floor_channel(
            sig, fl, tolerance, tol, dynamics, dc_change, i, j
        )
        v = channel_record(
            sig,
            lv,
            i,
            j,
            fl.gain[i, j],
            fl.shape[i, j],
            mismatch=mismatch,
            delay=delay,
            time_constant=tc,
            gain=gain,
            status=status,
            detectable=MappingProxyType(detectable),
            reason=reason,
        )
        channels[v.channel] = v
    return channels


def _floor_absent(
    tests: Mapping[str, AbsentChannel],
    fl: _Floor,
    stats,
    null: NullSpread,
    thresholds: Thresholds,
    tolerance: Tolerance,
):
    """The absent channels' response test against the floor: appeared when the identified gain Σh is
    more than q spreads from its nominal mean **and** beyond the gain tolerance times the largest
    model gain of its output (a coupling smaller than that is a model error of the size the tolerance
    accepts on that output; a closed loop that changed leaks that much into a pruned channel)."""
    q = fl.q["absent_gain"]
    tol = tolerance.broadcast(null.shape)
    size = np.where(np.isfinite(tol["alpha_hi"]), np.minimum(tol["alpha_hi"], -tol["alpha_lo"]), np.nan)
    # per output: the gain tolerance times its largest model gain (0 for an output with none present;
    # the products are >= 0, so 0 stands in for the absent channels without an all-NaN reduction)
    floor = np.zeros(null.shape[0])
    if stats.model_gain is not None:
        scaled = np.where(np.isfinite(size), size, 0.0) * np.abs(stats.model_gain)
        floor = np.where(np.isfinite(size), scaled, 0.0).max(axis=1)
    z = fl.z["absent_gain"]
    out = {}
    fa = thresholds.false_alarm / max(null.tests(), 1)
    for i, j in np.argwhere(np.isfinite(stats.absent_gain)):
        name = channel_name(i, j)
        if name not in tests:
            continue
        zi, qi = float(z[i, j]), float(q[i, j])
        gain = float(stats.absent_gain[i, j]) - float(null.mean["absent_gain"][i, j])
        big = abs(gain) > floor[i]
        status = ChannelStatus.APPEARED if abs(zi) > qi and big else ChannelStatus.ABSENT
        out[name] = AbsentChannel(
            name, status, gain, float(null.spread["absent_gain"][i, j] * fl.factor[i, j]), abs(zi), qi, fa
        )
    return MappingProxyType(out)


def floor_diagnosis(sig, statistics, null, nominal, tests, tolerance, thresholds, dyn, dc):
    """The channels' verdicts and the absent channels' tests against a measured noise floor."""
    _check_floor(sig, null, statistics)
    fl = _floor(statistics, null, tolerance, thresholds)  # z-scores and levels, once for both
    channels = _floor_verdicts(sig, fl, tolerance, dyn, dc, nominal)
    return channels, (_floor_absent(tests, fl, statistics, null, thresholds, tolerance) if tests else tests)


def _check_floor(sig: Signatures, null, statistics) -> None:
    if not isinstance(null, NullSpread):
        raise DiagnoseError(f"null: expected a NullSpread, got {type(null).__name__}")
    if not isinstance(statistics, VerdictStatistics):
        raise DiagnoseError("statistics: give this record's verdict_statistics(...) together with null")
    for name, shape in (("null", null.shape), ("statistics", statistics.gain.shape)):
        if shape != sig.shape:
            raise DiagnoseError(f"{name}: has {shape} channels, expected {sig.shape} to match sig")
