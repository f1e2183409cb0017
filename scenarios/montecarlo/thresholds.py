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
    calibration : Calibration
        Thresholds reaching ``false_alarm`` per channel.
    records : list of RunRecord
        Every nominal run record.
    false_alarm : float
    """

    scenario: Scenario
    spec: ParameterChange
    tolerance: diagnose.Tolerance
    calibration: Calibration
    records: list[RunRecord]
    false_alarm: float

    @property
    def origin(self) -> str:
        """One line saying what the thresholds were calibrated on."""
        return (
            f"{self.calibration.runs} nominal runs, {self.scenario.method},"
            f" {self.false_alarm:g} false alarm per channel"
        )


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
        records += st.records
    if first is None:
        raise ScenarioError("calibrate_nominal: give at least one scenario file")
    scn = first.scenario
    # calibrated under the tolerances the power curves use: a smaller tolerance lets more
    # nominal runs past it, and the thresholds must then be higher for the same rate
    spec = scn.tolerance.replace(dict(tolerance or {}), where="--tolerance")
    tol = scenario_tolerance(scn, spec)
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
) -> ThresholdSweep:
    """Run ``path`` with each channel's parameter changed by each size and tabulate the curves.

    ``sizes`` maps ``gain`` and ``time_constant`` (relative) and ``delay`` (samples) to the sizes.
    """
    scn, cal, spec, tol = nominal.scenario, nominal.calibration, nominal.spec, nominal.tolerance
    thr = scenario_thresholds(scn, **cal.thresholds)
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
            variants[param][value] = st.records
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
