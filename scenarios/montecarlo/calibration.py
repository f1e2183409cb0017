"""Thresholds from nominal runs, power curves and ROC curves, all from stored Monte Carlo records.

A record keeps the signatures η, σ, α, β of the monitored run and of its own
baseline run, so any run can be diagnosed again offline with other thresholds
or tolerances (:func:`rediagnose`): a threshold sweep costs no new simulation.

Calibration (:func:`calibrate`).  On nominal runs (no mismatch) a channel raises
a false alarm on a verdict only when its level I exceeds the threshold *and*
its signature is beyond the maintenance tolerance.  Per channel the statistic
is I where the signature is beyond tolerance and -1 (cannot alarm) elsewhere;
the threshold is its empirical quantile leaving at most ``floor(p n)`` of ``n``
runs above it, so the false-alarm rate of that verdict is at most ``p`` on
these runs (mismatch: ``I^η``; gain: ``I^α``; time constant: ``I^β``).  The
diagnosis takes one threshold per signature, so the one to paste is the largest
over the channels.  Delay verdicts have no threshold (σ is an integer shift):
their nominal rate is reported.

Detection limits (:func:`calibrate_bands`).  The levels I compare a signature
with one noisy baseline draw, so they separate small changes poorly.  For the
smallest change the data can reveal, the bands themselves are calibrated
instead: per channel, the range nominal runs keep the gain change α and the
time-constant statistic ``beta_shape`` within, at ``false_alarm / 4`` in each
tail.  Diagnosed with these bands as the tolerance (η does not gate; with
attribution a mismatch then needs α or β outside its band), a nominal run raises
a gain or time-constant alarm at most ``false_alarm / 2`` and a mismatch at most
``false_alarm`` of the time; the power curves under these bands give the
smallest detectable change per channel.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from mpm_testbed import diagnose, sim

from ..errors import ScenarioError
from ..schema import Scenario
from ..tolerance import ParameterChange
from .record import RunRecord
from .truth import VERDICTS

__all__ = [
    "THRESHOLD_OF",
    "Calibration",
    "calibrate",
    "calibrate_bands",
    "flag_rates",
    "power_table",
    "StoredRun",
    "rediagnose",
    "roc_curves",
    "scenario_thresholds",
    "scenario_tolerance",
]

# Which threshold decides which verdict.
THRESHOLD_OF = {"mismatch": "eta", "gain": "alpha", "time_constant": "beta"}
_NULL = ("unchanged", False)
_CAP = 0.999  # thresholds must be < 1


def scenario_tolerance(scenario: Scenario, change: ParameterChange | None = None) -> diagnose.Tolerance:
    """The scenario's maintenance tolerance (or ``change``) mapped through its control model."""
    change = scenario.tolerance if change is None else change
    return change.tolerance(scenario.model, scenario.lags)


def _signatures(per_channel: Mapping[str, Mapping[str, float]], peak: Mapping[str, float], shape):
    arrays = {k: np.full(shape, np.nan) for k in ("eta", "alpha", "beta")}
    sigma, h0_peak = np.zeros(shape, dtype=int), np.zeros(shape)
    for i in range(shape[0]):
        for j in range(shape[1]):
            name = sim.channel_name(i, j)
            if name not in per_channel:
                continue
            for k in arrays:
                arrays[k][i, j] = per_channel[name][k]
            sigma[i, j] = per_channel[name]["sigma"]
            h0_peak[i, j] = peak[name]
    return diagnose.Signatures(
        eta=arrays["eta"], sigma=sigma, alpha=arrays["alpha"], beta=arrays["beta"], h0_peak=h0_peak
    )


