"""Verdicts per channel by Propositions 1-4, with the practical thresholds of Section 4.3.

A signature is *significant* when it is beyond the nominal noise floor
(its level I against the baseline exceeds the threshold, Eq. 19 in absolute
form) **and** beyond the maintenance tolerance (Section 4.3):

* mismatch (Proposition 1): η significant (``I^η > thresholds.eta`` and
  η > ``tolerance.eta``) and - with ``thresholds.attribution`` (default) -
  the gain or time-constant test below beyond its tolerance, or a delay
  change;
* delay (Proposition 2): "increased" / "decreased" when
  ``σ - σ0 >= tolerance.delay`` / ``<= -tolerance.delay`` (σ0 of the
  baseline corrects a systematic onset offset of the estimator; it is 0
  in the paper);
* time constant (Proposition 3): "changed" when ``I^β > thresholds.beta`` and
  the β change lies outside [``beta_lo``, ``beta_hi``];
* gain (Proposition 4): "undetermined" when the time constant changed, else
  "increased" / "decreased" when ``I^α > thresholds.alpha`` and the α change
  is above ``alpha_hi`` / below ``alpha_lo``, else "unchanged".

A channel without a mismatch verdict reports all three parameters
"unchanged".  The β change is that of β / ((1 + α) max|h0|), β relative to
the channel's fitted size, so that a gain change does not read as a
time-constant change.  The significance levels I always use the raw
values, as the paper does.

With a measured noise floor (``diagnose(..., null=NullSpread, statistics=...)``,
see :mod:`diagnose.null`) the spread over independent nominal records decides
instead of the levels I: every flag needs its statistic more than q spreads
from the nominal mean, q holding the chance of any flag on a nominal record at
``thresholds.false_alarm``; the changes compared with the tolerances are taken
from the nominal mean (the estimator's bias removed); the time constant of an
FOPTD channel is read from the refit of its whole response and its delay from
the refit's fractional delay; each channel gets its detectability figures, and a
parameter without a flag whose figure exceeds its tolerance is "inconclusive"
(a channel with all three so is ``INCONCLUSIVE``).  A parameter the data cannot
resolve at its tolerance is still flagged when its test passes, except a
delay, and a channel with no parameter resolvable gets no flag at all.  With
``thresholds.attribution`` the parameter tests decide the mismatch
(η does not gate it).  Absent channels are tested against the floor too; the
levels I are still reported.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from statistics import NormalDist
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._signatures import Signatures
from ._significance import significance
from ._statistics import beta_shape
from ._validate import channel_name, finite_or_none
from .absent import AbsentChannel, ChannelStatus
from .errors import DiagnoseError
from .null import NullSpread, VerdictStatistics, family_quantile, power_level, z_scores
from .settings import Thresholds
from .tolerance import Tolerance

__all__ = [
    "ChannelVerdict",
    "DETECTABLE_UNKNOWN",
    "DelayVerdict",
    "Diagnosis",
    "GainVerdict",
    "TimeConstantVerdict",
    "delay_verdict",
    "diagnose",
]

_PARAMETERS = ("gain", "time_constant", "dynamics", "delay")
# The smallest change per parameter these data would reveal; None where no figure is computed.
DETECTABLE_UNKNOWN: Mapping[str, float | None] = MappingProxyType(
    dict.fromkeys(("gain", "time_constant", "delay"))
)


class DelayVerdict(StrEnum):
    """The delay's verdict (Proposition 2); a ``str``, so it serialises as its value."""

    UNCHANGED = "unchanged"
    INCREASED = "increased"
    DECREASED = "decreased"
    INCONCLUSIVE = "inconclusive"  # no flag, but a change of the tolerance would not have shown


class TimeConstantVerdict(StrEnum):
    """The time constant's verdict (Proposition 3): its direction is not identified."""

    UNCHANGED = "unchanged"
    CHANGED = "changed"
    DYNAMICS = "dynamics changed"  # a shape change of a channel that has no single time constant
    INCONCLUSIVE = "inconclusive"


class GainVerdict(StrEnum):
    """The gain's verdict (Proposition 4): undetermined when the time constant changed."""

    UNCHANGED = "unchanged"
    INCREASED = "increased"
    DECREASED = "decreased"
    UNDETERMINED = "undetermined"
    INCONCLUSIVE = "inconclusive"


