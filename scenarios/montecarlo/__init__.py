"""Monte Carlo studies: runs, executors, ground truth, rates, threshold calibration, golden files.

Names are imported from their modules on first use, as the ``TYPE_CHECKING`` imports say
(see :mod:`mpm_testbed.scenarios._lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

if TYPE_CHECKING:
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
    from .executors import open_executor
    from .floor_levels import FloorCalibration, calibrate_floor, floor_roc, read_critical_values
    from .golden import check_golden, golden_doc, read_golden, save_golden
    from .rates import format_rates, study_rates, wilson_interval
    from .record import RecordError, RunRecord
    from .study import Study, load_variant, run_one, run_study, scenario_digest, strip_timings
    from .suite import SuitePlant, load_suite, plant_summary
    from .thresholds import NominalCalibration, ThresholdSweep, calibrate_nominal, sweep_changes
    from .truth import expected_conclusions, expected_verdicts

__all__ = [
    "Calibration",
    "FloorCalibration",
    "NominalCalibration",
    "RecordError",
    "RunRecord",
    "Study",
    "SuitePlant",
    "ThresholdSweep",
    "calibrate",
    "calibrate_bands",
    "calibrate_floor",
    "calibrate_nominal",
    "check_golden",
    "expected_conclusions",
    "expected_verdicts",
    "flag_rates",
    "floor_roc",
    "format_rates",
    "golden_doc",
    "load_suite",
    "load_variant",
    "open_executor",
    "plant_summary",
    "power_table",
    "read_critical_values",
    "read_golden",
    "roc_curves",
    "run_one",
    "run_study",
    "save_golden",
    "scenario_digest",
    "scenario_thresholds",
    "scenario_tolerance",
    "strip_timings",
    "study_rates",
    "sweep_changes",
    "wilson_interval",
]

__getattr__, __dir__ = lazy_exports(__name__)
