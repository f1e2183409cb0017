"""Monte Carlo engine: identical records on every executor, resume after a kill, failures recorded.

Uses ``tests/data/mc_small.toml`` (Table 8, 600 samples, 30 lags, varx) so a run takes ~0.3 s.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mpm_testbed import diagnose, identify
from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.montecarlo.calibration import (
    calibrate,
    calibrate_bands,
    flag_rates,
    rediagnose,
    scenario_tolerance,
)
from mpm_testbed.scenarios.montecarlo.executors import BLAS_VARIABLES, WORKER_MALLOC, open_executor
from mpm_testbed.scenarios.montecarlo.record import RunRecord
from mpm_testbed.scenarios.montecarlo.study import (
    BASELINE_KEY,
    load_variant,
    run_one,
    run_seeds,
    run_study,
    strip_timings,
)
from mpm_testbed.scenarios.run import run_scenario

ROOT = Path(__file__).resolve().parents[2]
SMALL = str(Path(__file__).parents[1] / "data" / "mc_small.toml")


def flaky_varx(r, u, y, *, lags=80, measured=None, u_limits=None, **options):
    """A user estimator for ``--method test_montecarlo:flaky_varx``: fails on records whose first
    setpoint averages above 0 (monitored or baseline: runs 0, 1, 3, 5 of six fail)."""
    if r[:, 0].mean() > 0:
        raise RuntimeError("flaky estimator refused this record")
    return identify.varx(r, u, y, lags=lags, measured=measured, u_limits=u_limits, **options)


def _worker_env():
    """What a worker process sees of the variables ``open_executor`` sets for it."""
    return {k: os.environ.get(k) for k in (*BLAS_VARIABLES, *WORKER_MALLOC)}


def _records(path):
    lines = Path(path).read_text().splitlines()
    recs = [RunRecord.from_json(json.loads(x)) for x in lines[1:]]
    return json.loads(lines[0])["header"], {r.run: r for r in recs}


@pytest.fixture(scope="module")
def serial():
    with open_executor(0) as ex:
        return run_study(SMALL, 5, executor=ex)


def test_seeds_are_spawn_keys_of_the_root():
    ss, bs = run_seeds(7, 3)
    assert ss.entropy == bs.entropy == 7
    assert ss.spawn_key == (3,) and bs.spawn_key == (3, BASELINE_KEY)
    a = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(3, 0))).random(3)
    b = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(3, BASELINE_KEY, 0))).random(3)
    assert not np.allclose(a, b)


def test_record_is_run_scenario_with_the_documented_seeds(serial):
    scn = load_variant(str(Path(SMALL).resolve()))
    ss, bs = run_seeds(scn.seed, 2)
    with open_executor(0):
        res = run_scenario(scn, seed=ss, baseline_seed=bs)
    rec = serial.records[2]
    assert rec.run == 2 and rec.spawn_key == [2] and rec.baseline_spawn_key == [2, BASELINE_KEY]
    assert rec.channels == {k: v.as_dict() for k, v in res.diagnosis.channels.items()}
    assert rec.baseline["p12"]["eta"] == float(res.baseline_signatures.eta[0, 1])
    assert rec.conclusions == res.diagnosis.conclusions()
    assert [r.run for r in serial.records] == [0, 1, 2, 3, 4]


def test_any_run_recomputes_alone(serial):
    with open_executor(0):
        alone = run_one(str(Path(SMALL).resolve()), 3, serial.root_seed, serial.method)
    assert strip_timings(alone) == strip_timings(serial.records[3])


@pytest.mark.slow
def test_identical_records_on_process_pool_and_dask(serial, tmp_path):
    want = [strip_timings(r) for r in serial.records]
    env = {**dict.fromkeys(BLAS_VARIABLES, "1"), **WORKER_MALLOC}
    before = dict(os.environ)
    with open_executor(2) as ex:
        pool = run_study(SMALL, 5, executor=ex, out=tmp_path / "pool.jsonl")
        assert ex.submit(_worker_env).result() == env
    assert [strip_timings(r) for r in pool.records] == want
    # the file holds the same records, in completion order
    _, on_disk = _records(tmp_path / "pool.jsonl")
    assert [strip_timings(on_disk[k]) for k in range(5)] == want
    pytest.importorskip("distributed")
    with open_executor(2, local_cluster=True) as ex:
        dask = run_study(SMALL, 5, executor=ex)
        # the nanny's default MALLOC_TRIM_THRESHOLD_ (65536) is replaced
        assert ex.submit(_worker_env).result() == env
    assert [strip_timings(r) for r in dask.records] == want
    # the nannies wrote their pre-spawn environment into this process; it is undone
    assert dict(os.environ) == before


@pytest.mark.slow
def test_resume_after_kill_completes_with_identical_records(serial, tmp_path):
    out = tmp_path / "mc"
    cmd = [
        sys.executable,
        "-m",
        "mpm_testbed.scenarios.cli",
        "montecarlo",
        SMALL,
        "--runs",
        "5",
        "--workers",
        "1",
    ]
    cmd += ["--out", str(out), "--no-progress"]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    rec_file = out / "records" / "mc_small.varx.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if rec_file.exists() and len(rec_file.read_text().splitlines()) >= 3:  # header + 2 runs
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    _, partial = _records(rec_file)
    assert 2 <= len(partial) < 5
    with open(rec_file, "a") as fh:  # the run being written when the study died
        fh.write('{"run": 4, "root_seed": 1, "spaw')
    assert (
        main(
            [
                "montecarlo",
                SMALL,
                "--runs",
                "5",
                "--workers",
                "0",
                "--out",
                str(out),
                "--resume",
                "--no-progress",
            ]
        )
        == 0
    )
    _, done = _records(rec_file)
    assert sorted(done) == [0, 1, 2, 3, 4]
    assert [strip_timings(done[k]) for k in range(5)] == [strip_timings(r) for r in serial.records]
    summary = json.loads((out / "summary.json").read_text())["studies"]["mc_small"]
    assert summary["computed"] == 5 - len(partial) and summary["rates"]["runs"] == 5


def test_failing_runs_are_recorded_and_the_study_goes_on(tmp_path):
    with open_executor(0) as ex:
        st = run_study(SMALL, 6, executor=ex, method="test_montecarlo:flaky_varx", out=tmp_path / "f.jsonl")
    errs = [r for r in st.records if r.error]
    assert [r.run for r in errs] == [0, 1, 3, 5]
    assert all("RuntimeError: flaky estimator refused this record" in r.error for r in errs)
    ok = [r for r in st.records if not r.error]
    assert ok[0].method == "test_montecarlo:flaky_varx" and ok[0].channels


def test_rediagnose_reproduces_the_records(serial):
    scn = load_variant(str(Path(SMALL).resolve()))
    tol = scenario_tolerance(scn)
    for rec in serial.records:
        d = rediagnose(rec, scn, thresholds=diagnose.Thresholds(), tolerance=tol)
        assert {k: v.as_dict() for k, v in d.channels.items()} == rec.channels


def test_tolerances_are_reused_only_for_the_same_model_lags_and_table():
    from mpm_testbed.scenarios.run import mapped_tolerance
    from mpm_testbed.scenarios.tolerance import ParameterChange

    scn = load_variant(str(Path(SMALL).resolve()))

    def fresh(model, lags, change):  # what diagnose_signatures computed before the cache
        return diagnose.Tolerance.from_model(
            model, lags, gain=change.gain, time_constant=change.time_constant, delay=change.delay
        )

    slower = scn.model.perturbed(time_constant=0.5)
    default, wider = ParameterChange(), ParameterChange(gain=0.2)
    cases = [(scn.model, scn.lags, default), (scn.model, scn.lags, wider), (slower, scn.lags, default)]
    cases += [(scn.model, scn.lags + 5, default), (scn.model, scn.lags, default)]  # the last: a hit
    got = [mapped_tolerance(m, lags, table) for m, lags, table in cases]
    assert got[4] is got[0]
    for (m, lags, table), tol in zip(cases, got, strict=True):
        want = fresh(m, lags, table)
        for name in ("eta", "alpha_hi", "alpha_lo", "beta_hi", "beta_lo"):
            np.testing.assert_array_equal(getattr(tol, name), getattr(want, name))
            assert not getattr(tol, name).flags.writeable  # shared between runs: read-only
    assert not np.array_equal(got[0].alpha_hi, got[1].alpha_hi)
    assert not np.array_equal(got[0].beta_hi, got[2].beta_hi)


def test_calibrated_thresholds_meet_the_false_alarm_rate_on_nominal_runs():
    with open_executor(0) as ex:
        nominal = run_study(SMALL, 6, executor=ex, mismatch={})
    scn = nominal.scenario
    assert not any(np.any(v) for v in scn.mismatch.values())
    tol = scenario_tolerance(scn)
    # diagnose itself is the oracle: each channel's own quantile leaves at most floor(p n) alarms
    for p in (0.2, 0.4):
        cal = calibrate(nominal.records, scn, false_alarm=p)
        pasted = flag_rates(
            nominal.records, scn, thresholds=diagnose.Thresholds(**cal.thresholds), tolerance=tol
        )
        for c in pasted:
            for verdict, key in (("mismatch", "eta"), ("gain", "alpha"), ("time_constant", "beta")):
                own = {**cal.thresholds, key: cal.per_channel[c][key]}
                rate = flag_rates(nominal.records, scn, thresholds=diagnose.Thresholds(**own), tolerance=tol)[
                    c
                ]
                slack = cal.delay_false_alarm[c]  # a delay verdict alarms whatever the thresholds
                assert rate[verdict] <= np.floor(p * 6) / 6 + slack + 1e-12
                assert pasted[c][verdict] <= rate[verdict] + 1e-12  # the pasted (largest) alarms no more
        toml = cal.to_toml()
        assert toml.startswith("[diagnosis.thresholds]") and f"eta = {cal.thresholds['eta']:.4f}" in toml
        assert diagnose.Thresholds.from_dict(cal.thresholds)  # pastes into a scenario file
    tight = calibrate(nominal.records, scn, false_alarm=0.01)
    assert all(tight.thresholds[k] >= cal.thresholds[k] for k in cal.thresholds)


def test_noise_floor_bands_are_the_nominal_quantiles():
    with open_executor(0) as ex:
        nominal = run_study(SMALL, 6, executor=ex, mismatch={})
    scn = nominal.scenario
    p = 0.4
    bands = calibrate_bands(nominal.records, scn, false_alarm=p).broadcast(scn.model.shape)
    for c in ("p11", "p12", "p21", "p22"):
        i, j = scn.model.channel_index(c)
        rows = [r.channels[c] for r in nominal.records]
        alpha = np.array([r["alpha"] for r in rows])  # raw: the default thresholds compare raw values
        shape = np.array([r["beta"] for r in rows]) / nominal.records[0].h0_peak[c] / (1 + alpha)
        for key, v in (("alpha", alpha), ("beta", shape)):
            lo, hi = np.quantile(v, p / 4, method="lower"), np.quantile(v, 1 - p / 4, method="higher")
            assert bands[f"{key}_lo"][i, j] == pytest.approx(min(lo, 0.0), abs=1e-12)
            assert bands[f"{key}_hi"][i, j] == pytest.approx(max(hi, 0.0), abs=1e-12)
    assert np.all(bands["eta"] < 1e-300)  # η does not gate
    with pytest.raises(ScenarioError, match=r"false_alarm = 1.5; give a fraction in \(0, 1\)"):
        calibrate_bands(nominal.records, scn, false_alarm=1.5)
    with pytest.raises(ScenarioError, match=r"calibrate_bands: no nominal run without error"):
        calibrate_bands([dataclasses.replace(nominal.records[0], error="x")], scn)


def test_study_errors(tmp_path):
    with pytest.raises(ScenarioError, match=r"runs = 0; give a whole number >= 1"):
        run_study(SMALL, 0)
    with pytest.raises(ScenarioError, match=r"workers = -1; give a whole number >= 0"):
        with open_executor(-1):
            pass
    out = tmp_path / "x.jsonl"
    with open_executor(0) as ex:
        run_study(SMALL, 1, executor=ex, out=out)
        with pytest.raises(ScenarioError, match=r"x.jsonl: exists; pass --resume"):
            run_study(SMALL, 1, executor=ex, out=out)
        with pytest.raises(ScenarioError, match=r"x.jsonl: written by another study"):
            run_study(SMALL, 1, executor=ex, out=out, resume=True, seed=2)
    out.write_text('{"header": 1}\nnot json\n')
    with pytest.raises(ScenarioError, match=r"line 2 is not JSON; the file is damaged"):
        run_study(SMALL, 1, out=out, resume=True)


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["--runs", "0"], r"--runs: expected a whole number >= 1, got '0'"),
        (["--runs", "2", "--truth", "gain"], r"expected KEY=VALUE \(e.g. gain=0.1\), got 'gain'"),
        (["--runs", "2", "--truth", "tau=0.1"], r"--truth: unknown key 'tau'"),
        (["--runs", "2", "--truth", "gain=1.5"], r"--truth gain = 1.5; give a finite number > 0 and < 1"),
        (["--runs", "2", "--check", "nope.json"], r"--check nope.json: no such file"),
        (["--runs", "2", "--workers", "1", "--scheduler", "tcp://x:1"], r"not allowed with argument"),
        (["--runs", "2", "--method", "nosuch"], r"unknown method 'nosuch'"),
    ],
)
def test_cli_errors(argv, msg, capsys, tmp_path):
    assert main(["montecarlo", SMALL, "--out", str(tmp_path), "--no-progress", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mpm: error:")
    assert __import__("re").search(msg, err), err


@pytest.mark.slow
def test_thresholds_command_prints_a_pasteable_table(tmp_path, capsys):
    out = tmp_path / "th"
    argv = ["thresholds", SMALL, "--runs", "4", "--workers", "0", "--out", str(out), "--no-progress"]
    argv += ["--false-alarm", "0.25", "--gain-sizes", "0.2", "--tc-sizes", "0.5", "--delay-sizes", "1"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    doc = json.loads((out / "thresholds.json").read_text())
    block = text[text.index("[diagnosis.thresholds]") :].split("\n\n")[0].split("delay false-alarm")[0]
    assert block.strip() == doc["toml"]
    scn_file = tmp_path / "calibrated.toml"
    scn_file.write_text(f'extends = "{Path(SMALL).resolve()}"\n{block}')
    scn = load_variant(str(scn_file))
    got = {k: getattr(scn.thresholds, k) for k in doc["calibration"]["thresholds"]}
    assert got == pytest.approx(doc["calibration"]["thresholds"], abs=1e-4)
    stamp = {"tool_version", "schema_version"}  # every JSON file leads with these
    power = json.loads((out / "power.json").read_text())
    assert set(power) - stamp == {"gain", "time_constant", "delay"} and power["delay"]["sizes"] == [1]
    assert set(power["gain"]["power"]) == {"p11", "p12", "p21", "p22"}
    roc = json.loads((out / "roc.json").read_text())
    assert roc["positives"]["gain"] == {"gain": 0.2} and len(roc["mismatch"]["grid"]) == 50
    assert (out / "power.png").stat().st_size > 0 and (out / "roc.png").stat().st_size > 0
    limits = json.loads((out / "limits.json").read_text())
    assert set(limits) - stamp == {"gain", "time_constant", "delay", "nominal_flag_rate", "bands"}
    assert "Detection limits: noise-floor bands at 0.25 false alarm" in text
    for c, rates in limits["nominal_flag_rate"].items():  # in-sample: the extremes sit on the bands
        assert rates["gain"] == 0 and rates["time_constant"] == 0 and rates["mismatch"] == 0, c