@dataclass(frozen=True)
class ChannelVerdict:
    """Signatures, significance levels and verdicts of one channel.

    A channel that is not mismatched reports all three parameters "unchanged".

    Attributes
    ----------
    channel : str
        ``"p11"``, ``"p12"``, ...
    eta, sigma, alpha, beta : float, int, float, float
        The paper's signatures η, σ, α, β of this channel.
    alpha_change, beta_change : float
        The statistics the tolerances ``alpha_hi/lo`` and ``beta_hi/lo`` bound,
        derived from α and β: the gain change (α, or the ratio against the
        baseline with ``thresholds.relative_to_baseline``) and the change of the
        time-constant statistic β / ((1 + α) max|h0|) (NaN when the fit reversed
        the channel's sign).
    I_eta, I_alpha, I_beta : float
        Significance levels against the baseline (Eq. 19).
    mismatch : bool
    delay, time_constant, gain : DelayVerdict, TimeConstantVerdict, GainVerdict
    status : ChannelStatus
        ``DIAGNOSED`` (the verdicts above hold) or ``INCONCLUSIVE``.
    detectable : Mapping[str, float or None]
        The smallest gain, time-constant and delay change these data would
        reveal (None: not computed): relative changes for gain and time
        constant, samples for the delay.
    reason : str
        Why a parameter is inconclusive and what would resolve it ("" otherwise).
    """

    channel: str
    eta: float
    sigma: int
    alpha: float
    beta: float
    alpha_change: float
    beta_change: float
    I_eta: float
    I_alpha: float
    I_beta: float
    mismatch: bool
    delay: DelayVerdict
    time_constant: TimeConstantVerdict
    gain: GainVerdict
    status: ChannelStatus = ChannelStatus.DIAGNOSED
    detectable: Mapping[str, float | None] = field(default_factory=lambda: DETECTABLE_UNKNOWN)
    reason: str = ""

    def as_dict(self) -> dict[str, Any]:
        """The JSON record (keys eta, sigma, alpha, beta, I_eta, I_alpha, I_beta, mismatch, delay,
        time_constant, gain, status, detectable); the caller adds the input and output names."""
        keys = ("eta", "sigma", "alpha", "beta", "I_eta", "I_alpha", "I_beta")
        out: dict[str, Any] = {k: getattr(self, k) for k in keys}
        out.update(mismatch=self.mismatch, delay=self.delay, time_constant=self.time_constant, gain=self.gain)
        out.update(status=self.status, detectable=dict(self.detectable))
        if self.reason:
            out["reason"] = self.reason
        return out

    def changed(self) -> list[str]:
        """Parameters flagged as changed, in the order gain, time_constant, delay ("undetermined" is not)."""
        flags = {
            "gain": self.gain in (GainVerdict.INCREASED, GainVerdict.DECREASED),
            "time_constant": self.time_constant == TimeConstantVerdict.CHANGED,
            "dynamics": self.time_constant == TimeConstantVerdict.DYNAMICS,
            "delay": self.delay in (DelayVerdict.INCREASED, DelayVerdict.DECREASED),
        }
        return [p for p in _PARAMETERS if flags[p]]


