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

This module holds the paper's levels-I path and :func:`diagnose`; the verdict types and the
rules both paths share are in :mod:`diagnose.channel_verdict`, the floor path in
:mod:`diagnose.floor_verdict`.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike

from ._signatures import Signatures
from ._statistics import beta_shape
from ._validate import channel_name
from .absent import AbsentChannel
from .channel_verdict import (
    DETECTABLE_UNKNOWN,
    ChannelVerdict,
    DelayVerdict,
    Diagnosis,
    GainVerdict,
    Nominal,
    TimeConstantVerdict,
    channel_record,
    delay_verdict,
    levels,
    parameter_verdicts,
    shape_not_gain,
)
from .errors import DiagnoseError
from .floor_verdict import floor_diagnosis
from .null import NullSpread, VerdictStatistics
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


def _nominal(sig: Signatures, baseline: Signatures | None, thresholds: Thresholds) -> Nominal:
    shape = sig.shape
    if baseline is None:
        eta0 = alpha0 = beta0 = shape0 = np.zeros(shape)
        sigma0 = np.zeros(shape, dtype=int)
    else:
        eta0, alpha0, beta0, sigma0 = baseline.eta, baseline.alpha, baseline.beta, baseline.sigma
        shape0 = beta_shape(baseline.beta, baseline.alpha, baseline.h0_peak)
    if not thresholds.relative_to_baseline:
        return Nominal(eta0, alpha0, beta0, sigma0, np.zeros(shape), np.zeros(shape))
    low = sig.present & (alpha0 <= -1)
    if np.any(low):
        i, j = np.argwhere(low)[0]
        raise DiagnoseError(
            f"baseline: alpha of {channel_name(i, j)} is {alpha0[i, j]}; a nominal gain ratio"
            " 1 + α <= 0 cannot correct anything (use relative_to_baseline = false)"
        )
    return Nominal(eta0, alpha0, beta0, sigma0, alpha0, shape0)


def _channel_verdicts(
    sig: Signatures, nominal: Nominal, tolerance: Tolerance, thresholds: Thresholds, dynamics, dc_change
) -> dict[str, ChannelVerdict]:
    """Every present channel's :class:`ChannelVerdict`, in row-major order."""
    present = sig.present
    with np.errstate(invalid="ignore", divide="ignore"):
        # the change relative to nominal: the estimator's own gain bias is a ratio, its β offset a shift
        ref = nominal.alpha_ref
        alpha_change = np.where(present, (sig.alpha - ref) / (1.0 + ref), np.nan)
        beta_change = beta_shape(sig.beta, sig.alpha, sig.h0_peak) - nominal.shape_ref
    tol = tolerance.broadcast(sig.shape)
    lv = levels(sig, nominal)
    i_eta, i_alpha, i_beta = lv["eta"], lv["alpha"], lv["beta"]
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
        mismatch, tc, gain = parameter_verdicts(
            delay, bool(eta_sig), tc_beyond, gain_up, gain_down, thresholds.attribution
        )
        tc = TimeConstantVerdict.DYNAMICS if tc == "changed" and dynamics[i, j] else tc
        v = channel_record(sig, lv, i, j, a, b, mismatch=mismatch, delay=delay, time_constant=tc, gain=gain)
        channels[v.channel] = v
    return channels


def _dc_disagrees(alpha: float, alpha_change: float, dc: float, tol: dict, i: int, j: int) -> bool:
    """Without a measured floor: α change and DC-gain change ``dc`` more than the gain tolerance apart
    and, with the tolerance's [``dc_lo``, ``dc_hi``] set, the shape-not-gain test of
    :func:`diagnose.channel_verdict.shape_not_gain` on α relative to the DC gain.  NaN ``dc``: no check."""
    if np.isnan(dc) or abs(alpha_change - dc) <= max(tol["alpha_hi"][i, j], -tol["alpha_lo"][i, j]):
        return False
    if "dc_hi" not in tol or dc <= -1.0:
        return True
    return shape_not_gain(alpha_change, (1.0 + alpha) / (1.0 + dc) - 1.0, tol, i, j)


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

    The rules (Propositions 1-4, tolerances of Section 4.3) are in :mod:`diagnose.verdict`'s docstring.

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
    rules = (tolerance, thresholds, *_structure(sig.shape, dynamics, dc_change))
    absent = tuple(name for name, p in zip(sig.channels, sig.present.ravel(), strict=True) if not p)
    tests = _absent_tests(absent_tests, absent)
    nominal = _nominal(sig, baseline, thresholds)
    if null is None:
        channels = _channel_verdicts(sig, nominal, *rules)
    else:
        channels, tests = floor_diagnosis(sig, statistics, null, nominal, tests, *rules)
    return Diagnosis(
        channels=MappingProxyType(channels),
        absent=absent,
        thresholds=thresholds,
        tolerance=tolerance,
        baseline_used=baseline is not None,
        absent_channels=tests,
        null=null,
    )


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
