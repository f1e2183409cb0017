"""Every malformed input in tests/data/bad/ ends in exit code 2, one stderr line naming the problem,
no traceback and no output file left behind (issue 7, hardening).

Most files run in-process through ``scenarios.cli.main`` (fast); a handful through a real
``python -m mpm_testbed`` subprocess, to prove no traceback reaches the user.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mpm_testbed.scenarios.cli import main

ROOT = Path(__file__).resolve().parents[2]
BAD = Path(__file__).parents[1] / "data" / "bad"
EXPECTED = tomllib.loads((BAD / "expected.toml").read_text())
MODEL = ROOT / "scenarios" / "wood_berry_model.toml"
SMALL = Path(__file__).parents[1] / "data" / "mc_small.toml"
CASES = [(group, name, rx) for group, table in EXPECTED.items() for name, rx in table.items()]
FILE_CASES = [c for c in CASES if c[0] != "command"]
COMMAND_CASES = [c for c in CASES if c[0] == "command"]


def zeros(r, u, y, *, lags=80, **options):
    """An estimator plug-in (``--method test_bad_inputs:zeros``) that identifies nothing."""
    from mpm_testbed.identify import MarkovEstimate

    h = np.zeros((lags, y.shape[1], u.shape[1]))
    return MarkovEstimate(h=h, stderr=None, method="zeros", settings={}, n_samples=len(y), elapsed=0.0)


def fails(r, u, y, *, lags=80, **options):
    """An estimator plug-in (``--method test_bad_inputs:fails``) that always raises."""
    raise RuntimeError("this estimator always fails")


def test_corpus_is_complete():
    files = {p.name for p in BAD.iterdir() if p.name != "expected.toml"}
    listed = {name for _, name, _ in CASES}
    assert files == listed
    assert len(listed) >= 40
    assert {g for g, _, _ in CASES} == {"scenario", "model", "csv", "command"}


@pytest.fixture(scope="module")
def good_csv(tmp_path_factory) -> Path:
    """400 rows with the columns `mpm simulate` writes and active setpoints (passes every data check)."""
    rng = np.random.default_rng(0)
    k = np.arange(400)
    r = np.column_stack([(k // 10) % 3 - 1.0, (k // 13) % 2 * 1.0])
    data = np.column_stack([k.astype(float), r, rng.standard_normal((400, 4))])
    path = tmp_path_factory.mktemp("good") / "record.csv"
    header = "time,r_yT,r_yB,u_R,u_S,y_yT,y_yB\n"
    path.write_text(header + "\n".join(",".join(repr(float(v)) for v in row) for row in data) + "\n")
    return path


def _argv(group: str, name: str, out: Path, good_csv: Path) -> list[str]:
    f = str(BAD / name)
    if group == "scenario":
        return ["simulate", f, "--out", str(out / "record.csv")]
    if group == "model":
        return ["diagnose", "--data", str(good_csv), "--model", f, "--json", str(out / "d.json")]
    return ["diagnose", "--data", f, "--model", str(MODEL), "--json", str(out / "d.json")]


@pytest.mark.parametrize(("group", "name", "rx"), FILE_CASES, ids=[n for _, n, _ in FILE_CASES])
def test_bad_input_in_process(group, name, rx, tmp_path, good_csv, capsys):
    out = tmp_path / "out"
    rc = main(_argv(group, name, out, good_csv))
    cap = capsys.readouterr()
    assert rc == 2, cap.err
    err = [line for line in cap.err.splitlines() if not line.startswith("mpm: warning: ")]
    assert len(err) == 1 and err[0].startswith("mpm: error: "), cap.err
    assert re.search(rx, err[0]), err[0]
    assert not out.exists() or not any(out.iterdir())  # no partial file, no temporary left


def _setup_command(name: str, tmp: Path) -> tuple[list[str], dict[Path, bytes], bool]:
    """The argv of a [command] case and the files it starts with (created under ``tmp``)."""
    from mpm_testbed.scenarios.montecarlo.study import study_header

    case = tomllib.loads((BAD / name).read_text())
    subst = {"{SMALL}": str(SMALL), "{OUT}": str(tmp / "out"), "{TMP}": str(tmp)}
    header = json.dumps({"header": study_header(SMALL)})
    made = {}
    for rel, text in case.get("files", {}).items():
        f = tmp / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text.replace("{HEADER}", header))
        made[f] = f.read_bytes()
    argv = [a for arg in case["argv"] for a in [_subst(arg, subst)]]
    return argv, made, case.get("keeps_records", False)


def _subst(arg: str, subst: dict[str, str]) -> str:
    for k, v in subst.items():
        arg = arg.replace(k, v)
    return arg


@pytest.mark.parametrize(("group", "name", "rx"), COMMAND_CASES, ids=[n for _, n, _ in COMMAND_CASES])
def test_bad_command_in_process(group, name, rx, tmp_path, capsys):
    argv, made, keeps_records = _setup_command(name, tmp_path)
    rc = main(argv)
    cap = capsys.readouterr()
    assert rc == 2, cap.err + cap.out
    err = [line for line in cap.err.splitlines() if not line.startswith("mpm: warning: ")]
    assert len(err) == 1 and err[0].startswith("mpm: error: "), cap.err
    assert re.search(rx, err[0]), err[0]
    assert cap.out == "", cap.out  # nothing printed before the error
    left = {p for p in tmp_path.rglob("*") if p.is_file()}
    if keeps_records:  # the finished (failed) runs stay, so the study can be resumed
        left = {p for p in left if "records" not in p.parts}
    assert left == set(made), sorted(map(str, left - set(made)))
    assert all(p.read_bytes() == b for p, b in made.items())  # a refused resume leaves the file as it was


@pytest.mark.parametrize(
    ("group", "name"),
    [
        ("scenario", "s02_binary_junk.toml"),
        ("scenario", "s08_negative_time_constant.toml"),
        ("model", "m06_fractional_delay.toml"),
        ("csv", "c02_binary_junk.csv"),
        ("csv", "c05_non_numeric.csv"),
    ],
)
def test_bad_input_subprocess_has_no_traceback(group, name, tmp_path, good_csv):
    out = tmp_path / "out"
    p = subprocess.run(
        [sys.executable, "-m", "mpm_testbed", *_argv(group, name, out, good_csv)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr
    lines = [x for x in p.stderr.splitlines() if not x.startswith("mpm: warning: ")]
    assert len(lines) == 1 and re.search(EXPECTED[group][name], lines[0]), p.stderr
    assert p.stdout == ""
    assert not out.exists()


def test_bad_flag_is_a_usage_error(good_csv, capsys):
    assert main(["diagnose", "--data", str(good_csv)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("mpm: error: ") and "--model" in err and len(err.splitlines()) == 1