@dataclass(frozen=True, eq=False)
class Diagnosis:
    """The verdicts of every channel present in the model.

    Attributes
    ----------
    channels : Mapping[str, ChannelVerdict]
        Keyed ``"p11"``, ``"p12"``, ... in row-major order.
    absent : tuple of str
        Channels with h0 ≡ 0 (absent from the model): no signatures, no Propositions 1-4.
    thresholds, tolerance
        The settings used.
    baseline_used : bool
        Whether a nominal baseline set the noise floor.
    absent_channels : Mapping[str, AbsentChannel]
        The test of each absent channel for a response in the data (see
        :func:`absent_channels`); empty when it was not run.
    null : NullSpread or None
        The measured noise floor the verdicts were tested against, if any.
    """

    channels: Mapping[str, ChannelVerdict]
    absent: tuple[str, ...]
    thresholds: Thresholds
    tolerance: Tolerance
    baseline_used: bool
    absent_channels: Mapping[str, AbsentChannel] = field(default_factory=lambda: MappingProxyType({}))
    null: NullSpread | None = None

    @property
    def inconclusive(self) -> tuple[str, ...]:
        """Channels whose every parameter is inconclusive (no change worth maintenance would show)."""
        return tuple(k for k, v in self.channels.items() if v.status == ChannelStatus.INCONCLUSIVE)

    @property
    def mismatched(self) -> tuple[str, ...]:
        """Names of the channels found mismatched, appeared ones included."""
        found = {k for k, v in self.channels.items() if v.mismatch} | set(self.appeared)
        return tuple(k for k in sorted(found, key=_row_major))

    @property
    def appeared(self) -> tuple[str, ...]:
        """Channels absent from the model whose identified response is significantly nonzero."""
        return tuple(k for k, a in self.absent_channels.items() if a.status == ChannelStatus.APPEARED)

    def conclusions(self) -> dict[str, list[str]]:
        """Changed parameters per channel, the form of the paper's conclusions.

        E.g. ``{"p11": ["gain"], "p12": ["time_constant", "delay"]}``; an
        "undetermined" gain is not listed and channels with nothing flagged are omitted.
        A channel that appeared lists ``["gain"]``: its gain moved away from the model's 0.
        """
        out = {k: v.changed() for k, v in self.channels.items() if v.changed()}
        out.update({k: ["gain"] for k in self.appeared})
        return {k: out[k] for k in sorted(out, key=_row_major)}

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """``{channel: ChannelVerdict.as_dict()}``."""
        return {k: v.as_dict() for k, v in self.channels.items()}


def _row_major(name: str) -> tuple[int, int]:
    """Sort key of a channel name: ``p{i}{j}`` (both below 10) or ``p{i}_{j}`` (see ``channel_name``)."""
    body = name[1:]
    i, j = body.split("_") if "_" in body else (body[0], body[1:])
    return int(i), int(j)


def delay_verdict(shift: int, min_shift: int) -> DelayVerdict:
    """Proposition 2 with a tolerance: "increased" / "decreased" once |shift| >= ``min_shift`` samples."""
    if shift >= min_shift:
        return DelayVerdict.INCREASED
    if shift <= -min_shift:
        return DelayVerdict.DECREASED
    return DelayVerdict.UNCHANGED


@dataclass(frozen=True, eq=False)
class _Nominal:
    """The baseline's signatures (x0 of Eq. 19, zeros without a baseline) and the references of the
    changes compared with the tolerances (zeros unless ``relative_to_baseline``)."""

    eta: NDArray[np.float64]
    alpha: NDArray[np.float64]
    beta: NDArray[np.float64]
    sigma: NDArray[np.int_]
    alpha_ref: NDArray[np.float64]
    shape_ref: NDArray[np.float64]


def _check_arguments(
    sig: Signatures, baseline: Signatures | None, tolerance: Tolerance, thresholds: Thresholds
) -> None:
    for name, v, cls in (
        ("sig", sig, Signatures),
        ("tolerance", tolerance, Tolerance),
        ("thresholds", thresholds, Thresholds),
    ):
        if not isinstance(v, cls):
            raise DiagnoseError(f"{name}: expected a {cls.__name__}, got {type(v).__name__}")
    if baseline is None:
        return
    if not isinstance(baseline, Signatures):
        raise DiagnoseError(f"baseline: expected Signatures or None, got {type(baseline).__name__}")
    if baseline.shape != sig.shape:
        raise DiagnoseError(f"baseline: has {baseline.shape} channels, expected {sig.shape} to match sig")
    differ = baseline.present != sig.present
    if np.any(differ):
        i, j = np.argwhere(differ)[0]
        raise DiagnoseError(
            f"baseline: channel {channel_name(i, j)} is absent in one model and present in the other;"
            " compute both against the same h0"
        )


def _nominal(sig: Signatures, baseline: Signatures | None, thresholds: Thresholds) -> _Nominal:
    shape = sig.shape
    if baseline is None:
        eta0 = alpha0 = beta0 = shape0 = np.zeros(shape)
        sigma0 = np.zeros(shape, dtype=int)
    else:
        eta0, alpha0, beta0, sigma0 = baseline.eta, baseline.alpha, baseline.beta, baseline.sigma
        shape0 = beta_shape(baseline.beta, baseline.alpha, baseline.h0_peak)
    if not thresholds.relative_to_baseline:
        return _Nominal(eta0, alpha0, beta0, sigma0, np.zeros(shape), np.zeros(shape))
    low = sig.present & (alpha0 <= -1)
    if np.any(low):
        i, j = np.argwhere(low)[0]
        raise DiagnoseError(
            f"baseline: alpha of {channel_name(i, j)} is {alpha0[i, j]}; a nominal gain ratio"
            " 1 + α <= 0 cannot correct anything (use relative_to_baseline = false)"
        )
    return _Nominal(eta0, alpha0, beta0, sigma0, alpha0, shape0)


