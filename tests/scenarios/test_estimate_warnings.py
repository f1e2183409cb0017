"""An estimate's reasons for doubt reach Python users through ``warnings`` as well as the result."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from mpm_testbed import EstimateWarning
from mpm_testbed.scenarios import run as run_mod
from mpm_testbed.scenarios.montecarlo.study import run_one
from mpm_testbed.scenarios.schema import load_scenario

SMALL = str(Path(__file__).resolve().parents[1] / "data" / "mc_small.toml")


@pytest.fixture
def doubtful(monkeypatch):
    """Every estimate carries one reason for doubt."""
    real = run_mod.estimate_markov

    def estimate(scenario, rec, method, hold=None, probes=None):
        return dataclasses.replace(
            real(scenario, rec, method, hold, probes=probes), warnings=("inputs sat on their bounds",)
        )

    monkeypatch.setattr(run_mod, "estimate_markov", estimate)


def test_run_scenario_warns_with_the_projects_class_and_keeps_the_reason(doubtful):
    with pytest.warns(EstimateWarning) as seen:
        res = run_mod.run_scenario(load_scenario(SMALL))
    assert sorted(str(w.message) for w in seen) == [
        "baseline: inputs sat on their bounds",
        "inputs sat on their bounds",
    ]
    assert res.estimate.warnings == ("inputs sat on their bounds",)


def test_a_monte_carlo_run_keeps_the_warning_in_its_record_without_raising(doubtful):
    # pytest turns warnings into errors here: a run that let the warning out would fail
    rec = run_one(SMALL, 0, 1, method="kernel")
    assert rec.error is None
    assert "inputs sat on their bounds" in rec.warnings
