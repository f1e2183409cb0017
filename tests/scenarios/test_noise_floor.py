"""A study's measured noise floor: measured once, kept in the record file, the same on every executor."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.montecarlo.executors import open_executor
from mpm_testbed.scenarios.montecarlo.study import load_variant, run_one, run_study, strip_timings, study_null
from mpm_testbed.scenarios.run import run_scenario
from mpm_testbed.scenarios.schema import scenario_from_dict

FLOOR = str(Path(__file__).parents[1] / "data" / "mc_floor.toml")


@pytest.fixture(scope="module")
def floor_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("floor") / "f.jsonl"
    return run_study(FLOOR, 3, out=out), out


def test_the_floor_is_kept_in_the_first_line_and_every_channel_has_detectability(floor_study):
    st, out = floor_study
    first = json.loads(out.read_text().splitlines()[0])
    assert first["null"]["draws"] == 6
    assert len(out.read_text().splitlines()) == 1 + 3  # the header line, then one line per run
    for rec in st.records:
        assert rec.error is None
        for ch in rec.channels.values():
            assert ch["status"] in ("diagnosed", "inconclusive")
            assert all(v is None or v > 0 for v in ch["detectable"].values())
            assert any(v is not None for v in ch["detectable"].values())


def test_a_run_recomputed_alone_and_a_resumed_study_use_the_same_floor(floor_study, tmp_path):
    st, out = floor_study
    alone = run_one(str(Path(FLOOR).resolve()), 1, st.root_seed)
    assert strip_timings(alone) == strip_timings(st.records[1])
    copy = tmp_path / "copy.jsonl"
    copy.write_text(out.read_text())
    more = run_study(FLOOR, 4, out=copy, resume=True)
    assert more.computed == 1
    fresh = run_study(FLOOR, 4)
    assert [strip_timings(r) for r in more.records] == [strip_timings(r) for r in fresh.records]


def test_the_floor_is_the_same_on_two_worker_processes():
    with open_executor(2) as ex:
        parallel = study_null(FLOOR, executor=ex, seed=11)
    from mpm_testbed.scenarios.montecarlo import study as study_mod

    study_mod._NULLS.clear()
    assert study_null(FLOOR, seed=11) == parallel


def test_run_scenario_measures_the_floor_from_its_own_seed():
    scn = load_variant(FLOOR)
    a = run_scenario(scn, seed=5)
    b = run_scenario(scn, seed=5)
    assert a.diagnosis.null.to_dict() == b.diagnosis.null.to_dict()
    assert a.to_json()["noise_floor"]["records"] == 6
    off = run_scenario(scn.with_overrides(null_runs=0), seed=5)
    assert off.diagnosis.null is None and off.to_json()["noise_floor"] is None


def test_the_floor_and_the_run_carry_their_standard_error_scale_and_it_survives_the_study_file(floor_study):
    # the run's statistics and its floor both know the scale of their estimates' standard errors, so
    # diagnose.information_factor can widen the floor for a record that says less
    import numpy as np

    from mpm_testbed import diagnose

    scn = load_variant(FLOOR)
    res = run_scenario(scn, seed=5)
    null = res.diagnosis.null
    assert null.stderr_scale is not None and np.isfinite(null.stderr_scale).all()
    assert res.statistics.stderr_scale is not None
    f = diagnose.information_factor(res.statistics, null)
    assert f.shape == null.shape and np.all(f >= 1.0)
    _, out = floor_study
    first = json.loads(out.read_text().splitlines()[0])
    kept = diagnose.NullSpread.from_dict(first["null"])
    assert kept.stderr_scale is not None and kept.stderr_scale.shape == null.shape


@pytest.mark.parametrize("value", [3, -1, 1.5, "many"])
def test_null_runs_must_be_zero_or_at_least_five(value):
    doc = {"model": {"kind": "foptd", "gain": [[1.0]], "time_constant": [[5.0]], "delay": [[1.0]]}}
    doc.update(setpoints={"kind": "random_steps", "amplitude": 1.0, "dwell": [20, 40]})
    doc["diagnosis"] = {"null_runs": value}
    with pytest.raises(ScenarioError, match="null_runs"):
        scenario_from_dict(doc)