def _parameter_verdicts(
    delay: DelayVerdict, eta_sig: bool, tc_beyond: bool, gain_up: bool, gain_down: bool, attribution: bool
) -> tuple[bool, TimeConstantVerdict, GainVerdict]:
    """Propositions 1, 3 and 4 for one channel, given which tests passed: (mismatch, tc, gain)."""
    explained = tc_beyond or gain_up or gain_down or not attribution
    mismatch = bool((eta_sig and explained) or delay in (DelayVerdict.INCREASED, DelayVerdict.DECREASED))
    if not mismatch:
        return False, TimeConstantVerdict.UNCHANGED, GainVerdict.UNCHANGED
    if tc_beyond:
        return True, TimeConstantVerdict.CHANGED, GainVerdict.UNDETERMINED
    if gain_up:
        return True, TimeConstantVerdict.UNCHANGED, GainVerdict.INCREASED
    if gain_down:
        return True, TimeConstantVerdict.UNCHANGED, GainVerdict.DECREASED
    return True, TimeConstantVerdict.UNCHANGED, GainVerdict.UNCHANGED


def _verdict(
    sig: Signatures, levels, i: int, j: int, alpha_change, beta_change, **verdicts
) -> ChannelVerdict:
    """One channel's :class:`ChannelVerdict`: its signatures and levels I, the changes compared with
    the tolerances, and ``verdicts`` (mismatch, delay, time_constant, gain and optional fields)."""
    return ChannelVerdict(
        channel=channel_name(i, j),
        eta=float(sig.eta[i, j]),
        sigma=int(sig.sigma[i, j]),
        alpha=float(sig.alpha[i, j]),
        beta=float(sig.beta[i, j]),
        alpha_change=float(alpha_change),
        beta_change=float(beta_change),
        I_eta=float(levels["eta"][i, j]),
        I_alpha=float(levels["alpha"][i, j]),
        I_beta=float(levels["beta"][i, j]),
        **verdicts,
    )


def _channel_verdicts(
    sig: Signatures, nominal: _Nominal, tolerance: Tolerance, thresholds: Thresholds, dynamics, dc_change
) -> dict[str, ChannelVerdict]:
    """Every present channel's :class:`ChannelVerdict`, in row-major order."""
    present = sig.present
    with np.errstate(invalid="ignore", divide="ignore"):
        # the change relative to nominal: the estimator's own gain bias is a ratio, its β offset a shift
        ref = nominal.alpha_ref
        alpha_change = np.where(present, (sig.alpha - ref) / (1.0 + ref), np.nan)
        beta_change = beta_shape(sig.beta, sig.alpha, sig.h0_peak) - nominal.shape_ref
    tol = tolerance.broadcast(sig.shape)
    levels = _levels(sig, nominal)
    i_eta, i_alpha, i_beta = levels["eta"], levels["alpha"], levels["beta"]
    shift = sig.sigma - nominal.sigma
    channels: dict[str, ChannelVerdict] = {}
    for i, j in np.argwhere(present):
        delay = delay_verdict(shift[i, j], tolerance.delay)
        eta_sig = i_eta[i, j] > thresholds.eta and sig.eta[i, j] > tol["eta"][i, j]
        b, a = beta_change[i, j], alpha_change[i, j]
        # NaN: the fit reversed the channel's sign, its shape cannot be read (the gain can)
        outside = not np.isnan(b) and not tol["beta_lo"][i, j] <= b <= tol["beta_hi"][i, j]
        tc_beyond = bool(i_beta[i, j] > thresholds.beta and outside)
        gain_up = bool(i_alpha[i, j] > thresholds.alpha and a > tol["alpha_hi"][i, j])
        gain_down = bool(i_alpha[i, j] > thresholds.alpha and a < tol["alpha_lo"][i, j])
        if (gain_up or gain_down) and _dc_disagrees(sig.alpha[i, j], a, dc_change[i, j], tol, i, j):
            tc_beyond = True  # α disagrees with the DC gain: the shape changed, not the gain
        mismatch, tc, gain = _parameter_verdicts(
            delay, bool(eta_sig), tc_beyond, gain_up, gain_down, thresholds.attribution
        )
        tc = TimeConstantVerdict.DYNAMICS if tc == "changed" and dynamics[i, j] else tc
        v = _verdict(sig, levels, i, j, a, b, mismatch=mismatch, delay=delay, time_constant=tc, gain=gain)
        channels[v.channel] = v
    return channels


