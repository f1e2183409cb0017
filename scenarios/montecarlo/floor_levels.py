"""Critical values calibrated on nominal runs, and ROC curves of the level that decides (noise floor).

Against a measured noise floor a parameter is flagged when its statistic is more than q spreads from
the nominal mean **and** its change is beyond the maintenance tolerance; q defaults to the
family-wise (Bonferroni, Student's t) level of ``thresholds.false_alarm``.  Both studies here
re-decide stored runs (:class:`.calibration.StoredRun`), so they cost no simulation.

Calibration (:func:`calibrate_floor`).  For every nominal run r and channel c, ``Q[r, c]`` is the
largest level at which channel c still raises a flag (any of its tests, tolerance gate included;
found by bisection, since a lower level only adds flags); ``max_c Q[r, c]`` is the run's.  The
per-run level is the empirical quantile of the runs' statistics that leaves at most
``floor(false_alarm n)`` of the n runs above it; each channel's own level is its quantile at
``false_alarm / C`` (C channels: by the union bound no more than ``false_alarm`` of runs flag).  A
quantile at p needs ``p n >= 1`` (with fewer runs none is expected beyond it and the sample's
largest value holds a rate near ``1 / n``, not p): what the runs cannot support falls back, per
channel to the per-run level, then to the parametric family-wise level, with a warning.

ROC curves (:func:`floor_roc`).  The level of every test follows the per-run false-alarm setting s:
``q = t_ν quantile at 1 - s / (2 m)`` (m tests in a run, ν the entry's degrees of freedom; s = the
default ``false_alarm`` gives the default levels exactly, s = m gives q = 0).  Swept from
``1e-5`` to ``m``, for a few maintenance tolerances (the gate, a parameter of the plot), each point is
the share of nominal runs with any flag on any channel against the share of injected changes read
with the right verdict.  The false-alarm share only grows as the level falls; the right-verdict share
can fall again at low levels (a spurious time-constant flag makes a gain change "undetermined"), so
each curve also keeps the share of changed channels flagged at all, which only grows.  Neither need
reach 100 % at q = 0: a flag still needs a change beyond the tolerance, a parameter the data
resolve at it, and z spreads (the power quantile) where that parameter is not resolvable at its
tolerance, so where the curve ends those decide, not the level.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import beta as beta_law
from scipy.stats import t as student_t

from mpm_testbed import diagnose, sim

from ..errors import ScenarioError
from ..schema import Scenario
from ..tolerance import ParameterChange
from ..toml_io import read_toml
from .calibration import StoredRun, scenario_tolerance
from .record import RunRecord

__all__ = [
    "FloorCalibration",
    "RIGHT_VERDICT",
    "calibrate_floor",
    "floor_roc",
    "flagged_channels",
    "read_critical_values",
    "setting_levels",
]

Q_MAX = 100.0  # a level beyond which a flag counts as raised at any level (an infinite statistic)
_BISECTIONS = 32  # Q_MAX / 2**32: levels to 2e-8
CONFIDENCE = 0.95
# the verdict that reads an injected (positive) change of each parameter
RIGHT_VERDICT = {
    "gain": ("gain", ("increased",)),
    "time_constant": ("time_constant", ("changed", "dynamics changed")),
    "delay": ("delay", ("increased",)),
}


def flagged_channels(diag: diagnose.Diagnosis) -> set[str]:
    """Channels with any flag: a mismatch, a changed parameter, or an absent channel that appeared."""
    return {k for k, v in diag.channels.items() if v.mismatch or v.changed()} | set(diag.appeared)


def _channels(scenario: Scenario) -> list[str]:
    return [sim.channel_name(i, j) for i, j in np.ndindex(scenario.model.shape)]


def _null(null: diagnose.NullSpread | Mapping[str, Any] | None) -> diagnose.NullSpread:
    if null is None:
        raise ScenarioError(
            "the study has no measured noise floor (null_runs = 0): its verdicts are the paper's levels I;"
            " give [diagnosis] null_runs >= 5 to calibrate critical values"
        )
    return null if isinstance(null, diagnose.NullSpread) else diagnose.NullSpread.from_dict(null)


def _stored(records: Sequence[RunRecord], scenario: Scenario, what: str) -> list[StoredRun]:
    ok = [r for r in records if r.error is None]
    if not ok:
        raise ScenarioError(f"{what}: every one of the {len(records)} runs failed")
    return [StoredRun(r, scenario, floor=True) for r in ok]


def channel_statistics(
    runs: Sequence[StoredRun],
    names: Sequence[str],
    null: diagnose.NullSpread,
    thresholds: diagnose.Thresholds,
    tolerance: diagnose.Tolerance,
) -> np.ndarray:
    """``Q[r, c]``: the largest level at which channel ``names[c]`` of run r raises a flag.

    0 where it raises none even at level 0, inf where it still does at :data:`Q_MAX`.  One bisection
    per run moves every channel's level at once (a channel's verdicts depend on its own level only).
    """
    out = np.zeros((len(runs), len(names)))

    def flags(run: StoredRun, q: np.ndarray) -> np.ndarray:
        thr = replace(thresholds, critical_values={c: float(v) for c, v in zip(names, q, strict=True)})
        got = flagged_channels(run.decide(thr, tolerance, null))
        return np.array([c in got for c in names])

    for r, run in enumerate(runs):
        lo, hi = np.zeros(len(names)), np.full(len(names), Q_MAX)
        at0, at_max = flags(run, lo), flags(run, hi)
        for _ in range(_BISECTIONS):
            mid = 0.5 * (lo + hi)
            f = flags(run, mid)
            lo, hi = np.where(f, mid, lo), np.where(f, hi, mid)
        out[r] = np.where(at_max, np.inf, np.where(at0, hi, 0.0))
    return out


def _quantile(stat: np.ndarray, p: float) -> tuple[float, bool]:
    """The level leaving at most ``floor(p n)`` of ``stat`` above it, and whether ``p n >= 1``."""
    allowed = math.floor(p * stat.size + 1e-9)
    desc = np.sort(stat)[::-1]
    return float(desc[min(allowed, stat.size - 1)]), allowed >= 1


def _upper(k: int, n: int) -> float:
    """One-sided Clopper-Pearson upper bound at :data:`CONFIDENCE` of a rate seen k times in n."""
    return 1.0 if k >= n else float(beta_law.ppf(CONFIDENCE, k + 1, n - k))


@dataclass(frozen=True)
class FloorCalibration:
    """Critical values calibrated on nominal runs against their study's noise floor.

    Attributes
    ----------
    false_alarm : float
        The wanted per-run rate (any flag on any channel of a nominal run).
    runs : int
        Nominal runs used.
    per_run : float
        The level at which at most ``false_alarm`` of the runs flag (their largest statistic).
    per_run_supported : bool
        ``false_alarm * runs >= 1``.
    per_channel : dict of str to float
        Each channel's own quantile at ``false_alarm / channels``.
    per_channel_supported : bool
        ``false_alarm / channels * runs >= 1``.
    source : str
        What the written values are: ``"per channel"``, ``"per run"`` or ``"parametric"`` (none
        written; the family-wise level of ``false_alarm`` decides).
    critical_values : dict of str to float
        What :meth:`to_toml` writes (empty for ``"parametric"``).
    parametric : float
        The family-wise level of ``false_alarm`` at the floor's draws (heavy-tailed entries are higher).
    flagged : int
        Nominal runs that raise a flag under what is written (in-sample).
    gated : int
        Nominal runs with no flag at any level, even 0 (the tolerance gate alone decides them).
    warnings : tuple of str
    """

    false_alarm: float
    runs: int
    per_run: float
    per_run_supported: bool
    per_channel: dict[str, float]
    per_channel_supported: bool
    source: str
    critical_values: dict[str, float]
    parametric: float
    flagged: int
    gated: int
    warnings: tuple[str, ...]

    @property
    def upper(self) -> float:
        """95 % upper bound of the per-run false-alarm rate from ``flagged`` of ``runs`` (in-sample)."""
        return _upper(self.flagged, self.runs)

    def as_dict(self) -> dict[str, Any]:
        return {
            "false_alarm": self.false_alarm,
            "runs": self.runs,
            "per_run": _finite(self.per_run),
            "per_run_supported": self.per_run_supported,
            "per_channel": {c: _finite(v) for c, v in self.per_channel.items()},
            "per_channel_supported": self.per_channel_supported,
            "source": self.source,
            "critical_values": dict(self.critical_values),
            "parametric": self.parametric,
            "flagged": self.flagged,
            "flagged_upper": self.upper,
            "gated": self.gated,
            "warnings": list(self.warnings),
        }

    def to_toml(self, comment: str = "") -> str:
        """A ``[diagnosis.thresholds]`` table for a scenario file (:func:`read_critical_values`)."""
        lines = [f"# {comment}".rstrip(" #")] if comment else []
        lines += ["[diagnosis.thresholds]"]
        if self.false_alarm <= 0.5:
            lines.append(f"false_alarm = {self.false_alarm:g}")
        if not self.critical_values:
            lines.append(f"# {self.source}: the family-wise level decides (about {self.parametric:.3f})")
            return "\n".join(lines) + "\n"
        lines += ["", f"[diagnosis.thresholds.critical_values]  # {self.source}"]
        lines += [f"{c} = {v:.6g}" for c, v in self.critical_values.items()]
        return "\n".join(lines) + "\n"

    def lines(self) -> list[str]:
        """The printout: both calibrations, what is written and why, and the in-sample check."""
        n, fa = self.runs, self.false_alarm
        c = len(self.per_channel)
        run = f"{self.per_run:.3f}" if np.isfinite(self.per_run) else "inf"
        out = [
            f"per run (largest statistic over channels, at most {math.floor(fa * n + 1e-9)} of {n} runs"
            f" above): q = {run}" + ("" if self.per_run_supported else "  [not supported]"),
            f"per channel (each at {fa / c:.3g} = {fa:g} / {c} channels)"
            + ("" if self.per_channel_supported else "  [not supported]")
            + ":",
        ]
        out += [f"  {ch}: {_show(v)}" for ch, v in self.per_channel.items()]
        out.append(f"parametric family-wise level at {fa:g} per run: {self.parametric:.3f}")
        out.append(
            f"{self.gated} of {n} nominal runs raise no flag even at level 0 (the tolerance gate decides)"
        )
        out += [f"warning: {w}" for w in self.warnings]
        out.append(
            f"written: {self.source}; nominal runs flagged with it: {self.flagged} of {n}"
            f" (in-sample; at most {self.upper:.1%} at {CONFIDENCE:.0%} confidence)"
        )
        return out


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _show(v: float) -> str:
    return f"{v:.3f}" if np.isfinite(v) else "inf (flags at any level)"


def calibrate_floor(
    records: Sequence[RunRecord],
    scenario: Scenario,
    null: diagnose.NullSpread | Mapping[str, Any] | None,
    *,
    false_alarm: float,
    tolerance: diagnose.Tolerance | None = None,
) -> FloorCalibration:
    """Per-run and per-channel critical values holding ``false_alarm`` per run on nominal ``records``.

    Parameters
    ----------
    records : sequence of RunRecord
        Nominal runs of a floor study (failed ones are skipped).
    scenario : Scenario
        The study's scenario (its model and thresholds' switches).
    null : NullSpread or its dict
        The study's floor (:attr:`.study.Study.null`).
    false_alarm : float
        In (0, 1): the wanted share of nominal runs with any flag.
    tolerance : diagnose.Tolerance, optional
        The maintenance tolerance the flags are gated by (default: the scenario's).

    Raises
    ------
    ScenarioError
        No floor, or every run failed.
    """
    if not 0 < false_alarm < 1:
        raise ScenarioError(f"false_alarm = {false_alarm!r}; give a fraction in (0, 1)")
    floor = _null(null)
    tol = scenario_tolerance(scenario) if tolerance is None else tolerance
    thr = replace(scenario.thresholds, critical_values=None)
    runs = _stored(records, scenario, "calibrate_floor")
    names = _channels(scenario)
    q = channel_statistics(runs, names, floor, thr, tol)
    n, c = q.shape
    per_run, run_ok = _quantile(q.max(axis=1), false_alarm)
    per = {name: _quantile(q[:, k], false_alarm / c) for k, name in enumerate(names)}
    chan_ok = all(ok for _, ok in per.values())
    parametric = diagnose.family_level(false_alarm, floor.tests(), floor.draws)
    warns = []
    if chan_ok:
        source, written = "per channel", {k: v for k, (v, _) in per.items()}
    elif run_ok:
        source, written = "per run", dict.fromkeys(names, per_run)
        warns.append(
            f"{n} nominal runs cannot support a per-channel quantile at {false_alarm / c:.3g}"
            f" (needs at least {math.ceil(c / false_alarm - 1e-9)} runs); every channel gets the"
            " per-run level"
        )
    else:
        source, written = "parametric", {}
        warns.append(
            f"{n} nominal runs cannot support a per-run quantile at {false_alarm:g}"
            f" (needs at least {math.ceil(1 / false_alarm - 1e-9)} runs); the parametric family-wise"
            " level stays (none written)"
        )
    gated = int((q.max(axis=1) == 0).sum())
    written, source = _identified(written, source, f"{gated} of {n}", warns)
    if any(not np.isfinite(v) for v in written.values()):
        bad = [k for k, v in written.items() if not np.isfinite(v)]
        warns.append(f"{', '.join(bad)}: flagged at any level on nominal runs; no level holds the rate there")
        written = {k: min(v, Q_MAX) for k, v in written.items()}
    final = replace(thr, critical_values=written or None)
    flagged = sum(bool(flagged_channels(r.decide(final, tol, floor))) for r in runs)
    return FloorCalibration(
        false_alarm=false_alarm,
        runs=n,
        per_run=per_run,
        per_run_supported=run_ok,
        per_channel={k: v for k, (v, _) in per.items()},
        per_channel_supported=chan_ok,
        source=source,
        critical_values=written,
        parametric=parametric,
        flagged=flagged,
        gated=gated,
        warnings=tuple(warns),
    )


def _identified(written: dict[str, float], source: str, gated: str, warns: list[str]):
    """Leave out the levels the runs do not identify: a quantile of 0 means (nearly) every run flags at
    no level (the tolerance gate decides them), so any level gives the same in-sample rate and the
    smallest, 0, would drop the statistical test for nothing; the family-wise level stays there."""
    zero = [k for k, v in written.items() if v == 0]
    if not zero:
        return written, source
    if source == "per run":
        warns.append(
            f"the tolerance gate decides: {gated} nominal runs flag at no level, so the runs identify no"
            " level; the parametric family-wise level stays (none written)"
        )
        return {}, "parametric"
    warns.append(
        f"{', '.join(zero)}: the tolerance gate decides their runs (quantile 0, no level identified);"
        " they keep the family-wise level"
    )
    return {k: v for k, v in written.items() if v != 0}, source


def read_critical_values(path: str | Path) -> diagnose.Thresholds:
    """The :class:`diagnose.Thresholds` of a file :meth:`FloorCalibration.to_toml` wrote.

    Raises
    ------
    ScenarioError
        The file has no ``[diagnosis.thresholds]`` table, or it is not valid (the message names it).
    """
    doc = read_toml(path)
    table = doc.get("diagnosis", {}).get("thresholds") if isinstance(doc.get("diagnosis"), dict) else None
    if not isinstance(table, dict):
        raise ScenarioError(f"{path}: no [diagnosis.thresholds] table")
    try:
        return diagnose.Thresholds.from_dict(table)
    except ValueError as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def setting_levels(null: diagnose.NullSpread, setting: float) -> dict[str, dict[str, float]]:
    """Per channel and statistic, the level of the per-run false-alarm setting ``setting`` in (0, m]:
    Student's t at ``1 - setting / (2 m)`` with each entry's degrees of freedom, as
    :meth:`diagnose.NullSpread.levels` (``setting`` <= 0.5 gives its very values; m gives 0)."""
    m = null.tests()
    if not 0 < setting <= m:
        raise ScenarioError(f"setting = {setting!r}; give a number in (0, {m}] (m = {m} tests)")
    q = {k: np.maximum(v, 0.0) for k, v in null.quantiles(1.0 - setting / (2 * max(m, 1))).items()}
    return {
        sim.channel_name(i, j): {k: float(v[i, j]) for k, v in q.items()} for i, j in np.ndindex(null.shape)
    }


def _grid(m: int, default: float, points: int) -> list[float]:
    g = np.geomspace(1e-5, m, points)
    return sorted({*(float(x) for x in g), float(default), float(m)})


def _scaled(spec: ParameterChange, k: float) -> ParameterChange | None:
    """The tolerance ``spec`` times ``k`` (delay in whole samples, at least 1); None beyond a 100 % change."""
    gain, tc = spec.gain * k, spec.time_constant * k
    if gain >= 1 or tc >= 1:
        return None
    return ParameterChange(gain=gain, time_constant=tc, delay=max(1, round(spec.delay * k)))


def _right(diag: diagnose.Diagnosis, param: str) -> tuple[int, int, int]:
    """(changes read right, changes flagged at all, changes injected) of a run with every channel's
    ``param`` changed up."""
    key, want = RIGHT_VERDICT[param]
    hits = sum(getattr(v, key) in want for v in diag.channels.values())
    flagged = len(flagged_channels(diag) & set(diag.channels))
    return hits, flagged, len(diag.channels)


def floor_roc(
    nominal: Sequence[RunRecord],
    positives: Mapping[str, Sequence[RunRecord]],
    scenario: Scenario,
    null: diagnose.NullSpread | Mapping[str, Any] | None,
    *,
    spec: ParameterChange | None = None,
    scales: Sequence[float] = (0.5, 1.0, 2.0),
    points: int = 24,
    calibrated: Mapping[str, float] | None = None,
    sizes: Mapping[str, float] | None = None,
) -> dict[str, Any]:
    """ROC curves of the deciding level against a noise floor, one per tolerance scale.

    Parameters
    ----------
    nominal : sequence of RunRecord
        Nominal runs (the false-alarm axis: share with any flag on any channel).
    positives : mapping of parameter to RunRecords
        ``gain`` / ``time_constant`` / ``delay``: runs with every channel's parameter increased; the
        detection axis is the share of channel-runs read with the right verdict
        (:data:`RIGHT_VERDICT`), pooled over the parameters given and also per parameter.
    scenario : Scenario
    null : NullSpread or its dict
        The floor every run was tested against.
    spec : ParameterChange, optional
        The maintenance tolerance at scale 1 (default the scenario's).
    scales : sequence of float
        Tolerance multiples, one curve each (a scale whose gain or time-constant tolerance reaches
        100 % is left out).
    points : int
        Settings on the log grid from 1e-5 to m (the default setting and m are added).
    calibrated : mapping, optional
        Per-channel critical values to mark as a second operating point (on the scale-1 tolerance).
    sizes : mapping, optional
        The injected change of each parameter of ``positives`` (kept in the result for the plot).

    Returns
    -------
    dict
        ``settings`` (the per-run false-alarm settings s), ``level`` (q at s for ν = B - 1),
        ``curves`` ``{scale: {"false_alarm": [...], "detection": [...], "by_parameter": {...},
        "tolerance": {...}}}``, ``default`` (its setting, index and point on scale 1), ``calibrated``
        (its point, when given), ``nominal_runs``, ``positive_runs``.
    """
    floor = _null(null)
    spec = scenario.tolerance if spec is None else spec
    base = replace(scenario.thresholds, critical_values=None)
    nom = _stored(nominal, scenario, "ROC nominal")
    pos = {p: _stored(r, scenario, f"ROC {p}") for p, r in positives.items()}
    m = floor.tests()
    settings = _grid(m, base.false_alarm, points)
    levels = [setting_levels(floor, s) for s in settings]
    curves: dict[str, Any] = {}
    for k in scales:
        change = _scaled(spec, k)
        if change is not None:
            tol = scenario_tolerance(scenario, change)
            curves[f"{k:g}"] = {**_curve(nom, pos, base, levels, tol, floor), "tolerance": change.as_dict()}
    idx = settings.index(float(base.false_alarm))
    out: dict[str, Any] = {
        "settings": settings,
        "level": [float(student_t.ppf(1 - s / (2 * m), floor.draws - 1)) for s in settings],
        "tests": m,
        "curves": curves,
        "default": {"setting": base.false_alarm, "index": idx},
        "nominal_runs": len(nom),
        "positive_runs": {p: len(r) for p, r in pos.items()},
        "positives": dict(sizes or {}),
    }
    if "1" in curves:
        out["default"].update(
            false_alarm=curves["1"]["false_alarm"][idx], detection=curves["1"]["detection"][idx]
        )
    if calibrated and "1" in curves:
        tol = scenario_tolerance(scenario, spec)
        f, d = _point(nom, pos, replace(base, critical_values=dict(calibrated)), tol, floor)
        out["calibrated"] = {"false_alarm": f, "detection": d["all"]}
    return out


def _curve(nom, pos, base, levels, tol, floor) -> dict[str, Any]:
    """One ROC curve: at each set of levels, the false-alarm and the detection shares."""
    fa, det, any_flag = [], [], []
    by: dict[str, list[float]] = {p: [] for p in pos}
    for lv in levels:
        f, d = _point(nom, pos, replace(base, critical_values=lv), tol, floor)
        fa.append(f)
        det.append(d["all"])
        any_flag.append(d["flagged"])
        for p in pos:
            by[p].append(d[p])
    return {"false_alarm": fa, "detection": det, "flagged": any_flag, "by_parameter": by}


def _point(nom, pos, thr, tol, floor) -> tuple[float, dict[str, float]]:
    """(share of nominal runs with any flag, detection per parameter and pooled) under ``thr``;
    ``flagged``: the pooled share of changed channels with any flag, right verdict or not."""
    fa = sum(bool(flagged_channels(r.decide(thr, tol, floor))) for r in nom) / len(nom)
    det: dict[str, float] = {}
    tot = np.zeros(3)
    for p, runs in pos.items():
        got = np.sum([_right(r.decide(thr, tol, floor), p) for r in runs], axis=0)
        det[p] = got[0] / got[2] if got[2] else math.nan
        tot += got
    det["all"] = tot[0] / tot[2] if tot[2] else math.nan
    det["flagged"] = tot[1] / tot[2] if tot[2] else math.nan
    return fa, det
