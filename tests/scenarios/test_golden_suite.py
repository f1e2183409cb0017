"""Regression test of detection on two plant-suite plants (not Wood-Berry), against golden files.

The golden files ``tests/data/golden_suite_kernel.json`` and ``golden_suite_foptd.json`` (the
default estimator of these FOPTD plants, ``foptd``, and ``kernel``, each with the measured noise
floor of each scenario's ``null_runs``) were written by::

    mpm montecarlo scenarios/suite/s01_2x2_easy.toml scenarios/suite/s01_2x2_easy_mismatch.toml \\
        scenarios/suite/s04_3x2.toml scenarios/suite/s04_3x2_mismatch.toml --runs 20 --workers 2 \\
        --method M --save-golden tests/data/golden_suite_M.json

s01 is an easy 2x2; s04 a 3x2 (non-square, more outputs than inputs) whose mismatch variant
changes a weak channel's gain (p22, per-sample response below the noise), a strong gain, a time
constant and a delay.  All 80 runs had every verdict right, so the bounds are the Wilson bounds
(z = 2, :mod:`scenarios.montecarlo.golden`) of 20/20 and 0/20 at an effective n of 10: a loss of
about a third of the detections or a false alarm in several runs in 20 fails, chance alone rarely.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.montecarlo.golden import read_golden
from mpm_testbed.scenarios.montecarlo.rates import wilson_interval

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(__file__).parents[1] / "data"
GOLDEN = {m: DATA / f"golden_suite_{m}.json" for m in ("kernel", "foptd")}
NAMES = ("s01_2x2_easy", "s01_2x2_easy_mismatch", "s04_3x2", "s04_3x2_mismatch")
SCENARIOS = [str(ROOT / "scenarios" / "suite" / f"{n}.toml") for n in NAMES]


@pytest.mark.parametrize("method", sorted(GOLDEN))
def test_suite_golden_file_is_honest(method):
    """The bounds are the Wilson bounds of the stored observations, and the mismatch variants hold
    detections of every injected change (a golden file of false alarms only would guard nothing)."""
    doc = read_golden(GOLDEN[method])
    assert doc["method"] == method and doc["check_runs"] == 20 and set(doc["tables"]) == set(NAMES)
    kinds = {"detection": 0, "false_alarm": 0}
    for t in doc["tables"].values():
        eff = t["runs"] / 2
        for cells in t["channels"].values():
            for c in cells.values():
                kinds[c["kind"]] += 1
                lo, hi = wilson_interval(c["observed"] * eff, eff, doc["z"])
                bound = c["min"] if c["kind"] == "detection" else c["max"]
                assert bound == pytest.approx(lo if c["kind"] == "detection" else hi, abs=1e-4)
    assert kinds["detection"] >= 8 and kinds["false_alarm"] > 0
    s04 = doc["tables"]["s04_3x2_mismatch"]["channels"]
    assert s04["p22"]["gain"]["kind"] == "detection"  # the weak channel's gain change is guarded


def test_a_golden_file_of_another_method_is_refused_before_any_run(tmp_path, capsys):
    argv = ["montecarlo", *SCENARIOS, "--runs", "2", "--out", str(tmp_path / "out")]
    rc = main([*argv, "--no-progress", "--method", "kernel", "--check", str(GOLDEN["foptd"])])
    err = capsys.readouterr().err
    assert rc == 2
    assert "method 'foptd'" in err and "runs 'kernel'" in err and "--method foptd" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
@pytest.mark.parametrize("method", sorted(GOLDEN))
def test_suite_detection_has_not_regressed(tmp_path, capsys, method):
    argv = ["montecarlo", *SCENARIOS, "--runs", "20", "--workers", "2", "--out", str(tmp_path)]
    rc = main([*argv, "--no-progress", "--method", method, "--check", str(GOLDEN[method])])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert f"no regression against {GOLDEN[method]}" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["studies"]) == set(NAMES)