def _dc_disagrees(alpha: float, alpha_change: float, dc: float, tol: dict, i: int, j: int) -> bool:
    """Without a measured floor: α change and DC-gain change ``dc`` more than the gain tolerance apart
    and, with the tolerance's [``dc_lo``, ``dc_hi``] set, the shape-not-gain test of
    :func:`_shape_not_gain` on α relative to the DC gain.  NaN ``dc``: no check."""
    if np.isnan(dc) or abs(alpha_change - dc) <= max(tol["alpha_hi"][i, j], -tol["alpha_lo"][i, j]):
        return False
    if "dc_hi" not in tol or dc <= -1.0:
        return True
    return _shape_not_gain(alpha_change, (1.0 + alpha) / (1.0 + dc) - 1.0, tol, i, j)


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
    detectable: dict[str, NDArray[np.float64]]
    limits: dict[str, NDArray[np.float64]]  # each parameter's tolerance, in the figure's units
    resolvable: dict[str, NDArray[np.bool_]]  # figure <= limit: a tolerance-sized change would show
    tc_size: float  # the relative time-constant change the tolerance stands for
    z_family: float = np.inf  # the normal quantile at the family-wise level (for model-based errors)
    attribution: bool = True


def _floor(
    stats: VerdictStatistics, null: NullSpread, tolerance: Tolerance, thresholds: Thresholds
) -> _Floor:
    q = null.levels(thresholds.false_alarm)
    zp = power_level(thresholds.power)
    m, sp = null.mean, null.spread
    with np.errstate(invalid="ignore", divide="ignore"):
        gain = np.where(1 + m["gain"] > 0, (stats.gain - m["gain"]) / (1 + m["gain"]), np.nan)
        tol = tolerance.broadcast(null.shape)
        bound = np.minimum(tol["beta_hi"], -tol["beta_lo"])
        tc_size = 1.0 if tolerance.time_constant_change is None else tolerance.time_constant_change
        sigma_sp = np.where(sp["sigma"] > 0, sp["sigma"], 0.0)
        fitted = np.isfinite(stats.fitted_time_constant)
        detectable = {
            "gain": (q["gain"] + zp) * sp["gain"],
            "time_constant": np.where(
                fitted,
                np.expm1((q["fitted_time_constant"] + zp) * sp["fitted_time_constant"]),
                (q["time_constant"] + zp) * sp["time_constant"] / bound * tc_size,
            ),
            "delay": np.where(
                np.isfinite(stats.delay), (q["delay"] + zp) * sp["delay"], (q["sigma"] + zp) * sigma_sp
            ),
        }
    limits = {
        "gain": np.minimum(tol["alpha_hi"], -tol["alpha_lo"]),
        "time_constant": np.full(null.shape, tc_size),
        "delay": np.full(null.shape, float(tolerance.delay)),
    }
    return _Floor(
        z_family=NormalDist().inv_cdf(family_quantile(thresholds.false_alarm, null.tests())),
        attribution=thresholds.attribution,
        limits=limits,
        resolvable={p: detectable[p] <= limits[p] for p in limits},  # NaN figure: not resolvable
        tc_size=tc_size,
        z=z_scores(stats, null),
        q=q,
        zp=zp,
        gain=gain,
        shape=stats.time_constant - m["time_constant"],
        tc=np.expm1(stats.fitted_time_constant - m["fitted_time_constant"]),
        delay=stats.delay - m["delay"],
        sigma=(np.nan_to_num(stats.sigma) - np.rint(np.nan_to_num(m["sigma"]))).astype(int),
        dc_gap=stats.dc_gap - m["dc_gap"],
        delay_se=np.full(null.shape, np.nan) if stats.delay_stderr is None else stats.delay_stderr,
        detectable=detectable,
    )