def rediagnose(
    record: RunRecord,
    scenario: Scenario,
    *,
    thresholds: diagnose.Thresholds,
    tolerance: diagnose.Tolerance,
    null: diagnose.NullSpread | Mapping[str, Any] | None = None,
) -> diagnose.Diagnosis:
    """Diagnose a stored run again with other ``thresholds`` and ``tolerance``.

    With the study's noise floor ``null`` (:attr:`.study.Study.null`) the floor path decides, from
    the run's stored verdict statistics; without it the paper's levels I.  With the scenario's own
    settings (and the study's floor, if it had one) this returns the record's verdicts.

    Raises
    ------
    ScenarioError
        A failed run, a floor given for a record that kept no verdict statistics, or none given for
        one that did (it was decided on the floor, and the levels I would give other verdicts).
    """
    return StoredRun(record, scenario, floor=null is not None).decide(thresholds, tolerance, null)


class StoredRun:
    """A stored run read once, to be decided again under many settings (a sweep re-decides each run
    hundreds of times).  ``floor``: also read what the floor path needs (see :func:`rediagnose`)."""

    def __init__(self, record: RunRecord, scenario: Scenario, *, floor: bool) -> None:
        shape = scenario.model.shape
        if record.channels is None or record.h0_peak is None:
            raise ScenarioError(f"run {record.run} failed ({record.error}); it has no signatures to diagnose")
        self.record = record
        self.sig = _signatures(record.channels, record.h0_peak, shape)
        self.base = None if record.baseline is None else _signatures(record.baseline, record.h0_peak, shape)
        self.inputs = _floor_inputs(record, scenario) if floor else None

    def decide(
        self,
        thresholds: diagnose.Thresholds,
        tolerance: diagnose.Tolerance,
        null: diagnose.NullSpread | Mapping[str, Any] | None = None,
    ) -> diagnose.Diagnosis:
        """The diagnosis under these settings (the floor path when ``null`` is given)."""
        if null is None:
            if self.record.statistics is not None:
                raise ScenarioError(
                    f"run {self.record.run} was decided against its study's noise floor; give that floor"
                    " (Study.null, the record file's first line) to re-decide it, not the levels I"
                )
            return diagnose.diagnose(self.sig, baseline=self.base, tolerance=tolerance, thresholds=thresholds)
        if self.inputs is None:
            raise ScenarioError(f"run {self.record.run}: read without its floor inputs (floor=True)")
        floor = null if isinstance(null, diagnose.NullSpread) else diagnose.NullSpread.from_dict(null)
        return diagnose.diagnose(
            self.sig,
            baseline=self.base,
            tolerance=tolerance,
            thresholds=thresholds,
            null=floor,
            **self.inputs,
        )


def _floor_inputs(record: RunRecord, scenario: Scenario) -> dict[str, Any]:
    """The stored statistics, absent-channel names and structure hints a floor verdict needs."""
    if record.statistics is None:
        raise ScenarioError(
            f"run {record.run}: its record keeps no verdict statistics (a study without a noise floor,"
            " or a record file of an older version); run the study again to re-decide it on the floor"
        )
    from ..record import structure_hints

    st = diagnose.VerdictStatistics.from_dict(record.statistics)
    h0 = scenario.model.markov(scenario.lags)
    stats = replace(st, model_gain=h0.sum(axis=0))
    hints = structure_hints(scenario.model, None)
    dc = record.statistics.get("dc_change")
    if dc is not None:
        hints["dc_change"] = np.array([[np.nan if x is None else x for x in row] for row in dc], dtype=float)
    tests = {
        name: diagnose.AbsentChannel(
            name, diagnose.ChannelStatus(a["status"]), np.nan, np.nan, np.nan, np.nan, np.nan
        )
        for name, a in record.absent.items()
    }
    return {"statistics": stats, "absent_tests": tests or None, **hints}


def _all_failed(records: Sequence[RunRecord]) -> str:
    first = next((r for r in records if r.error is not None), None)
    tail = "" if first is None else f"; run {first.run}: {first.error}"
    return f"every one of the {len(records)} runs failed{tail}"


def scenario_thresholds(scenario: Scenario, **override: Any) -> diagnose.Thresholds:
    """The scenario's ``[diagnosis] thresholds`` with some values replaced (its switches kept)."""
    return replace(scenario.thresholds, **override)


