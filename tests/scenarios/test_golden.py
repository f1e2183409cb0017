"""Regression test of detection accuracy: Tables 1-8, 20 runs each, against a golden file of minimum rates.

The golden file ``tests/data/golden_tables_kernel.json`` (the default estimator) was written by::

    mpm montecarlo scenarios/paper/table{1,2,3,4,5,6,7,8}.toml --runs 20 --workers 2 \\
        --save-golden tests/data/golden_tables_kernel.json

Its bounds are Wilson bounds (z = 2) of the observed counts (see :mod:`scenarios.montecarlo.golden`), not
widened to pass.  All 160 runs matched the expected verdicts (every detection rate 100 %, every
false-alarm rate 0 %), so the bounds are those of 20/20 and 0/20 at an effective n of 10.
CI size: the 160 runs took 16 s on 2 idle cores (~0.2 s a run: two closed loops and two kernel
estimates).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.montecarlo.golden import check_golden, golden_doc, read_golden
from mpm_testbed.scenarios.montecarlo.rates import wilson_interval

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = Path(__file__).parents[1] / "data" / "golden_tables_kernel.json"
KEYS = tuple(range(1, 9))
TABLES = [str(ROOT / "scenarios" / "paper" / f"table{k}.toml") for k in KEYS]


def _rates(count, n=20, kind="detection", all_match=None):
    return {
        "runs": n,
        "errors": 0,
        "all_match_count": n if all_match is None else all_match,
        "all_match": (n if all_match is None else all_match) / n,
        "conclusions_match": 1.0,
        "channels": {
            "p11": {
                "gain": {"expected": "increased", "kind": kind, "count": count, "n": n, "rate": count / n}
            }
        },
    }


def test_golden_bounds_are_wilson_bounds_of_the_counts():
    doc = golden_doc({"t": _rates(19)}, method="m", z=2.0)
    cell = doc["tables"]["t"]["channels"]["p11"]["gain"]
    # golden 20 runs vs a check of 20 runs: effective n = 10, observed 0.95
    assert cell["min"] == round(wilson_interval(9.5, 10, 2.0)[0], 4)
    assert cell["observed"] == 0.95
    fa = golden_doc({"t": _rates(1, kind="false_alarm")}, method="m")["tables"]["t"]["channels"]["p11"][
        "gain"
    ]
    assert fa["max"] == round(wilson_interval(0.5, 10, 2.0)[1], 4) and "min" not in fa


def test_check_reports_what_dropped_and_by_how_much():
    golden = golden_doc({"t": _rates(20)}, method="m")
    assert check_golden(golden, {"t": _rates(20)}) == []
    bad = check_golden(golden, {"t": _rates(10, all_match=10)})
    assert bad == [
        "t all runs match: 50.0% < minimum 71.4% (golden 100.0%, dropped by 50.0%)",
        "t p11 gain detection: 50.0% < minimum 71.4% (golden 100.0%, dropped by 50.0%)",
    ]
    fa = golden_doc({"t": _rates(0, kind="false_alarm")}, method="m")
    assert check_golden(fa, {"t": _rates(10, kind="false_alarm")}) == [
        "t p11 gain false alarm: 50.0% > maximum 28.6% (golden 0.0%, up by 50.0%)"
    ]
    assert check_golden(golden, {}) == ["t: in the golden file but not measured"]


def test_golden_file_is_honest():
    doc = read_golden(GOLDEN)
    assert (
        doc["method"] == "kernel"
        and doc["check_runs"] == 20
        and set(doc["tables"]) == {f"table{k}" for k in KEYS}
    )
    for t in doc["tables"].values():
        for cells in t["channels"].values():
            for c in cells.values():
                eff = t["runs"] / 2
                lo, hi = wilson_interval(c["observed"] * eff, eff, doc["z"])
                assert c.get("min", lo) == pytest.approx(lo, abs=1e-4) and c.get("max", hi) == pytest.approx(
                    hi, abs=1e-4
                )


def test_read_golden_errors(tmp_path):
    p = tmp_path / "g.json"
    p.write_text('{"format": "other"}')
    with pytest.raises(ScenarioError, match=r"g.json: not a golden file \(format 'mpm-golden/1' expected\)"):
        read_golden(p)
    p.write_text("{")
    with pytest.raises(ScenarioError, match=r"g.json: not a readable JSON file"):
        read_golden(p)


@pytest.mark.slow
def test_detection_accuracy_has_not_regressed(tmp_path, capsys):
    argv = ["montecarlo", *TABLES, "--runs", "20", "--workers", "2"]  # the scenarios' default estimator
    rc = main([*argv, "--out", str(tmp_path), "--no-progress", "--check", str(GOLDEN)])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert f"no regression against {GOLDEN}" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["studies"]) == {f"table{k}" for k in KEYS}


def test_check_exits_1_on_a_regression(tmp_path, capsys):
    doc = read_golden(GOLDEN)
    doc["tables"] = {"table4": doc["tables"]["table4"]}
    doc["tables"]["table4"]["channels"]["p12"]["delay"]["min"] = 1.01  # unreachable: must be reported
    doc["method"] = "varx"  # the fast estimator this check runs (another method's file is refused)
    g = tmp_path / "g.json"
    g.write_text(json.dumps(doc))
    rc = main(
        [
            "montecarlo",
            TABLES[3],
            "--runs",
            "2",
            "--method",
            "varx",
            "--workers",
            "0",
            "--out",
            str(tmp_path),
            "--no-progress",
            "--check",
            str(g),
        ]
    )
    out = capsys.readouterr().out
    assert rc == 1
    assert "REGRESSION against" in out and "table4 p12 delay detection: 100.0% < minimum 101.0%" in out