def _floor_delay(fl: _Floor, i: int, j: int, tol_delay: int) -> DelayVerdict:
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
        if abs(fl.z["delay"][i, j]) <= fl.q["delay"][i, j] or abs(d) < tol_delay - 0.5:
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
    ratio = {p: fl.detectable[p][i, j] / limits[p] for p in unresolved}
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
    return _shape_not_gain(fl.gain[i, j], g, tol, i, j)


def _shape_not_gain(alpha_change: float, ratio: float, tol: dict, i: int, j: int) -> bool:
    """Given a gain verdict from ``alpha_change`` and α relative to the DC gain ``ratio``: whether
    ``ratio`` lies outside [``dc_lo``, ``dc_hi``] (the gain tolerance without those) or the
    DC-gain change ``(1 + alpha_change) / (1 + ratio) - 1`` fails the gain tolerance in the
    direction of ``alpha_change``."""
    lo, hi = (
        (tol["dc_lo"][i, j], tol["dc_hi"][i, j])
        if "dc_hi" in tol
        else (tol["alpha_lo"][i, j], tol["alpha_hi"][i, j])
    )
    if not lo <= ratio <= hi:
        return True
    dc = (1.0 + alpha_change) / (1.0 + ratio) - 1.0
    return bool(dc <= tol["alpha_hi"][i, j] if alpha_change > 0 else dc >= tol["alpha_lo"][i, j])


def _floor_channel(sig, fl: _Floor, tolerance: Tolerance, tol: dict, dynamics, dc_change, i: int, j: int):
    """Verdicts of one channel against a measured noise floor (see :func:`diagnose`)."""
    delay = _floor_delay(fl, i, j, tolerance.delay)
    a, b, t = fl.gain[i, j], fl.shape[i, j], fl.tc[i, j]
    sig_gain = abs(fl.z["gain"][i, j]) > fl.q["gain"][i, j]
    gain_up = bool(sig_gain and a > tol["alpha_hi"][i, j])
    gain_down = bool(sig_gain and a < tol["alpha_lo"][i, j])
    if np.isfinite(t):  # an FOPTD channel: the refit's time constant, in relative units
        big = abs(t) > fl.tc_size
        tc_beyond = bool(abs(fl.z["fitted_time_constant"][i, j]) > fl.q["fitted_time_constant"][i, j] and big)
    else:
        outside = not np.isnan(b) and not tol["beta_lo"][i, j] <= b <= tol["beta_hi"][i, j]
        tc_beyond = bool(abs(fl.z["time_constant"][i, j]) > fl.q["time_constant"][i, j] and outside)
    if (gain_up or gain_down) and _floor_dc_disagrees(fl, tol, dc_change, i, j):
        tc_beyond = True  # α disagrees with the DC gain: the shape changed, not the gain
    # with attribution the calibrated parameter tests decide (η's nominal spread on a weak channel
    # would hide a change they find); without it η alone, against its own spread
    attribution = fl.attribution
    eta_sig = attribution or (fl.z["eta"][i, j] > fl.q["eta"][i, j] and sig.eta[i, j] > tol["eta"][i, j])
    mismatch, tc, gain = _parameter_verdicts(delay, bool(eta_sig), tc_beyond, gain_up, gain_down, attribution)
    if tc == TimeConstantVerdict.CHANGED and dynamics[i, j]:
        tc = TimeConstantVerdict.DYNAMICS
    ok = {p: bool(r[i, j]) for p, r in fl.resolvable.items()}
    if not any(ok.values()):
        # the whole channel is within the noise: its statistics' tails are not to be trusted (a weak
        # channel's refit now and then collapses its time constant 11 spreads out), so no flag
        mismatch, delay, tc, gain = (
            False,
            DelayVerdict.UNCHANGED,
            TimeConstantVerdict.UNCHANGED,
            GainVerdict.UNCHANGED,
        )
    if delay == DelayVerdict.UNCHANGED and not ok["delay"]:
        delay = DelayVerdict.INCONCLUSIVE
    if tc == TimeConstantVerdict.UNCHANGED and not ok["time_constant"]:
        tc = TimeConstantVerdict.INCONCLUSIVE
    if gain == GainVerdict.UNCHANGED and not ok["gain"]:
        gain = GainVerdict.INCONCLUSIVE
    unresolved = [p for p in ("gain", "time_constant", "delay") if not ok[p]]
    status = ChannelStatus.INCONCLUSIVE if len(unresolved) == 3 else ChannelStatus.DIAGNOSED
    detectable = {p: finite_or_none(fl.detectable[p][i, j]) for p in ("gain", "time_constant", "delay")}
    return mismatch, delay, tc, gain, status, detectable, _reason(fl, i, j, unresolved)


