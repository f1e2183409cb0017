"""Critical values calibrated on nominal runs of a floor study, and the ROC curves of the level q."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mpm_testbed import diagnose
from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.montecarlo.calibration import StoredRun, rediagnose, scenario_tolerance
from mpm_testbed.scenarios.montecarlo.floor_levels import (
    Q_MAX,
    calibrate_floor,
    channel_statistics,
    flagged_channels,
    floor_roc,
    read_critical_values,
    setting_levels,
)
from mpm_testbed.scenarios.montecarlo.study import load_variant, run_study
from mpm_testbed.scenarios.schema import scenario_from_dict
from mpm_testbed.scenarios.toml_io import read_toml

ROC = str(Path(__file__).parents[1] / "data" / "mc_roc.toml")
NOMINAL, POSITIVE = 10, 4


@pytest.fixture(scope="module")
def studies():
    nominal = run_study(ROC, NOMINAL, mismatch={})
    gain = run_study(ROC, POSITIVE, mismatch={"gain": 0.3})
    delay = run_study(ROC, POSITIVE, mismatch={"delay_samples": 1})
    assert nominal.null is not None and gain.null == nominal.null == delay.null
    return nominal, {"gain": gain.records, "delay": delay.records}


@pytest.fixture(scope="module")
def roc(studies):
    nominal, pos = studies
    return floor_roc(nominal.records, pos, nominal.scenario, nominal.null, points=10)


def _rates(records, scn, null, thr, tol, param=None):
    """Independent of floor_roc: re-decide each record and count (any flag, right verdict)."""
    key, want = {"gain": ("gain", "increased"), "delay": ("delay", "increased")}.get(param, (None, None))
    flags = hits = total = 0
    for rec in records:
        d = rediagnose(rec, scn, thresholds=thr, tolerance=tol, null=null)
        flags += bool(d.conclusions()) or any(v.mismatch for v in d.channels.values())
        if key is not None:
            hits += sum(getattr(v, key) == want for v in d.channels.values())
            total += len(d.channels)
    return flags / len(records), (hits / total if total else None)


def test_the_curves_are_monotone_in_the_level(roc):
    assert np.all(np.diff(roc["settings"]) > 0) and np.all(np.diff(roc["level"]) < 0)
    assert roc["level"][-1] == 0.0
    assert set(roc["curves"]) == {"0.5", "1", "2"}
    for c in roc["curves"].values():
        # a lower level only adds flags: on nominal runs and on the changed channels
        assert np.all(np.diff(c["false_alarm"]) >= 0), c["false_alarm"]
        assert np.all(np.diff(c["flagged"]) >= 0), c["flagged"]
        assert all(r <= f + 1e-12 for r, f in zip(c["detection"], c["flagged"], strict=True))
    # a looser tolerance gate flags at least as often at every level
    for a, b in (("0.5", "1"), ("1", "2")):
        fa_a, fa_b = roc["curves"][a]["false_alarm"], roc["curves"][b]["false_alarm"]
        assert all(x >= y for x, y in zip(fa_a, fa_b, strict=True))


def test_the_defaults_operating_point_lies_on_the_1x_curve(studies, roc):
    nominal, pos = studies
    scn = nominal.scenario
    tol = scenario_tolerance(scn)
    fa, _ = _rates(nominal.records, scn, nominal.null, scn.thresholds, tol)
    hits = [_rates(pos[p], scn, nominal.null, scn.thresholds, tol, p)[1] for p in ("gain", "delay")]
    k = roc["default"]["index"]
    assert roc["settings"][k] == scn.thresholds.false_alarm
    one = roc["curves"]["1"]
    assert one["false_alarm"][k] == fa == roc["default"]["false_alarm"]
    assert one["by_parameter"]["gain"][k] == pytest.approx(hits[0])
    assert one["by_parameter"]["delay"][k] == pytest.approx(hits[1])
    assert one["detection"][k] == pytest.approx(np.mean(hits)) == roc["default"]["detection"]


def test_the_default_setting_gives_the_family_wise_levels_bit_for_bit(studies):
    null = diagnose.NullSpread.from_dict(studies[0].null)
    lv, q = setting_levels(null, 0.01), null.levels(0.01)
    for name, per in lv.items():
        i, j = int(name[1]) - 1, int(name[2]) - 1
        assert all(per[k] == q[k][i, j] for k in per)
    assert all(v == 0.0 for per in setting_levels(null, null.tests()).values() for v in per.values())
    with pytest.raises(ScenarioError, match=r"setting = 0; give a number in \(0, "):
        setting_levels(null, 0)


def test_at_level_zero_the_tolerance_gate_and_the_power_quantile_decide(studies, roc):
    nominal, _ = studies
    scn = nominal.scenario
    zero = replace(scn.thresholds, critical_values=dict.fromkeys(["p11", "p12", "p21", "p22"], 0.0))
    for scale, spec in (
        ("1", scn.tolerance),
        ("0.5", scn.tolerance.replace({"gain": 0.05, "time_constant": 0.125})),
    ):
        fa, _ = _rates(nominal.records, scn, nominal.null, zero, scenario_tolerance(scn, spec))
        curve = roc["curves"][scale]["false_alarm"]
        assert curve[-1] == fa == max(curve)
    # the false-alarm rate climbs from 0 at high levels to its most at level 0, highest for the tightest
    # gate (a parameter not resolvable at its tolerance still needs z_power spreads to flag at level 0)
    half = roc["curves"]["0.5"]["false_alarm"]
    assert half[0] == 0.0 and half[-1] >= 0.25


def test_each_channel_statistic_is_the_level_where_its_flag_appears(studies):
    nominal, _ = studies
    scn = nominal.scenario
    null, tol = diagnose.NullSpread.from_dict(nominal.null), scenario_tolerance(scn)
    names = ["p11", "p12", "p21", "p22"]
    runs = [StoredRun(r, scn, floor=True) for r in nominal.records]
    q = channel_statistics(runs, names, null, replace(scn.thresholds, critical_values=None), tol)
    inside = np.argwhere((q > 1e-3) & np.isfinite(q))
    assert inside.size, "no channel of the nominal runs flags at any level: the test checks nothing"
    for r, c in inside:
        for level, want in ((q[r, c] * 1.001 + 1e-6, False), (q[r, c] * 0.999 - 1e-6, True)):
            thr = replace(scn.thresholds, critical_values={names[c]: level})
            assert (names[c] in flagged_channels(runs[r].decide(thr, tol, null))) is want
    assert np.all((q >= 0) & (q <= np.inf)) and np.all(q[np.isfinite(q)] <= Q_MAX)


def _half(scn):
    return scn.tolerance.replace({"gain": 0.05, "time_constant": 0.125})


def test_a_rate_the_runs_can_support_is_calibrated_per_run_and_per_channel(studies):
    nominal, _ = studies
    scn = nominal.scenario
    tol = scenario_tolerance(scn, _half(scn))
    cal = calibrate_floor(nominal.records, scn, nominal.null, false_alarm=0.5, tolerance=tol)
    # 0.5 / 4 channels * 10 runs >= 1: every channel its own quantile, at most 1 run above each;
    # a channel whose quantile is 0 (the gate decides) keeps the family-wise level
    assert cal.source == "per channel" and cal.per_channel_supported
    assert cal.critical_values == {k: v for k, v in cal.per_channel.items() if v > 0}
    assert cal.critical_values, "no channel flags on the nominal runs: the test checks nothing"
    assert bool(cal.warnings) == (len(cal.critical_values) < 4)
    thr = replace(scn.thresholds, critical_values=cal.critical_values)
    diags = [rediagnose(r, scn, thresholds=thr, tolerance=tol, null=nominal.null) for r in nominal.records]
    for name in cal.critical_values:
        assert sum(name in flagged_channels(d) for d in diags) <= 1
    assert cal.flagged == sum(bool(flagged_channels(d)) for d in diags)


def test_a_rate_too_small_for_the_runs_falls_back_with_a_warning(studies):
    nominal, _ = studies
    scn = nominal.scenario
    tol = scenario_tolerance(scn, _half(scn))
    per_run = calibrate_floor(nominal.records, scn, nominal.null, false_alarm=0.2, tolerance=tol)
    assert per_run.source == "per run" and per_run.per_run_supported and not per_run.per_channel_supported
    assert per_run.per_run > 0 and set(per_run.critical_values.values()) == {per_run.per_run}
    assert "needs at least 20 runs" in per_run.warnings[0]
    assert per_run.flagged <= 2  # floor(0.2 * 10) runs above the per-run quantile
    para = calibrate_floor(nominal.records, scn, nominal.null, false_alarm=0.01)
    assert para.source == "parametric" and para.critical_values == {}
    assert "cannot support a per-run quantile at 0.01 (needs at least 100 runs)" in para.warnings[0]
    assert para.parametric == pytest.approx(diagnose.family_level(0.01, 12, 6))
    assert "[diagnosis.thresholds.critical_values]" not in para.to_toml()
    assert any("[not supported]" in ln for ln in para.lines())


def test_a_level_the_tolerance_gate_leaves_unidentified_is_not_written(studies, roc):
    nominal, _ = studies
    scn = nominal.scenario
    double = scn.tolerance.replace({"gain": 0.2, "time_constant": 0.5, "delay": 2})
    assert roc["curves"]["2"]["false_alarm"][-1] == 0.0  # no nominal run flags even at level 0
    cal = calibrate_floor(
        nominal.records, scn, nominal.null, false_alarm=0.2, tolerance=scenario_tolerance(scn, double)
    )
    assert cal.gated == NOMINAL and cal.per_run == 0.0 and cal.per_run_supported
    assert cal.source == "parametric" and cal.critical_values == {}
    assert "the tolerance gate decides: 10 of 10 nominal runs flag at no level" in cal.warnings[-1]


def test_the_written_table_is_read_by_thresholds_and_by_a_scenario(studies, tmp_path):
    nominal, _ = studies
    tol = scenario_tolerance(nominal.scenario, _half(nominal.scenario))
    cal = calibrate_floor(nominal.records, nominal.scenario, nominal.null, false_alarm=0.5, tolerance=tol)
    assert cal.critical_values
    path = tmp_path / "critical_values.toml"
    path.write_text(cal.to_toml("test"))
    thr = read_critical_values(path)
    assert {k: v["gain"] for k, v in thr.critical_values.items()} == pytest.approx(
        cal.critical_values, rel=1e-5
    )
    assert thr.false_alarm == 0.5
    doc = read_toml(ROC)
    doc["diagnosis"] = {**doc.get("diagnosis", {}), **read_toml(path)["diagnosis"], "null_runs": 6}
    scn = scenario_from_dict(doc, source=str(tmp_path / "s.toml"))
    assert scn.thresholds.critical_values == thr.critical_values


@pytest.mark.parametrize(
    "diagnosis, match",
    [
        (
            {"null_runs": 6, "thresholds": {"critical_values": {"p31": 3.0}}},
            r"critical_values\.p31: no such channel",
        ),
        (
            {"null_runs": 0, "thresholds": {"critical_values": {"p11": 3.0}}},
            r"give null_runs >= 5 or remove them",
        ),
    ],
    ids=["unknown-channel", "no-floor"],
)
def test_a_scenario_refuses_critical_values_it_cannot_use(diagnosis, match):
    doc = read_toml(ROC)
    doc["diagnosis"] = diagnosis
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(doc)


def test_a_study_without_a_floor_has_no_critical_values_to_calibrate(studies):
    nominal, _ = studies
    with pytest.raises(ScenarioError, match=r"no measured noise floor \(null_runs = 0\)"):
        calibrate_floor(nominal.records, nominal.scenario, None, false_alarm=0.2)


@pytest.mark.slow
def test_thresholds_command_on_the_floor_writes_per_channel_values(tmp_path, capsys):
    out = tmp_path / "th"
    argv = ["thresholds", ROC, "--runs", "5", "--workers", "0", "--out", str(out), "--no-progress"]
    argv += ["--false-alarm", "0.25", "--gain-sizes", "0.3", "--tc-sizes", "0.5", "--delay-sizes", "1"]
    argv += ["--tolerance", "gain=0.05", "--tolerance", "time_constant=0.125", "--roc-tolerances", "1,2"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "Critical values q against the noise floor" in text and "ROC of the level q" in text
    thr = read_critical_values(out / "critical_values.toml")
    doc = json.loads((out / "thresholds.json").read_text())
    assert doc["floor_calibration"]["source"] == "per run"  # 5 runs: 1 per run, not 0.25 / 4 per channel
    assert set(thr.critical_values) == {"p11", "p12", "p21", "p22"}
    roc = json.loads((out / "roc.json").read_text())
    assert set(roc["curves"]) == {"1", "2"} and roc["positives"] == {
        "gain": 0.3,
        "time_constant": 0.5,
        "delay": 1,
    }
    assert (out / "roc.png").stat().st_size > 0
    assert load_variant(ROC).thresholds.critical_values is None


def test_a_scenario_run_tests_at_its_critical_values_and_says_so():
    from mpm_testbed.scenarios.run import run_scenario

    scn = load_variant(ROC).with_overrides(seed=3)
    high = replace(scn, thresholds=replace(scn.thresholds, critical_values={"p12": 1000.0}))
    base, res = run_scenario(scn), run_scenario(high)
    assert "p12" in base.diagnosis.conclusions()  # table 8's changed channel (delay 64 spreads out)
    assert "p12" not in res.diagnosis.conclusions()
    assert {k: v for k, v in res.diagnosis.conclusions().items()} == {
        k: v for k, v in base.diagnosis.conclusions().items() if k != "p12"
    }
    nf = res.to_json()["noise_floor"]
    assert (
        nf["critical_values"]["p12"]["gain"] == 1000.0
        and "critical_values" not in base.to_json()["noise_floor"]
    )
    assert "critical values given for p12" in res.noise_floor_description()
