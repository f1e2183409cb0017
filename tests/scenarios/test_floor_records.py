"""A floor study's records keep what its verdicts tested, so they can be re-decided offline."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from mpm_testbed import diagnose
from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.montecarlo.calibration import rediagnose, scenario_tolerance
from mpm_testbed.scenarios.montecarlo.record import RecordError, RunRecord
from mpm_testbed.scenarios.montecarlo.study import run_study

FLOOR = str(Path(__file__).parents[1] / "data" / "mc_floor.toml")


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("records") / "f.jsonl"
    return run_study(FLOOR, 3, out=out, method="kernel"), out


def _plain(x):
    return json.loads(json.dumps(x, allow_nan=True))


def test_rediagnose_on_the_floor_gives_the_stored_verdicts(study):
    st, _ = study
    assert st.null is not None and st.null["draws"] == 6
    tol = scenario_tolerance(st.scenario)
    for rec in st.records:
        assert rec.statistics is not None
        d = rediagnose(rec, st.scenario, thresholds=st.scenario.thresholds, tolerance=tol, null=st.null)
        assert _plain(d.as_dict()) == _plain(rec.channels)
        assert d.conclusions() == rec.conclusions
        assert d.null is not None


def test_rediagnose_on_the_floor_follows_the_level_it_is_given(study):
    st, _ = study
    tol = scenario_tolerance(st.scenario)
    names = list(st.records[0].channels)
    never = replace(st.scenario.thresholds, critical_values=dict.fromkeys(names, 1e3))
    always = replace(st.scenario.thresholds, critical_values=dict.fromkeys(names, 0.0))
    for rec in st.records:
        assert rediagnose(rec, st.scenario, thresholds=never, tolerance=tol, null=st.null).conclusions() == {}
    # at level 0 every change beyond its tolerance flags: more flags than the family-wise level
    n0 = sum(
        len(rediagnose(r, st.scenario, thresholds=always, tolerance=tol, null=st.null).conclusions())
        for r in st.records
    )
    assert n0 >= sum(len(r.conclusions) for r in st.records)


def test_the_statistics_round_trip_through_the_record_file(study):
    st, out = study
    lines = out.read_text().splitlines()
    assert json.loads(lines[0])["header"]["format"] == "mpm-montecarlo/3"
    back = [RunRecord.from_json(json.loads(ln)) for ln in lines[1:]]
    assert [b.statistics for b in back] == [_plain(r.statistics) for r in st.records]
    stats = diagnose.VerdictStatistics.from_dict(back[0].statistics)
    assert stats.gain.shape == st.scenario.model.shape


def test_a_record_without_statistics_is_refused_on_the_floor_in_one_line(study):
    st, _ = study
    old = replace(st.records[0], statistics=None)
    tol = scenario_tolerance(st.scenario)
    with pytest.raises(ScenarioError, match=r"run 0: its record keeps no verdict statistics.*run the study"):
        rediagnose(old, st.scenario, thresholds=st.scenario.thresholds, tolerance=tol, null=st.null)


def test_a_floor_record_is_not_re_decided_on_the_levels_i(study):
    st, _ = study
    tol = scenario_tolerance(st.scenario)
    with pytest.raises(ScenarioError, match=r"run 0 was decided against its study's noise floor; give that"):
        rediagnose(st.records[0], st.scenario, thresholds=st.scenario.thresholds, tolerance=tol)


def test_a_file_of_the_previous_format_is_refused_on_resume(study, tmp_path):
    _, out = study
    lines = out.read_text().splitlines()
    first = json.loads(lines[0])
    first["header"]["format"] = "mpm-montecarlo/2"
    old = tmp_path / "old.jsonl"
    old.write_text("\n".join([json.dumps(first), *lines[1:]]) + "\n")
    with pytest.raises(
        ScenarioError,
        match=r"format 'mpm-montecarlo/2', this version writes 'mpm-montecarlo/3'",
    ):
        run_study(FLOOR, 3, out=old, resume=True, method="kernel")


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda s: s.pop("delay"), "statistics lacks delay"),
        (lambda s: s.update(extra=[[1.0]]), "unknown key 'extra'"),
        (lambda s: s.update(gain=[[1.0, 2.0]]), "statistics.time_constant: 2x2, expected the shape"),
        (lambda s: s.update(eta=[[1.0, "x"], [1.0, 1.0]]), "statistics.eta must hold numbers or null"),
        (lambda s: s.update(sigma=[[1.0, 2.0], [3.0]]), "statistics.sigma: rows of different lengths"),
    ],
    ids=["missing", "extra", "shape", "text", "ragged"],
)
def test_damaged_statistics_are_refused(study, edit, match):
    doc = _plain(study[0].records[0].to_json())
    edit(doc["statistics"])
    with pytest.raises(RecordError, match=match):
        RunRecord.from_json(doc)