def _levels(sig: Signatures, nominal: _Nominal) -> dict[str, NDArray[np.float64]]:
    """The significance levels I of η, α, β against the baseline (Eq. 19), reported alongside."""
    p = sig.present
    return {
        k: significance(np.where(p, getattr(sig, k), 0), np.where(p, getattr(nominal, k), 0))
        for k in ("eta", "alpha", "beta")
    }


def _floor_verdicts(
    sig, stats, null, tolerance, thresholds, dynamics, dc_change, nominal
) -> dict[str, ChannelVerdict]:
    """Every present channel's verdicts against a measured noise floor, in row-major order."""
    fl = _floor(stats, null, tolerance, thresholds)
    levels = _levels(sig, nominal)
    tol = tolerance.broadcast(sig.shape)
    channels: dict[str, ChannelVerdict] = {}
    for i, j in np.argwhere(sig.present):
        mismatch, delay, tc, gain, status, detectable, reason = _floor_channel(
            sig, fl, tolerance, tol, dynamics, dc_change, i, j
        )
        v = _verdict(
            sig,
            levels,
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
    tests: Mapping[str, AbsentChannel], stats, null: NullSpread, thresholds: Thresholds, tolerance: Tolerance
):
    """The absent channels' response test against the floor: appeared when the identified gain Σh is
    more than q spreads from its nominal mean **and** beyond the gain tolerance times the largest
    model gain of its output (a coupling smaller than that is a model error of the size the tolerance
    accepts on that output; a closed loop that changed leaks that much into a pruned channel)."""
    q = null.levels(thresholds.false_alarm)["absent_gain"]
    tol = tolerance.broadcast(null.shape)
    size = np.where(np.isfinite(tol["alpha_hi"]), np.minimum(tol["alpha_hi"], -tol["alpha_lo"]), np.nan)
    # per output: the gain tolerance times its largest model gain (0 for an output with none present;
    # the products are >= 0, so 0 stands in for the absent channels without an all-NaN reduction)
    floor = np.zeros(null.shape[0])
    if stats.model_gain is not None:
        scaled = np.where(np.isfinite(size), size, 0.0) * np.abs(stats.model_gain)
        floor = np.where(np.isfinite(size), scaled, 0.0).max(axis=1)
    z = z_scores(stats, null)["absent_gain"]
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
            name, status, gain, float(null.spread["absent_gain"][i, j]), abs(zi), qi, fa
        )
    return MappingProxyType(out)


