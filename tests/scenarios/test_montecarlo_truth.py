"""Monte Carlo truth and rates: the injected mismatch read as the paper reads it, rates counted by hand."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.montecarlo.rates import format_rates, study_rates, wilson_interval
from mpm_testbed.scenarios.montecarlo.record import BASELINE_KEY, RunRecord
from mpm_testbed.scenarios.montecarlo.truth import expected_conclusions, expected_verdicts
from mpm_testbed.scenarios.schema import load_scenario
from mpm_testbed.scenarios.tolerance import ParameterChange

ROOT = Path(__file__).resolve().parents[2]
PAPER = json.loads((Path(__file__).parents[1] / "data" / "paper_tables.json").read_text())


def _norm(c):
    return {k: sorted(v) for k, v in c.items() if v}


@pytest.mark.parametrize("k", range(1, 9), ids=[f"table{k}" for k in range(1, 9)])
def test_truth_of_each_table_is_the_papers_conclusion(k):
    # the paper's own conclusions (transcribed) are the oracle: 20/50 % gain, 50 % τ, +1 sample significant
    scn = load_scenario(ROOT / "scenarios" / "paper" / f"table{k}.toml")
    exp = expected_verdicts(scn)
    assert _norm(expected_conclusions(exp)) == _norm(PAPER["conclusions"][str(k)])
    for name, v in exp.items():
        assert v["mismatch"] == (name in PAPER["conclusions"][str(k)])


def test_truth_of_table8_channel_by_channel():
    exp = expected_verdicts(load_scenario(ROOT / "scenarios" / "paper" / "table8.toml"))
    assert exp["p11"] == {
        "mismatch": True,
        "delay": "unchanged",
        "time_constant": "unchanged",
        "gain": "increased",
    }
    # τ changed: the gain cannot be read (Proposition 4), whatever the 5 % gain change
    assert exp["p12"] == {
        "mismatch": True,
        "delay": "increased",
        "time_constant": "changed",
        "gain": "undetermined",
    }
    assert exp["p22"] == {
        "mismatch": False,
        "delay": "unchanged",
        "time_constant": "unchanged",
        "gain": "unchanged",
    }


def test_truth_setting_moves_the_truth():
    scn = load_scenario(ROOT / "scenarios" / "paper" / "table2.toml")
    loose = expected_verdicts(scn, ParameterChange(gain=0.05))
    assert loose["p12"]["gain"] == "increased" and loose["p22"]["gain"] == "unchanged"
    strict = expected_verdicts(scn, ParameterChange(gain=0.3))
    assert strict["p11"]["mismatch"] is False and strict["p21"]["gain"] == "increased"


def test_default_truth_is_the_default_tolerance():
    # one vocabulary: what a study expects reported is what the diagnosis tolerates by default
    scn = load_scenario(ROOT / "scenarios" / "paper" / "table3.toml")
    assert scn.tolerance == ParameterChange()
    assert expected_verdicts(scn) == expected_verdicts(scn, scn.tolerance)


@pytest.mark.parametrize(
    "kw, msg",
    [
        ({"gain": 0}, r"^gain = 0; give a finite number > 0 and < 1 \(0.1 = 10 %\)$"),
        ({"gain": True}, r"^gain = true; give a number, not true/false$"),
        ({"gain": 1.5}, r"^gain = 1.5; give a finite number > 0 and < 1"),
        ({"time_constant": "x"}, r"^time_constant = 'x'; give a finite number"),
        ({"time_constant": float("nan")}, r"^time_constant = nan; give a finite number"),
        ({"delay": 0}, r"^delay = 0; give a whole number of samples >= 1$"),
        ({"delay": 1.5}, r"^delay = 1.5; give a whole number of samples >= 1$"),
        ({"delay": True}, r"^delay = true; give a whole number, not true/false$"),
    ],
    ids=["gain-0", "gain-bool", "gain-big", "tc-str", "tc-nan", "delay-0", "delay-float", "delay-bool"],
)
def test_parameter_change_errors(kw, msg):
    with pytest.raises(ScenarioError, match=msg):
        ParameterChange(**kw)


def test_parameter_change_unknown_key_names_where():
    with pytest.raises(
        ScenarioError, match=r"^--truth: unknown key 'tau'; allowed: delay, gain, time_constant$"
    ):
        ParameterChange.from_dict({"tau": 0.1}, where="--truth")
    with pytest.raises(ScenarioError, match=r"^--truth gain = 2; give a finite number > 0 and < 1"):
        ParameterChange().replace({"gain": 2}, where="--truth")


def test_parameter_change_defaults_are_those_of_diagnose():
    import inspect

    from mpm_testbed import diagnose

    params = inspect.signature(diagnose.Tolerance.from_model).parameters
    assert ParameterChange().as_dict() == {k: params[k].default for k in ("gain", "time_constant", "delay")}


def _rec(run, verdicts, error=None):
    head = dict(run=run, root_seed=0, spawn_key=[run], baseline_spawn_key=[run, BASELINE_KEY], scenario="t")
    if error:
        return RunRecord(**head, method="m", error=error)
    chans = {
        c: dict(zip(("mismatch", "delay", "time_constant", "gain"), v, strict=True))
        for c, v in verdicts.items()
    }
    concl = {}
    for c, d in chans.items():
        f = [
            p
            for p, on in (
                ("gain", d["gain"] in ("increased", "decreased")),
                ("time_constant", d["time_constant"] == "changed"),
                ("delay", d["delay"] != "unchanged"),
            )
            if on
        ]
        if f:
            concl[c] = f
    return RunRecord(**head, method="m", channels=chans, conclusions=concl)


def test_rates_counted_by_hand():
    expected = {
        "p11": {"mismatch": True, "delay": "unchanged", "time_constant": "unchanged", "gain": "increased"},
        "p22": {"mismatch": False, "delay": "unchanged", "time_constant": "unchanged", "gain": "unchanged"},
    }
    good = (True, "unchanged", "unchanged", "increased")
    quiet = (False, "unchanged", "unchanged", "unchanged")
    records = [
        _rec(0, {"p11": good, "p22": quiet}),
        _rec(1, {"p11": good, "p22": (True, "unchanged", "unchanged", "decreased")}),  # false alarm on p22
        _rec(2, {"p11": (True, "unchanged", "changed", "undetermined"), "p22": quiet}),  # gain missed
        _rec(3, None, error="RuntimeError: boom"),
    ]
    r = study_rates(records, expected)
    assert (r["runs"], r["errors"], r["all_match_count"]) == (4, 1, 1)
    assert r["all_match"] == 0.25
    # conclusions: run 0 matches; run 1 adds a p22 gain; run 2 has τ instead of gain
    assert r["conclusions_match"] == 0.25
    p11, p22 = r["channels"]["p11"], r["channels"]["p22"]
    assert p11["gain"] == {"expected": "increased", "kind": "detection", "count": 2, "n": 3, "rate": 2 / 3}
    assert p11["mismatch"]["rate"] == 1.0 and p11["time_constant"]["kind"] == "false_alarm"
    assert p11["time_constant"]["count"] == 1
    assert p22["mismatch"] == {"expected": False, "kind": "false_alarm", "count": 1, "n": 3, "rate": 1 / 3}
    assert p22["delay"]["count"] == 0
    text = format_rates("t", r, "m")
    assert "1/4 runs with all verdicts matching (25.0%)" in text and "D 66.7%" in text and "FA 33.3%" in text


def test_rates_of_a_study_whose_every_run_failed_are_null_not_nan():
    expected = {
        "p11": {"mismatch": True, "delay": "unchanged", "time_constant": "unchanged", "gain": "increased"}
    }
    r = study_rates([_rec(0, None, error="E: x"), _rec(1, None, error="E: y")], expected)
    assert (r["runs"], r["errors"], r["all_match"]) == (2, 2, 0.0)
    cell = r["channels"]["p11"]["gain"]
    assert cell["rate"] is None and cell["n"] == 0 and cell["count"] == 0
    json.dumps(r, allow_nan=False)  # summary.json refuses NaN; null is what it gets
    assert "D n/a" in format_rates("t", r, "m") and "2 failed" in format_rates("t", r, "m")


def test_wilson_interval_closed_forms():
    # p = 1: lower bound n / (n + z^2); p = 0: upper bound z^2 / (n + z^2)
    assert wilson_interval(20, 20, 2.0)[0] == pytest.approx(20 / 24)
    assert wilson_interval(0, 10, 2.0)[1] == pytest.approx(4 / 14)
    lo, hi = wilson_interval(50, 100, 1.96)
    assert (lo, hi) == pytest.approx((0.4038, 0.5962), abs=1e-4)  # textbook value
