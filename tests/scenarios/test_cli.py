"""End to end: ``mpm`` as a subprocess on the paper's table files."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAPER = json.loads((Path(__file__).parents[1] / "data" / "paper_tables.json").read_text())
CHANNEL_KEYS = {
    "input": str,
    "output": str,
    "eta": float,
    "sigma": int,
    "alpha": float,
    "beta": float,
    "I_eta": float,
    "I_alpha": float,
    "I_beta": float,
    "mismatch": bool,
    "delay": str,
    "time_constant": str,
    "gain": str,
    "status": str,
    "detectable": dict,
}
ALLOWED = {
    "delay": {"unchanged", "increased", "decreased"},
    "time_constant": {"unchanged", "changed"},
    "gain": {"unchanged", "increased", "decreased", "undetermined"},
    "status": {"diagnosed"},
}
_NAMES = {"p11": ("R", "yT"), "p12": ("S", "yT"), "p21": ("R", "yB"), "p22": ("S", "yB")}


def mpm(*args, cwd=None):
    env = dict(os.environ, PYTHONWARNINGS="error::DeprecationWarning:scenarios")
    return subprocess.run(
        [sys.executable, "-m", "mpm_testbed", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        env=env,
        timeout=300,
    )


def _verdicts_to_conclusions(channels):
    out = {}
    for name, c in channels.items():
        flagged = []
        if c["gain"] in ("increased", "decreased"):
            flagged.append("gain")
        if c["time_constant"] == "changed":
            flagged.append("time_constant")
        if c["delay"] != "unchanged":
            flagged.append("delay")
        if flagged:
            out[name] = sorted(flagged)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("k", range(1, 9), ids=[f"table{k}" for k in range(1, 9)])
def test_run_table_json_verdicts_match_paper(tmp_path, k):
    out = tmp_path / f"t{k}.json"
    p = mpm("run", ROOT / "scenarios" / "paper" / f"table{k}.toml", "--json", out)
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    assert doc["scenario"] == f"table{k}" and doc["method"] == "kernel" and doc["lags"] == 80
    assert isinstance(doc["seed"], int)
    assert set(doc["channels"]) == set(_NAMES)
    for name, c in doc["channels"].items():
        for key, typ in CHANNEL_KEYS.items():
            assert isinstance(c[key], typ), (name, key, c[key])
        for key, allowed in ALLOWED.items():
            assert c[key] in allowed
        assert (c["input"], c["output"]) == _NAMES[name]
        if not c["mismatch"]:
            assert (c["delay"], c["time_constant"], c["gain"]) == ("unchanged",) * 3
    want = {c: sorted(v) for c, v in PAPER["conclusions"][str(k)].items()}
    assert _verdicts_to_conclusions(doc["channels"]) == want
    # the printed table has the documented rows
    for row in ("η", "σ", "α", "β", "I^η", "I^α", "I^β", "mismatch", "delay", "gain"):
        assert row in p.stdout


def test_simulate_writes_named_columns(tmp_path):
    out = tmp_path / "rec.csv"
    p = mpm("simulate", ROOT / "scenarios" / "paper" / "table2.toml", "--out", out, "--seed", "4")
    assert p.returncode == 0, p.stderr
    lines = out.read_text().splitlines()
    assert lines[0] == "time,r_yT,r_yB,u_R,u_S,y_yT,y_yB"
    assert len(lines) == 3001
    # same seed, same record
    out2 = tmp_path / "rec2.csv"
    assert (
        mpm("simulate", ROOT / "scenarios" / "paper" / "table2.toml", "--out", out2, "--seed", "4").returncode
        == 0
    )
    assert out2.read_text() == out.read_text()


BAD_CLI = [
    ("missing-file", ["run", "nope.toml"], "no such file"),
    ("bad-method", ["run", "scenarios/paper/table1.toml", "--method", "magic"], "unknown method 'magic'"),
    ("bad-seed", ["run", "scenarios/paper/table1.toml", "--seed", "-3"], "--seed"),
    ("no-args", ["run"], "required"),
    ("unknown-command", ["fly"], "invalid choice"),
    ("simulate-no-out", ["simulate", "scenarios/paper/table1.toml"], "--out"),
]


@pytest.mark.parametrize("args,pattern", [(a, p) for _, a, p in BAD_CLI], ids=[i for i, _, _ in BAD_CLI])
def test_user_mistakes_exit_2_with_one_line(args, pattern):
    p = mpm(*args)
    assert p.returncode == 2
    err = p.stderr.strip().splitlines()
    assert len(err) == 1, p.stderr
    assert pattern in err[0]
    assert "Traceback" not in p.stderr


def test_bad_toml_file_exit_2_and_no_output(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        'extends = "%s"\n[mismatch]\np11 = { gain = "lots" }\n' % (ROOT / "scenarios" / "wood_berry.toml")
    )
    out = tmp_path / "out.json"
    p = mpm("run", bad, "--json", out)
    assert p.returncode == 2 and "gain must be a number" in p.stderr
    assert not out.exists()


def test_help_on_every_command():
    for cmd in ([], ["run"], ["reproduce"], ["simulate"]):
        p = mpm(*cmd, "--help")
        assert p.returncode == 0 and "usage: mpm" in p.stdout


@pytest.mark.slow
def test_reproduce_writes_every_artefact_and_matches_the_paper(tmp_path):
    out = tmp_path / "out"
    p = mpm("reproduce", "--out", out)
    assert p.returncode == 0, p.stderr
    progress = [line for line in p.stdout.splitlines() if line.startswith("[")]
    assert len(progress) == 8 and all("verdicts match the paper" in line for line in progress)
    assert "8/8 tables match the paper's conclusions with kernel" in p.stdout
    for k in range(1, 9):
        doc = json.loads((out / f"table{k}.json").read_text())
        assert doc["table"] == k and doc["matches_paper"] is True
        assert doc["paper"]["eta"] == PAPER["tables"][str(k)]["eta"]
        assert "paper_method" in doc and doc["paper_method"]["method"] == "subspace"
    for name in ("fig2_signals.png", "fig3_markov.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| 8 |" in (out / "report.md").read_text()
    assert not list(out.glob(".*.tmp"))  # no half-written files


@pytest.mark.slow
def test_run_says_which_baseline_it_used(tmp_path):
    out = tmp_path / "same.json"
    p = mpm("run", ROOT / "scenarios" / "wood_berry.toml", "--json", out)
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    assert "baseline: nominal plant on the same seed" in p.stdout
    assert doc["baseline_seed"] == doc["seed"] == 1 and "same seed" in doc["baseline_description"]
    # the same record compared with itself: every level I is exactly 0
    assert all(c[k] == 0 for c in doc["channels"].values() for k in ("I_eta", "I_alpha", "I_beta"))
    out = tmp_path / "independent.json"
    p = mpm("run", ROOT / "scenarios" / "wood_berry.toml", "--baseline-seed", "7", "--json", out)
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    assert "baseline: independent nominal record (seed 7)" in p.stdout
    assert doc["baseline_seed"] == 7 and doc["baseline_description"].startswith("independent")
    assert any(c["I_eta"] != 0 for c in doc["channels"].values())
    bad = mpm("run", ROOT / "scenarios" / "wood_berry.toml", "--baseline-seed", "-1")
    assert bad.returncode == 2 and "--baseline-seed" in bad.stderr
