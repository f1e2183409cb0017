"""The ``mpm`` command as a scheduled job sees it: exit codes, ASCII-only output streams, no fake levels."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mpm_testbed.scenarios.cli import ascii_fallback, main

ROOT = Path(__file__).resolve().parents[2]
PAPER = ROOT / "scenarios" / "paper"
MODEL = ROOT / "scenarios" / "wood_berry_model.toml"


@pytest.fixture(scope="module")
def table8_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("t8") / "t8.csv"
    assert main(["simulate", str(PAPER / "table8.toml"), "--out", str(path)]) == 0
    return path


def test_mpm_alone_prints_usage_and_exits_2(capsys):
    assert main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: mpm") and "give a command" in err


@pytest.mark.parametrize(
    ("table", "flag", "code"),
    [("table1", True, 0), ("table3", True, 3), ("table3", False, 0)],
    ids=["clean", "flagged", "flagged-without-flag"],
)
def test_run_fail_on_mismatch(table, flag, code, capsys):
    argv = ["run", str(PAPER / f"{table}.toml"), *(["--fail-on-mismatch"] if flag else [])]
    assert main(argv) == code


def test_diagnose_fail_on_mismatch_and_user_error_codes(table8_csv, tmp_path, capsys):
    base = ["diagnose", "--data", str(table8_csv), "--model", str(MODEL)]
    assert main([*base, "--fail-on-mismatch"]) == 3
    assert main(base) == 0
    assert (
        main(["diagnose", "--data", str(tmp_path / "none.csv"), "--model", str(MODEL), "--fail-on-mismatch"])
        == 2
    )


def test_levels_without_a_baseline_are_not_applicable(table8_csv, tmp_path, capsys):
    out = tmp_path / "o.json"
    assert main(["diagnose", "--data", str(table8_csv), "--model", str(MODEL), "--json", str(out)]) == 0
    table = capsys.readouterr().out
    assert "+100%" not in table
    assert [line.split()[1:] for line in table.splitlines() if line.startswith("I^")] == [["n/a"] * 4] * 3
    doc = json.loads(out.read_text())
    assert all(c[k] is None for c in doc["channels"].values() for k in ("I_eta", "I_alpha", "I_beta"))


def test_ascii_fallback_spells_symbols_and_keeps_columns():
    raw = io.TextIOWrapper(io.BytesIO(), encoding="ascii")
    s = ascii_fallback(raw)
    assert s is not raw
    s.write("x    p11 R→yT     η    ±\n")
    s.flush()
    assert raw.buffer.getvalue().decode("ascii") == "x    p11 R->yT    eta  +-\n"
    utf8 = io.TextIOWrapper(io.BytesIO(), encoding="utf-8")
    assert ascii_fallback(utf8) is utf8


@pytest.mark.parametrize(
    "args", [["diagnose", "--model", str(MODEL)], ["diagnose", "--model", str(MODEL), "--fail-on-mismatch"]]
)
def test_pythonioencoding_ascii_never_crashes(table8_csv, args):
    env = {**os.environ, "PYTHONIOENCODING": "ascii"}
    p = subprocess.run(
        [sys.executable, "-m", "mpm_testbed", *args, "--data", str(table8_csv)], capture_output=True, env=env
    )
    assert p.returncode == (3 if "--fail-on-mismatch" in args else 0), p.stderr
    out = p.stdout.decode("ascii")
    assert "p12 S->yT" in out and "eta " in out and "+-" in out and "Traceback" not in p.stderr.decode()


def test_pythonioencoding_ascii_error_line(tmp_path):
    env = {**os.environ, "PYTHONIOENCODING": "ascii"}
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "mpm_testbed",
            "diagnose",
            "--data",
            str(tmp_path / "n→.csv"),
            "--model",
            str(MODEL),
        ],
        capture_output=True,
        env=env,
    )
    assert p.returncode == 2
    assert p.stderr.decode("ascii").strip().endswith("n->.csv: no such file")


def test_every_json_file_names_tool_and_schema_version(table8_csv, tmp_path, capsys):
    import mpm_testbed
    from mpm_testbed.scenarios.report.files import SCHEMA_VERSION

    out = tmp_path / "d.json"
    assert main(["diagnose", "--data", str(table8_csv), "--model", str(MODEL), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert list(doc)[:2] == ["tool_version", "schema_version"]
    assert doc["tool_version"] == mpm_testbed.__version__ and doc["schema_version"] == SCHEMA_VERSION == 1


def test_a_failure_that_is_not_a_user_mistake_exits_1(tmp_path):
    """An estimator plug-in that crashes is a failure (1), not a user mistake (2) nor a finding (3)."""
    (tmp_path / "boom_estimator.py").write_text(
        "def estimate(r, u, y, **kw):\n    raise RuntimeError('estimator crashed')\n"
    )
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    argv = ["run", str(PAPER / "table3.toml"), "--method", "boom_estimator:estimate", "--fail-on-mismatch"]
    p = subprocess.run([sys.executable, "-m", "mpm_testbed", *argv], capture_output=True, text=True, env=env)
    assert p.returncode == 1 and "estimator crashed" in p.stderr
