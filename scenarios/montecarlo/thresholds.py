"""Threshold studies: calibrate on nominal runs, then power, detection-limit and ROC curves.

Runs, all with the same root seed (so run k of every study sees the same
setpoints, disturbance and noise: common random numbers, which make the power
curves smooth in the change size):

* each scenario's nominal variant (``[mismatch]`` emptied; variants that are
  the same file content are run once) - calibration (:func:`calibrate_nominal`);
* the first scenario with every channel's gain, time constant or delay changed
  by each size - power curves; the smallest swept sizes at least twice the
  tolerance are the positives of the ROC curves (:func:`sweep_changes`).

The runs themselves come from a ``study(path, mismatch=..., tag=...)`` callable, so the
caller decides where they execute and where their records are kept.

A study with a measured noise floor (``[diagnosis] null_runs`` > 0) is decided by the floor's
levels q, not by the levels I: its calibration is :func:`.floor_levels.calibrate_floor` (per run and
per channel critical values), its power curves are decided against the floor, and its ROC curves
sweep q (:func:`.floor_levels.floor_roc`).  The levels-I calibration and detection limits are
computed only for studies without a floor.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from mpm_testbed import diagnose

from ..errors import ScenarioError
from ..schema import Scenario
from ..tolerance import ParameterChange
from ..toml_io import read_toml
from .calibration import (
    Calibration,
    calibrate,
    calibrate_bands,
    flag_rates,
    power_table,
    roc_curves,
    scenario_thresholds,
    scenario_tolerance,
)
from .floor_levels import FloorCalibration, calibrate_floor, floor_roc
from .record import RunRecord

__all__ = ["NominalCalibration", "ThresholdSweep", "calibrate_nominal", "nominal_key", "sweep_changes"]

# mismatch-table key of each swept parameter
_VARIANT = {"gain": "gain", "time_constant": "time_constant", "delay": "delay_samples"}

StudyFn = Callable[..., Any]  # study(path, *, mismatch, tag) -> montecarlo.study.Study


def nominal_key(path: str) -> str:
    """What makes two scenario files' nominal variants the same study (all but name and mismatch)."""
    doc = read_toml(path)
    return json.dumps(
        {k: v for k, v in doc.items() if k not in ("name", "description", "mismatch")}, sort_keys=True
    )


def _measured(st: Any, what: str) -> Any:
    """``st`` if at least one of its runs finished; a curve point needs a measured run."""
    if len(st.errors) < len(st.records):
        return st
    first = st.errors[0]
    raise ScenarioError(
        f"{st.scenario.name} ({what}): every one of the {len(st.records)} runs failed;"
        f" run {first.run}: {first.error}"
    )


def _roc_size(by_size, tolerance: float) -> float:
    big = [s for s in by_size if s >= 2 * tolerance - 1e-12]
    return min(big) if big else max(by_size)


@dataclass(frozen=True, eq=False)
class NominalCalibration:
    """Thresholds calibrated on the nominal runs of one or more scenarios.

    Attributes
    ----------
    scenario : Scenario
        The first scenario's nominal variant (its model, lags and method are used throughout).
    spec, tolerance : ParameterChange, diagnose.Tolerance
        The maintenance tolerance (the scenario's, overridden) and its signature-space bounds.
    calibration : Calibration or None
        Levels I reaching ``false_alarm`` per channel (None for a floor study).
    records : list of RunRecord
        Every nominal run record.
    false_alarm : float
    null : dict or None
        The first study's measured noise floor (None: the paper's levels I decide).
    floor : FloorCalibration or None
        Its critical values per run and per channel (a floor study only).
    """

    scenario: Scenario
    spec: ParameterChange
    tolerance: diagnose.Tolerance
    calibration: Calibration | None
    records: list[RunRecord]
    false_alarm: float
    null: dict[str, Any] | None = None
    floor: FloorCalibration | None = None

    @property
    def origin(self) -> str:
        """One line saying what the thresholds were calibrated on."""
        if self.floor is not None:
            return (
                f"{self.floor.runs} nominal runs of {self.scenario.name}, {self.scenario.method},"
                f" floor of {self.null['draws'] if self.null else 0} records,"
                f" {self.false_alarm:g} false alarm per run"
            )
        runs = self.calibration.runs if self.calibration is not None else len(self.records)
        return f"{runs} nominal runs, {self.scenario.method}, {self.false_alarm:g} false alarm per channel"


def calibrate_nominal(
    paths: Sequence[str],
    study: StudyFn,
    *,
    false_alarm: float,
    tolerance: Mapping[str, float] | None = None,
) -> NominalCalibration:
    """Run the nominal variant of every scenario in ``paths`` (each distinct one once) and calibrate.

    ``tolerance`` overrides keys of the first scenario's ``[diagnosis] tolerance``.
    """
    seen: set[str] = set()
    records: list[RunRecord] = []
    first = None
    for path in paths:
        key = nominal_key(path)
        if key in seen:
            continue
        seen.add(key)
        st = _measured(study(path, mismatch={}, tag="-nominal"), "nominal")
        first = first or st
        # a floor study's runs are each decided against their own study's floor: only the first's pool
        if first.null is None or st is first:
            records += st.records
    if first is None:
        raise ScenarioError("calibrate_nominal: give at least one scenario file")
    scn = first.scenario
    # calibrated under the tolerances the power curves use: a smaller tolerance lets more
    # nominal runs past it, and the thresholds must then be higher for the same rate
    spec = scn.tolerance.replace(dict(tolerance or {}), where="--tolerance")
    tol = scenario_tolerance(scn, spec)
    if first.null is not None:
        floor = calibrate_floor(records, scn, first.null, false_alarm=false_alarm, tolerance=tol)
        return NominalCalibration(scn, spec, tol, None, records, false_alarm, first.null, floor)
    cal = calibrate(records, scn, false_alarm=false_alarm, tolerance=tol)
    return NominalCalibration(scn, spec, tol, cal, records, false_alarm)


