"""The verdict types of a diagnosis and the rules both noise floors share.

:class:`ChannelVerdict` and :class:`Diagnosis` are what :func:`diagnose.diagnose` returns;
:func:`parameter_verdicts` is Propositions 1, 3 and 4 given which tests passed, used by the
paper's levels I (:mod:`diagnose.verdict`) and by a measured floor (:mod:`diagnose.floor_verdict`)
alike, so the two differ only in how a test passes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._signatures import Signatures
from ._significance import significance
from ._validate import channel_name
from .absent import AbsentChannel, ChannelStatus
from .null import NullSpread
from .settings import Thresholds
from .tolerance import Tolerance

__all__ = [
    "ChannelVerdict",
    "DETECTABLE_UNKNOWN",
    "DelayVerdict",
    "Diagnosis",
    "GainVerdict",
    "Nominal",
    "TimeConstantVerdict",
    "channel_record",
    "delay_verdict",
    "levels",
    "parameter_verdicts",
    "shape_not_gain",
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
class Nominal:
    """The baseline's signatures (x0 of Eq. 19, zeros without a baseline) and the references of the
    changes compared with the tolerances (zeros unless ``relative_to_baseline``)."""

    eta: NDArray[np.float64]
    alpha: NDArray[np.float64]
    beta: NDArray[np.float64]
    sigma: NDArray[np.int_]
    alpha_ref: NDArray[np.float64]
    shape_ref: NDArray[np.float64]


def parameter_verdicts(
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


def channel_record(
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


def levels(sig: Signatures, nominal: Nominal) -> dict[str, NDArray[np.float64]]:
    """The significance levels I of η, α, β against the baseline (Eq. 19), reported alongside."""
    p = sig.present
    return {
        k: significance(np.where(p, getattr(sig, k), 0), np.where(p, getattr(nominal, k), 0))
        for k in ("eta", "alpha", "beta")
    }


def shape_not_gain(alpha_change: float, ratio: float, tol: dict, i: int, j: int) -> bool:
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
