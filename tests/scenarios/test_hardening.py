"""Nothing silently wrong, nothing lost, never a traceback: resume of an edited scenario, record
validation, output files (permissions, links, closed pipes), orphaned workers, Ctrl-C at start-up.

The one-line refusals of bad command lines are in the corpus (tests/data/bad/, [command]).
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.montecarlo import study as study_mod
from mpm_testbed.scenarios.montecarlo.executors import open_executor
from mpm_testbed.scenarios.montecarlo.record import RecordError, RunRecord
from mpm_testbed.scenarios.montecarlo.study import (
    load_variant,
    run_study,
    scenario_digest,
    strip_timings,
)
from mpm_testbed.scenarios.report.files import atomic_write

ROOT = Path(__file__).resolve().parents[2]
SMALL = Path(__file__).parents[1] / "data" / "mc_small.toml"


def _scenario_copy(tmp_path: Path, extra: str = "") -> Path:
    """A scenario file of its own (so it can be edited) with the content of mc_small.toml."""
    f = tmp_path / "edit_me.toml"
    f.write_text(f'extends = "{SMALL.resolve()}"\nname = "edit_me"\n{extra}')
    return f


def _mc(path: Path, out: Path, runs: int) -> list[str]:
    return ["montecarlo", str(path), "--runs", str(runs), "--workers", "0", "--out", str(out)]


# ------------------------------------------------------------------ resume of a changed scenario


@pytest.mark.parametrize(
    ("edit", "changed"),
    [
        ("[mismatch]\np22 = { gain = 0.3 }\n", "mismatch"),
        ("samples = 640\n", "samples"),
        ("[noise]\nstd = 0.05\n", "noise"),
    ],
    ids=["mismatch-added", "samples-changed", "noise-changed"],
)
def test_resume_of_an_edited_scenario_is_refused(tmp_path, capsys, edit, changed):
    scn_file = _scenario_copy(tmp_path)
    out = tmp_path / "mc"
    assert main([*_mc(scn_file, out, 2), "--no-progress"]) == 0
    rec_file = out / "records" / "edit_me.varx.jsonl"
    before = rec_file.read_bytes()
    capsys.readouterr()
    scn_file.write_text(scn_file.read_text() + edit)  # the second half of the study sees another file
    assert main([*_mc(scn_file, out, 4), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "written by another study" in err and "scenario content differs from the study's" in err
    assert f"(changed: {changed})" in err, err
    assert rec_file.read_bytes() == before  # nothing appended, nothing mixed


def test_digest_is_of_the_resolved_scenario_not_of_its_text(tmp_path):
    base = scenario_digest(load_variant(str(SMALL.resolve())))
    same = [
        'description = "another description"\n',
        "[mpc]\nprediction_horizon = 30\n",  # MPCSettings' default, written out
        "[diagnosis]\nbaseline = 'nominal'\n",  # the default again
    ]
    for k, text in enumerate(same):
        f = tmp_path / f"same{k}.toml"
        f.write_text(f'extends = "{SMALL.resolve()}"\nname = "mc_small"\n{text}')
        assert scenario_digest(load_variant(str(f))) == base, text
    f = tmp_path / "other.toml"
    f.write_text(f'extends = "{SMALL.resolve()}"\n[mpc]\nprediction_horizon = 25\n')
    other = scenario_digest(load_variant(str(f)))
    assert other["sha256"] != base["sha256"]
    assert [k for k in base["parts"] if base["parts"][k] != other["parts"][k]] == ["mpc"]


def test_prediction_horizon_default_is_what_the_digest_test_assumes():
    from mpm_testbed.mpc import MPCSettings

    assert MPCSettings().prediction_horizon == 30


def test_resume_by_another_version_is_refused(tmp_path, monkeypatch):
    out = tmp_path / "x.jsonl"
    run_study(SMALL, 1, out=out)
    monkeypatch.setattr(study_mod, "tool_version", lambda: "99.0")
    with pytest.raises(ScenarioError, match=r"written by mpm 0\.1\.0, this is mpm 99\.0"):
        run_study(SMALL, 1, out=out, resume=True)


def test_resume_with_fewer_runs_leaves_the_later_records_out(tmp_path):
    out = tmp_path / "x.jsonl"
    run_study(SMALL, 3, out=out)
    st = run_study(SMALL, 2, out=out, resume=True)
    assert [r.run for r in st.records] == [0, 1] and st.computed == 0
    assert len(out.read_text().splitlines()) == 4  # header + 3: nothing removed


# ------------------------------------------------------------------ the typed record


@pytest.fixture(scope="module")
def two_runs():
    with open_executor(0) as ex:
        return run_study(SMALL, 2, executor=ex)


def test_record_round_trips_through_json(two_runs):
    for rec in two_runs.records:
        doc = json.loads(json.dumps(rec.to_json(), allow_nan=True))
        assert RunRecord.from_json(doc) == rec
        assert list(doc)[:7] == [
            "run",
            "root_seed",
            "spawn_key",
            "baseline_spawn_key",
            "scenario",
            "method",
            "error",
        ]
        assert list(doc)[7:] == ["channels", "h0_peak", "baseline", "conclusions", "warnings", "timings"]
    failed = dataclasses.replace(
        two_runs.records[0], error="E: x", channels=None, h0_peak=None, baseline=None
    )
    doc = failed.to_json()
    assert "channels" not in doc and RunRecord.from_json(doc).error == "E: x"
    assert "timings" not in strip_timings(two_runs.records[0])


@pytest.mark.parametrize(
    ("edit", "msg"),
    [
        (lambda d: [1], r"expected a JSON object, got list"),
        (lambda d: {**d, "run": True}, r"run = True; a run index is a whole number >= 0"),
        (lambda d: {**d, "run": 1}, r"spawn_key = \[0\], expected \[1\] for this run"),
        (
            lambda d: {**d, "baseline_spawn_key": [0, 7]},
            r"baseline_spawn_key = \[0, 7\], expected \[0, 1000000\]",
        ),
        (lambda d: {k: v for k, v in d.items() if k != "h0_peak"}, r"missing 'h0_peak'"),
        (lambda d: {**d, "channels": {}}, r"channels must be a non-empty object"),
        (
            lambda d: {**d, "channels": {**d["channels"], "p11": {**d["channels"]["p11"], "eta": "big"}}},
            r"channels.p11.eta must be a number, got 'big'",
        ),
        (
            lambda d: {**d, "channels": {**d["channels"], "p11": {"eta": 1.0}}},
            r"channels.p11 lacks sigma, alpha, beta",
        ),
        (lambda d: {**d, "h0_peak": {"p11": 1.0}}, r"h0_peak must name the same channels as channels"),
        (lambda d: {**d, "conclusions": {"p11": "gain"}}, r"conclusions must map channels to lists"),
        (lambda d: {**d, "timings": {"total": "slow"}}, r"timings must be an object of numbers"),
    ],
    ids=[
        "list",
        "bool-run",
        "run-vs-seed",
        "baseline-key",
        "no-h0-peak",
        "no-channels",
        "eta-string",
        "channel-keys",
        "peak-channels",
        "conclusions",
        "timings",
    ],
)
def test_from_json_names_the_bad_field(two_runs, edit, msg):
    doc = json.loads(json.dumps(two_runs.records[0].to_json(), allow_nan=True))
    with pytest.raises(RecordError, match=msg):
        RunRecord.from_json(edit(doc))


def test_a_record_of_another_root_seed_is_refused_on_resume(tmp_path, two_runs):
    out = tmp_path / "x.jsonl"
    run_study(SMALL, 1, out=out)
    doc = two_runs.records[1].to_json()
    doc["root_seed"] = 5
    with open(out, "a") as fh:
        fh.write(json.dumps(doc, allow_nan=True) + "\n")
    with pytest.raises(ScenarioError, match=r"x.jsonl: line 3 is not a record of this study \(root_seed = 5"):
        run_study(SMALL, 2, out=out, resume=True)


def test_every_run_failing_writes_a_summary_with_null_rates(tmp_path, capsys):
    out = tmp_path / "mc"
    argv = [*_mc(SMALL, out, 2), "--no-progress", "--method", "test_bad_inputs:fails"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "0/2 runs with all verdicts matching (0.0%)" in text and "2 failed" in text
    doc = json.loads((out / "summary.json").read_text())["studies"]["mc_small"]
    assert doc["rates"]["errors"] == 2 and doc["mean_run_seconds"] is None
    cells = [c for ch in doc["rates"]["channels"].values() for c in ch.values()]
    assert cells and all(c["rate"] is None and c["n"] == 0 for c in cells)


def test_save_golden_refuses_a_study_with_failed_runs(tmp_path, capsys):
    argv = [*_mc(SMALL, tmp_path / "mc", 1), "--no-progress", "--method", "test_bad_inputs:fails"]
    assert main([*argv, "--save-golden", str(tmp_path / "g.json")]) == 2
    assert "cannot save a golden file: 1 of the 1 runs of mc_small failed" in capsys.readouterr().err
    assert not (tmp_path / "g.json").exists()


# ------------------------------------------------------------------ output files


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_new_files_honour_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        atomic_write(tmp_path / "a.json", "{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == mode


def test_a_replaced_file_keeps_its_mode_and_no_temporary_is_left(tmp_path):
    f = tmp_path / "a.json"
    f.write_text("old")
    f.chmod(0o640)
    atomic_write(f, "new")
    assert f.read_text() == "new" and stat.S_IMODE(f.stat().st_mode) == 0o640
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_a_symbolic_link_is_written_through(tmp_path):
    target = tmp_path / "real" / "record.csv"
    target.parent.mkdir()
    target.write_text("old")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    atomic_write(link, "new")
    assert link.is_symlink() and link.resolve() == target.resolve()
    assert target.read_text() == "new"
    dangling = tmp_path / "dangling.csv"
    dangling.symlink_to(tmp_path / "real" / "later.csv")
    atomic_write(dangling, "made")
    assert dangling.is_symlink() and (tmp_path / "real" / "later.csv").read_text() == "made"


def test_cli_outputs_are_0644_under_the_default_umask(tmp_path):
    old = os.umask(0o022)
    try:
        assert main(["simulate", str(SMALL), "--out", str(tmp_path / "r.csv")]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "r.csv").stat().st_mode) == 0o644


def _mpm(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mpm_testbed", *args], cwd=ROOT, **kw)


def test_a_closed_pipe_loses_no_file_and_prints_no_traceback(tmp_path):
    out = tmp_path / "r.json"
    r, w = os.pipe()
    os.close(r)  # the reader is gone before anything is printed: `mpm run ... | (exit 0)`
    p = _mpm("run", str(SMALL), "--json", str(out), stdout=w, stderr=subprocess.PIPE, text=True)
    os.close(w)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 141, err
    assert err == "", err
    doc = json.loads(out.read_text())
    assert set(doc["channels"]) == {"p11", "p12", "p21", "p22"}


def test_a_full_standard_output_is_one_line_after_the_files(tmp_path):
    out = tmp_path / "r.json"
    with open("/dev/full", "w") as full:
        p = _mpm("run", str(SMALL), "--json", str(out), stdout=full, stderr=subprocess.PIPE, text=True)
        _, err = p.communicate(timeout=300)
    assert p.returncode == 1, err
    assert err.strip() == "mpm: error: cannot write to standard output (No space left on device)"
    assert json.loads(out.read_text())["scenario"] == "mc_small"


# ------------------------------------------------------------------ processes


def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_exit_when_the_parent_is_killed(tmp_path):
    p = _mpm(
        *[
            "montecarlo",
            str(SMALL),
            "--runs",
            "40",
            "--workers",
            "1",
            "--out",
            str(tmp_path),
            "--no-progress",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    kids: set[int] = set()
    while time.monotonic() < deadline and len(kids) < 2:  # the pool worker and the resource tracker
        kids = _children(p.pid)
        time.sleep(0.1)
    assert len(kids) >= 2, kids
    p.send_signal(signal.SIGKILL)
    p.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.1)
    left = [k for k in kids if _alive(k)]
    for k in left:  # never leave them behind, even when the test fails
        os.kill(k, signal.SIGKILL)
    assert not left, f"still alive after the parent died: {left}"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_during_start_up_is_one_line_and_exit_130(tmp_path):
    p = _mpm(
        "run", str(SMALL), "--json", str(tmp_path / "r.json"), stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # interrupt while numpy and the solvers load
        try:
            maps = Path(f"/proc/{p.pid}/maps").read_text()
        except OSError:
            maps = ""
        if "numpy" in maps:
            break
        time.sleep(0.005)
    p.send_signal(signal.SIGINT)
    _out, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    assert err.decode().strip() == "mpm: interrupted"
    assert not (tmp_path / "r.json").exists()