def diagnose(
    sig: Signatures,
    *,
    baseline: Signatures | None = None,
    tolerance: Tolerance,
    thresholds: Thresholds | None = None,
    absent_tests: Mapping[str, AbsentChannel] | None = None,
    dynamics: ArrayLike | None = None,
    dc_change: ArrayLike | None = None,
    null: NullSpread | None = None,
    statistics: VerdictStatistics | None = None,
) -> Diagnosis:
    """Which channels are mismatched and which FOPTD parameter changed.

    The rules (Propositions 1-4 with the tolerances of Section 4.3) are set out in the
    module docstring of :mod:`diagnose.verdict`.

    Parameters
    ----------
    sig : Signatures
        Of the monitored data against the control model.
    baseline : Signatures, optional
        Of nominal data against the same model: its η, α, β are the x0 of the
        levels I.  Without it x0 = 0 and σ0 = 0 (I is 1 for every nonzero x) and
        only the tolerances apply.
    tolerance : Tolerance
        Maintenance tolerances, e.g. :meth:`Tolerance.from_model`.
    thresholds : Thresholds, optional
        Noise-floor thresholds; default ``Thresholds()``.
    absent_tests : Mapping[str, AbsentChannel], optional
        The :func:`absent_channels` test of the channels the model lacks (its
        keys must be exactly those channels); kept in ``Diagnosis.absent_channels``.
    dynamics : (outputs, inputs) array_like of bool, optional
        Channels with no single time constant (lead-lag, underdamped, non-parametric):
        their shape change is "dynamics changed".
    dc_change : (outputs, inputs) array_like, optional
        The DC-gain change ``Σh / Σh0 - 1`` over the same lags: where a gain
        verdict's α change differs from it by more than the gain tolerance, the
        shape changed (a moved zero reads as a gain change in the aligned fit) and
        it is reported as such.  NaN entries skip the check.
    null : NullSpread, optional
        A measured noise floor (:mod:`diagnose.null`): it decides instead of the
        levels I, as the module docstring says ("With a measured noise floor").
    statistics : VerdictStatistics
        This record's statistics (:func:`verdict_statistics`); required with ``null``.

    Returns
    -------
    Diagnosis

    Raises
    ------
    DiagnoseError
        Wrong argument types, or baseline or tolerance shapes or channels that do
        not match ``sig``.

    Notes
    -----
    ``thresholds.relative_to_baseline`` turns the α of Table 2 (true 20, 5, 50, 2 %),
    0.1615, 0.0233, 0.3912, -0.0180, into 0.189, 0.054, 0.473, 0.022.
    """
    thresholds = Thresholds() if thresholds is None else thresholds
    _check_arguments(sig, baseline, tolerance, thresholds)
    dyn, dc = _structure(sig.shape, dynamics, dc_change)
    absent = tuple(name for name, p in zip(sig.channels, sig.present.ravel(), strict=True) if not p)
    tests = _absent_tests(absent_tests, absent)
    nominal = _nominal(sig, baseline, thresholds)
    if null is None:
        channels = _channel_verdicts(sig, nominal, tolerance, thresholds, dyn, dc)
    else:
        channels, tests = _with_floor(sig, statistics, null, tolerance, thresholds, dyn, dc, nominal, tests)
    return Diagnosis(
        channels=MappingProxyType(channels),
        absent=absent,
        thresholds=thresholds,
        tolerance=tolerance,
        baseline_used=baseline is not None,
        absent_channels=tests,
        null=null,
    )


def _with_floor(sig, statistics, null, tolerance, thresholds, dyn, dc, nominal, tests):
    """The channels' verdicts and the absent channels' tests against a measured noise floor."""
    _check_floor(sig, null, statistics)
    channels = _floor_verdicts(sig, statistics, null, tolerance, thresholds, dyn, dc, nominal)
    return channels, (_floor_absent(tests, statistics, null, thresholds, tolerance) if tests else tests)


def _check_floor(sig: Signatures, null, statistics) -> None:
    if not isinstance(null, NullSpread):
        raise DiagnoseError(f"null: expected a NullSpread, got {type(null).__name__}")
    if not isinstance(statistics, VerdictStatistics):
        raise DiagnoseError("statistics: give this record's verdict_statistics(...) together with null")
    for name, shape in (("null", null.shape), ("statistics", statistics.gain.shape)):
        if shape != sig.shape:
            raise DiagnoseError(f"{name}: has {shape} channels, expected {sig.shape} to match sig")


def _structure(
    shape: tuple[int, int], dynamics: ArrayLike | None, dc_change: ArrayLike | None
) -> tuple[np.ndarray, np.ndarray]:
    """``dynamics`` as a bool matrix (default none) and ``dc_change`` as floats (default NaN: no check)."""
    dyn = (
        np.zeros(shape, dtype=bool)
        if dynamics is None
        else np.broadcast_to(np.asarray(dynamics, dtype=bool), shape)
    )
    dc = (
        np.full(shape, np.nan)
        if dc_change is None
        else np.broadcast_to(np.asarray(dc_change, dtype=float), shape)
    )
    return dyn, dc


def _absent_tests(absent_tests: Mapping[str, AbsentChannel] | None, absent: tuple[str, ...]):
    """``absent_tests`` as a read-only mapping, or a :class:`DiagnoseError` unless it covers ``absent``."""
    tests = MappingProxyType({} if absent_tests is None else dict(absent_tests))
    if tests and set(tests) != set(absent):
        raise DiagnoseError(
            f"absent_tests: covers {sorted(tests)}, but the channels absent from the model are"
            f" {list(absent)}; compute it against the same h0"
        )
    return tests