@dataclass(frozen=True, eq=False)
class ThresholdSweep:
    """Power, detection limits and ROC curves of swept changes.

    Attributes
    ----------
    power : dict
        Power curves with the calibrated thresholds and tolerance (:func:`power_table`).
    limits : dict
        Power curves with noise-floor bands only (thresholds 0, no tolerance), plus
        ``nominal_flag_rate`` and ``bands``.
    roc : dict
        ROC curves (:func:`roc_curves`) and their ``positives``.
    bands : dict of str to (outputs, inputs) ndarray
        The noise-floor bands at the calibration's false-alarm rate.
    """

    power: dict[str, Any]
    limits: dict[str, Any]
    roc: dict[str, Any]
    bands: dict[str, Any]


def sweep_changes(
    nominal: NominalCalibration,
    path: str,
    study: StudyFn,
    *,
    sizes: Mapping[str, Sequence[float]],
    power: float,
    roc_scales: Sequence[float] = (0.5, 1.0, 2.0),
) -> ThresholdSweep:
    """Run ``path`` with each channel's parameter changed by each size and tabulate the curves.

    ``sizes`` maps ``gain`` and ``time_constant`` (relative) and ``delay`` (samples) to the sizes;
    ``roc_scales``: the tolerance multiples of the floor's ROC curves (a floor study only).
    """
    scn, cal, spec, tol = nominal.scenario, nominal.calibration, nominal.spec, nominal.tolerance
    variants: dict[str, dict[float, list]] = {}
    for param, grid in sizes.items():
        variants[param] = {}
        for size in grid:
            if param == "delay" and (isinstance(size, bool) or float(size) != int(size) or size < 1):
                raise ScenarioError(f"delay size {size!r}: delays change by whole samples >= 1 (e.g. 1,2)")
            value = int(size) if param == "delay" else float(size)
            st = _measured(
                study(path, mismatch={_VARIANT[param]: value}, tag=f"-{param}{value:g}"), f"{param} {value:g}"
            )
            if st.null != nominal.null:
                raise ScenarioError(
                    f"{path} ({param} {value:g}): its runs were tested against another noise floor than the"
                    " nominal runs (a record file of another version?); use another --out"
                )
            variants[param][value] = st.records
    if nominal.floor is not None:
        return _floor_sweep(nominal, variants, spec, power, roc_scales)
    assert cal is not None  # a study without a floor has its levels-I calibration
    thr = scenario_thresholds(scn, **cal.thresholds)
    records = nominal.records
    pw = power_table(variants, scn, thresholds=thr, tolerance=tol, power=power)
    bands = calibrate_bands(records, scn, false_alarm=nominal.false_alarm)
    zero = scenario_thresholds(scn, eta=0.0, alpha=0.0, beta=0.0)
    limits = power_table(variants, scn, thresholds=zero, tolerance=bands, power=power)
    limits["nominal_flag_rate"] = flag_rates(records, scn, thresholds=zero, tolerance=bands)
    # ROC positives: the smallest swept change at least twice the tolerance (a change exactly at
    # the tolerance is a coin toss even without noise), else the largest swept
    g = _roc_size(variants["gain"], spec.gain)
    t = _roc_size(variants["time_constant"], spec.time_constant)
    pos = {
        "mismatch": variants["gain"][g],
        "gain": variants["gain"][g],
        "time_constant": variants["time_constant"][t],
    }
    roc = roc_curves(records, pos, scn, base=cal.thresholds, tolerance=tol)
    roc["positives"] = {"mismatch": {"gain": g}, "gain": {"gain": g}, "time_constant": {"time_constant": t}}
    b = bands.broadcast(scn.model.shape)
    limits["bands"] = {k: v.tolist() for k, v in b.items()}
    return ThresholdSweep(pw, limits, roc, b)


def _floor_sweep(
    nominal: NominalCalibration, variants, spec: ParameterChange, power: float, scales: Sequence[float]
) -> ThresholdSweep:
    """Power against the floor (at the calibrated critical values) and the ROC curves of its level."""
    scn, floor = nominal.scenario, nominal.floor
    assert floor is not None
    thr = scenario_thresholds(scn, critical_values=floor.critical_values or None)
    pw = power_table(
        variants, scn, thresholds=thr, tolerance=nominal.tolerance, power=power, null=nominal.null
    )
    g = _roc_size(variants["gain"], spec.gain)
    t = _roc_size(variants["time_constant"], spec.time_constant)
    d = min(variants["delay"]) if variants.get("delay") else None
    pos = {"gain": variants["gain"][g], "time_constant": variants["time_constant"][t]}
    sizes = {"gain": g, "time_constant": t}
    if d is not None:
        pos["delay"], sizes["delay"] = variants["delay"][d], d
    roc = floor_roc(
        nominal.records,
        pos,
        scn,
        nominal.null,
        spec=spec,
        scales=scales,
        calibrated=floor.critical_values or None,
        sizes=sizes,
    )
    return ThresholdSweep(pw, {}, roc, {})