def _statistics(records, scenario, tolerance) -> dict[str, dict[str, np.ndarray]]:
    zero = scenario_thresholds(scenario, eta=0.0, alpha=0.0, beta=0.0)
    tol = tolerance.broadcast(scenario.model.shape)
    out: dict[str, dict[str, list[float]]] = {}
    for rec in records:
        diag = rediagnose(rec, scenario, thresholds=zero, tolerance=tolerance)
        for name, v in diag.channels.items():
            i, j = scenario.model.channel_index(name)
            beyond = {
                "eta": v.eta > tol["eta"][i, j],
                "alpha": not tol["alpha_lo"][i, j] <= v.alpha_change <= tol["alpha_hi"][i, j],
                "beta": not tol["beta_lo"][i, j] <= v.beta_change <= tol["beta_hi"][i, j],
            }
            level = {"eta": v.I_eta, "alpha": v.I_alpha, "beta": v.I_beta}
            d = out.setdefault(name, {"eta": [], "alpha": [], "beta": [], "delay": []})
            for k in ("eta", "alpha", "beta"):
                d[k].append(level[k] if beyond[k] else -1.0)
            d["delay"].append(float(v.delay != "unchanged"))
    return {c: {k: np.asarray(v) for k, v in d.items()} for c, d in out.items()}


def _quantile(stat: np.ndarray, p: float) -> float:
    allowed = math.floor(p * stat.size + 1e-9)
    desc = np.sort(stat)[::-1]
    t = float(desc[allowed]) if allowed < stat.size else -1.0
    return min(max(t, 0.0), _CAP)


@dataclass(frozen=True)
class Calibration:
    """Thresholds calibrated on nominal runs.

    Attributes
    ----------
    false_alarm : float
        The wanted false-alarm rate per channel and verdict.
    runs : int
        Nominal runs used.
    per_channel : dict
        ``{channel: {"eta": t, "alpha": t, "beta": t}}``: each channel's own quantile.
    thresholds : dict
        ``{"eta", "alpha", "beta"}``: the largest over channels (one value per signature).
    delay_false_alarm : dict
        ``{channel: rate}`` of delay verdicts on the nominal runs (no threshold to tune).
    unreachable : tuple of str
        ``"p12 beta"`` entries whose quantile hit the cap 0.999 (the rate cannot be met).
    """

    false_alarm: float
    runs: int
    per_channel: dict[str, dict[str, float]]
    thresholds: dict[str, float]
    delay_false_alarm: dict[str, float]
    unreachable: tuple[str, ...]

    def as_dict(self) -> dict[str, Any]:
        return {
            "false_alarm": self.false_alarm,
            "runs": self.runs,
            "thresholds": self.thresholds,
            "per_channel": self.per_channel,
            "delay_false_alarm": self.delay_false_alarm,
            "unreachable": list(self.unreachable),
        }

    def to_toml(self, comment: str = "") -> str:
        """A ``[diagnosis.thresholds]`` table to paste into a scenario file."""
        lines = [f"[diagnosis.thresholds]  # {comment}".rstrip(" #")]
        for k in ("eta", "alpha", "beta"):
            per = ", ".join(f"{c} {v[k]:.3f}" for c, v in self.per_channel.items())
            lines.append(f"{k} = {self.thresholds[k]:.4f}  # per channel: {per}")
        return "\n".join(lines)


def calibrate(
    records: Sequence[RunRecord],
    scenario: Scenario,
    *,
    false_alarm: float = 0.01,
    tolerance: diagnose.Tolerance | None = None,
) -> Calibration:
    """Thresholds giving at most ``false_alarm`` per channel and verdict on nominal ``records``.

    Parameters
    ----------
    records : sequence of RunRecord
        Runs of a nominal scenario (failed runs are skipped).
    scenario : Scenario
        For the control model, lags and the thresholds' switches.
    false_alarm : float
        In (0, 1).
    tolerance : diagnose.Tolerance, optional
        Default: the scenario's.
    """
    tolerance = scenario_tolerance(scenario) if tolerance is None else tolerance
    ok = [r for r in records if r.error is None]
    if not ok:
        raise ScenarioError(f"calibrate: {_all_failed(records)}")
    stats = _statistics(ok, scenario, tolerance)
    per = {c: {k: _quantile(d[k], false_alarm) for k in ("eta", "alpha", "beta")} for c, d in stats.items()}
    thr = {k: max(v[k] for v in per.values()) for k in ("eta", "alpha", "beta")}
    bad = tuple(f"{c} {k}" for c, v in per.items() for k, t in v.items() if t >= _CAP)
    delay = {c: float(d["delay"].mean()) for c, d in stats.items()}
    return Calibration(false_alarm, len(ok), per, thr, delay, bad)


