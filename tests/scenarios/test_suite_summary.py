"""plant_summary: the suite figures from hand-made Monte Carlo records."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from mpm_testbed.scenarios.montecarlo import RunRecord, load_variant, plant_summary
from mpm_testbed.scenarios.montecarlo.suite import run_flagged

SUITE = Path(__file__).resolve().parents[2] / "scenarios" / "suite"
QUIET = {"mismatch": False, "delay": "unchanged", "time_constant": "unchanged", "gain": "unchanged"}


def _ch(**kw):
    return {**QUIET, "status": "diagnosed", **kw}


def _rec(channels, absent=None, error=None, total=1.0, k=0):
    return RunRecord(
        run=k,
        root_seed=1,
        spawn_key=[k],
        baseline_spawn_key=[k, 1_000_000],
        scenario="s",
        method="kernel",
        error=error,
        channels=None if error else channels,
        absent=absent or {},
        timings={"total": total},
    )


def test_summary_counts_clean_runs_detections_and_false_alarms():
    # s01's mismatch variant: p11 gain +30 %, p12 time constant +60 %, p22 delay +1; p21 unchanged
    mis_scn = load_variant(str(SUITE / "s01_2x2_easy_mismatch.toml"))
    nom_scn = load_variant(str(SUITE / "s01_2x2_easy.toml"))
    right = {
        "p11": _ch(mismatch=True, gain="increased"),
        "p12": _ch(mismatch=True, time_constant="changed", gain="undetermined"),
        "p21": _ch(),
        "p22": _ch(mismatch=True, delay="increased"),
    }
    quiet = {c: _ch() for c in right}
    nominal = [
        _rec(quiet, total=2.0),
        _rec({**quiet, "p21": _ch(mismatch=True, delay="increased")}, total=2.0),
        _rec(quiet, absent={"p99": {**QUIET, "status": "appeared", "mismatch": True}}, total=2.0),
        _rec(None, error="ValueError: x", total=2.0),
    ]
    mismatch = [
        _rec(right),
        _rec({**right, "p21": _ch(mismatch=True, gain="decreased")}),  # a false alarm on p21
        _rec({**right, "p22": _ch()}),  # the delay missed
        _rec(right),
    ]
    s = plant_summary(
        SimpleNamespace(records=nominal, scenario=nom_scn),
        SimpleNamespace(records=mismatch, scenario=mis_scn),
    )
    assert s["clean"] == pytest.approx(1 / 4)  # one clean run of four (the failed one counts against)
    assert s["errors"] == {"nominal": 1, "mismatch": 0} and s["first_error"] == "ValueError: x"
    assert set(s["changes"]) == {"p11", "p12", "p22"}
    assert s["changes"]["p11"]["rate"] == 1.0 and s["changes"]["p22"]["rate"] == pytest.approx(3 / 4)
    assert s["false_alarm_mismatch"] == pytest.approx(1 / 4)
    assert s["inconclusive"] == 0.0
    assert s["cost"] == pytest.approx((4 * 2.0 + 4 * 1.0) / 8)  # a failed run cost time too


def test_run_flagged_sees_appeared_channels():
    assert not run_flagged(_rec({"p11": _ch()}, absent={"p12": {**QUIET, "status": "absent"}}))
    assert run_flagged(_rec({"p11": _ch()}, absent={"p12": {**QUIET, "status": "appeared"}}))


def test_record_keeps_absent_channels_through_json():
    sigs = {"eta": 0.1, "sigma": 0, "alpha": 0.0, "beta": 0.0, "I_eta": 0.0, "I_alpha": 0.0, "I_beta": 0.0}
    full = {"p11": {**sigs, **_ch()}}
    kw = dict(h0_peak={"p11": 1.0}, baseline=None, conclusions={})
    rec = RunRecord(
        **{**vars(_rec(full, absent={"p12": {**QUIET, "status": "appeared", "identified_gain": 2.0}})), **kw}
    )
    back = RunRecord.from_json(rec.to_json())
    assert back == rec and back.absent["p12"]["status"] == "appeared"
    plain = RunRecord(**{**vars(_rec(full)), **kw})
    assert "absent" not in plain.to_json()  # a model that lacks no channel: the record reads as before
