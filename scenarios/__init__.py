"""Scenario files, the run pipeline, Monte Carlo studies, recorded data and the ``mpm`` command line.

Layout:

- this package: the scenario schema (:mod:`.schema`, its declared checks :mod:`.checks`,
  :mod:`.toml_io`, :mod:`.errors`), the parameter change of tolerances and truth
  (:mod:`.tolerance`) and the run pipeline (:mod:`.run`);
- :mod:`.cli`: the ``mpm`` command line, one module per command;
- :mod:`.montecarlo`: Monte Carlo studies, executors, ground truth, rates, calibration, golden files;
- :mod:`.recorded`: model files, recorded tables, informative segments and their diagnosis;
- :mod:`.paper`: the paper's Tables 1-8 as scenario files and :func:`reproduce`;
- :mod:`.report`: text tables, atomically written JSON, figures.

Names are imported from their modules on first use, as the ``TYPE_CHECKING`` imports say
(see :mod:`mpm_testbed.scenarios._lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._lazy import lazy_exports

if TYPE_CHECKING:
    from .errors import ScenarioError
    from .montecarlo import Study, run_study
    from .paper import reproduce
    from .recorded import (
        ModelFile,
        RecordedDiagnosis,
        Recording,
        diagnose_recording,
        load_model_file,
        load_recording,
    )
    from .run import RunResult, run_scenario, simulate_record
    from .schema import Excitation, Scenario, SignalSpec, load_scenario, scenario_from_dict
    from .tolerance import ParameterChange

__all__ = [
    "Excitation",
    "ModelFile",
    "ParameterChange",
    "RecordedDiagnosis",
    "Recording",
    "RunResult",
    "Scenario",
    "ScenarioError",
    "SignalSpec",
    "Study",
    "diagnose_recording",
    "load_model_file",
    "load_recording",
    "load_scenario",
    "reproduce",
    "run_scenario",
    "run_study",
    "scenario_from_dict",
    "simulate_record",
]

__getattr__, __dir__ = lazy_exports(__name__)