def calibrate_bands(
    records: Sequence[RunRecord], scenario: Scenario, *, false_alarm: float = 0.01
) -> diagnose.Tolerance:
    """Noise-floor bands per channel from nominal ``records`` (see the module notes).

    Returns
    -------
    diagnose.Tolerance
        ``alpha_lo/hi`` and ``beta_lo/hi``: the ``false_alarm / 4`` and
        ``1 - false_alarm / 4`` empirical quantiles (conservative order statistics:
        with 200 runs at 1 %, the extremes) of the gain change and of the
        time-constant statistic (as :func:`diagnose.diagnose` forms them under the
        scenario's thresholds), pushed just past 0 if a quantile has the wrong
        sign; ``eta``: the smallest positive number (no gate); the scenario's delay
        tolerance.
    """
    ok = [r for r in records if r.error is None]
    if not ok:
        raise ScenarioError(f"calibrate_bands: no nominal run without error ({_all_failed(records)})")
    if not 0 < false_alarm < 1:
        raise ScenarioError(f"false_alarm = {false_alarm!r}; give a fraction in (0, 1)")
    shape = scenario.model.shape
    open_tol = diagnose.Tolerance(
        eta=np.inf, alpha_hi=np.inf, alpha_lo=-np.inf, beta_hi=np.inf, beta_lo=-np.inf
    )
    zero = scenario_thresholds(scenario, eta=0.0, alpha=0.0, beta=0.0)
    diags = [rediagnose(rec, scenario, thresholds=zero, tolerance=open_tol).channels for rec in ok]
    q = false_alarm / 4
    out = {k: np.full(shape, np.inf) for k in ("alpha_hi", "beta_hi")}
    out.update({k: np.full(shape, -np.inf) for k in ("alpha_lo", "beta_lo")})
    tiny = np.finfo(float).tiny
    for i, j in np.ndindex(shape):
        name = sim.channel_name(i, j)
        if name not in diags[0]:  # absent from the model: never beyond
            continue
        for key in ("alpha", "beta"):
            v = np.array([getattr(d[name], f"{key}_change") for d in diags])
            v = v[np.isfinite(v)]
            if v.size == 0:
                continue
            out[f"{key}_lo"][i, j] = min(float(np.quantile(v, q, method="lower")), -tiny)
            out[f"{key}_hi"][i, j] = max(float(np.quantile(v, 1 - q, method="higher")), tiny)
    return diagnose.Tolerance(
        eta=tiny,
        alpha_hi=out["alpha_hi"],
        alpha_lo=out["alpha_lo"],
        beta_hi=out["beta_hi"],
        beta_lo=out["beta_lo"],
        delay=scenario.tolerance.delay,
    )


def flag_rates(
    records: Sequence[RunRecord],
    scenario: Scenario,
    *,
    thresholds: diagnose.Thresholds,
    tolerance: diagnose.Tolerance,
    want: Mapping[str, Any] | None = None,
    null: diagnose.NullSpread | Mapping[str, Any] | None = None,
) -> dict[str, dict[str, float]]:
    """Share of runs per channel and verdict whose verdict is ``want[verdict]`` (default: any change);
    decided against the noise floor ``null`` when given (see :func:`rediagnose`)."""
    ok = [r for r in records if r.error is None]
    counts: dict[str, dict[str, int]] = {}
    if null is not None and not isinstance(null, diagnose.NullSpread):
        null = diagnose.NullSpread.from_dict(null)
    for rec in ok:
        diag = rediagnose(rec, scenario, thresholds=thresholds, tolerance=tolerance, null=null)
        for name, v in diag.channels.items():
            c = counts.setdefault(name, dict.fromkeys(VERDICTS, 0))
            d = v.as_dict()
            for verdict in VERDICTS:
                hit = d[verdict] not in _NULL if want is None else d[verdict] == want[verdict]
                c[verdict] += bool(hit)
    return {c: {v: n / len(ok) for v, n in d.items()} for c, d in counts.items()} if ok else {}


# What a detected change of each swept parameter reads as (positive sizes).
POWER_VERDICT = {"gain": ("gain", "increased"), "time_constant": ("time_constant", "changed")}


def power_table(
    variants: Mapping[str, Mapping[float, Sequence[RunRecord]]],
    scenario: Scenario,
    *,
    thresholds: diagnose.Thresholds,
    tolerance: diagnose.Tolerance,
    power: float = 0.95,
    null: diagnose.NullSpread | Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Detection probability against change size, per swept parameter and channel.

    ``variants[param][size]`` are runs with every channel's ``param`` changed by
    ``size`` (relative for gain and time constant, samples for delay).  A run
    detects a change when its verdict for that parameter reads it ("increased"
    gain, "changed" time constant, "increased" delay).  ``smallest`` is the
    smallest size from which the power stays >= ``power``.  ``null``: decide against that noise
    floor (the study's) instead of the levels I.
    """
    out: dict[str, Any] = {}
    for param, by_size in variants.items():
        verdict, value = POWER_VERDICT.get(param, ("delay", "increased"))
        curve: dict[str, list[float]] = {}
        sizes = sorted(by_size)
        for size in sizes:
            rates = flag_rates(
                by_size[size],
                scenario,
                thresholds=thresholds,
                tolerance=tolerance,
                want=_want(verdict, value),
                null=null,
            )
            for c, r in rates.items():
                curve.setdefault(c, []).append(r[verdict])
        smallest = {}
        for c, ys in curve.items():
            ok = [s for k, s in enumerate(sizes) if all(y >= power for y in ys[k:])]
            smallest[c] = ok[0] if ok else None
        out[param] = {"sizes": sizes, "power": curve, "smallest": smallest, "verdict": f"{verdict} {value}"}
    return out


def _want(verdict: str, value: str) -> dict[str, Any]:
    w: dict[str, Any] = dict.fromkeys(VERDICTS, object())  # never equal: only `verdict` is scored
    w[verdict] = value
    return w


def roc_curves(
    nominal: Sequence[RunRecord],
    positives: Mapping[str, Sequence[RunRecord]],
    scenario: Scenario,
    *,
    base: Mapping[str, float],
    tolerance: diagnose.Tolerance,
    grid: Sequence[float] = tuple(np.round(np.linspace(0.0, 0.98, 50), 4)),
) -> dict[str, Any]:
    """ROC curves per verdict and channel: (false-alarm, detection) as one threshold sweeps ``grid``.

    ``positives[verdict]`` are runs where that verdict should fire (e.g. a 10 %
    gain change for "mismatch" and "gain"); the other thresholds stay at
    ``base``.  False alarms come from ``nominal``.
    """
    out: dict[str, Any] = {}
    for verdict, key in THRESHOLD_OF.items():
        if verdict not in positives:
            continue
        fa: dict[str, list[float]] = {}
        det: dict[str, list[float]] = {}
        for t in grid:
            thr = scenario_thresholds(scenario, **{**base, key: float(t)})
            f = flag_rates(nominal, scenario, thresholds=thr, tolerance=tolerance)
            d = flag_rates(positives[verdict], scenario, thresholds=thr, tolerance=tolerance)
            for c in f:
                fa.setdefault(c, []).append(f[c][verdict])
                det.setdefault(c, []).append(d[c][verdict])
        out[verdict] = {
            "threshold": key,
            "grid": [float(t) for t in grid],
            "false_alarm": fa,
            "detection": det,
        }
    return out
