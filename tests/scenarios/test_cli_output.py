"""End to end: ``mpm`` past 9 channels, ``--format`` of every table, ``--json -`` on standard output alone."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest
from test_cli import mpm

from mpm_testbed import sim
from mpm_testbed.scenarios.cli import main

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
TALL = DATA / "tall_11x2.toml"  # 11 outputs, 2 inputs
WIDE = DATA / "wide_2x11.toml"  # 2 outputs, 11 inputs
WIDE_DITHER = DATA / "wide_2x11_dither.toml"  # the same with a dither on every input
TALL_DITHER = DATA / "tall_11x2_dither.toml"  # 11x2 with a dither on FIC102
INS = ["FIC101", "FIC102"]
OUTS = [f"TI{201 + i}" for i in range(11)]


def _json_only(stdout: str) -> dict:
    return json.loads(stdout)  # raises if anything but one JSON document is there


NOTICE = "mpm: measuring the noise floor: "


def _table_of(stderr: str) -> str:
    """Standard error without the line announcing a floor measured (a first run's progress note)."""
    return "".join(line for line in stderr.splitlines(keepends=True) if not line.startswith(NOTICE))


@pytest.fixture(scope="module")
def tall_json():
    # no floor cache: the second run of the same scenario would say "loaded from" where this says "computed"
    p = mpm("run", TALL, "--json", "-", "--no-floor-cache")
    assert p.returncode == 0, p.stderr
    return p


def test_an_11x2_run_names_and_labels_every_channel(tall_json):
    doc = _json_only(tall_json.stdout)
    names = [sim.channel_name(i, j) for i in range(11) for j in range(2)]
    assert list(doc["channels"]) == names
    assert names[-4:] == ["p10_1", "p10_2", "p11_1", "p11_2"]
    for name, c in doc["channels"].items():
        i, j = sim.parse_channel(name, (11, 2))
        assert (c["input"], c["output"]) == (INS[j], OUTS[i])
    assert set(doc["conclusions"]) <= set(names)
    # the table and the conclusions went to standard error, in the long form, after one line saying
    # that the floor is measured (the wait of a first run)
    notes = [line for line in tall_json.stderr.splitlines() if line.startswith(NOTICE)]
    assert notes == [f"{NOTICE}30 nominal records on worker processes; not kept (no floor cache) ..."]
    err = _table_of(tall_json.stderr).splitlines()
    assert err[0].startswith("tall_11x2  (method varx, seed 3, lags 12)")
    assert err[1].split()[:2] == ["channel", "input→output"]
    assert [line.split()[0] for line in err[2:24]] == names
    assert err[24].startswith("conclusions: ")
    assert max(len(line) for line in err) < 120


def test_text_past_four_channels_is_long_and_json_file_is_the_same(tmp_path, tall_json):
    out = tmp_path / "r.json"
    p = mpm("run", TALL, "--json", out, "--no-floor-cache")
    assert p.returncode == 0, p.stderr
    assert p.stdout == _table_of(tall_json.stderr)  # the same table, now on standard output
    a, b = json.loads(out.read_text()), _json_only(tall_json.stdout)
    assert {**a, "timings": None} == {**b, "timings": None}
    assert not (ROOT / "-").exists() and not (tmp_path / "-").exists()


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["long", "markdown", "csv", "json"])
def test_every_format_of_run_parses_back(fmt, tall_json):
    doc = _json_only(tall_json.stdout)
    p = mpm("run", TALL, "--format", fmt, "--no-floor-cache")  # as tall_json: its floor computed, not loaded
    assert p.returncode == 0, p.stderr
    if fmt == "long":
        assert p.stdout.splitlines()[2:24] == _table_of(tall_json.stderr).splitlines()[2:24]
    elif fmt == "markdown":
        rows = [line for line in p.stdout.splitlines() if line.startswith("| ")]
        assert len(rows) == 1 + 22  # header and a row per channel
        assert [r.split(" | ")[0].lstrip("| ") for r in rows[1:]] == list(doc["channels"])
    elif fmt == "csv":
        rows = list(csv.DictReader(io.StringIO(p.stdout)))
        assert [r["channel"] for r in rows] == list(doc["channels"])
        assert [float(r["eta"]) for r in rows] == [c["eta"] for c in doc["channels"].values()]
        assert _table_of(p.stderr).startswith("conclusions: ")  # the person's lines leave stdout to the CSV
    else:
        assert {**json.loads(p.stdout), "timings": None} == {**doc, "timings": None}
        assert _table_of(p.stderr).startswith("conclusions: ")


def test_a_2x11_scenario_without_dither_is_refused_in_one_line_not_a_traceback(tmp_path):
    p = mpm("run", WIDE)
    assert p.returncode == 2
    assert p.stderr.strip() == (
        "mpm: error: r: 2 setpoints cannot instrument 11 inputs; closed-loop identification needs at"
        " least as many independently moved setpoints as manipulated inputs"
    )
    csv_out = tmp_path / "w.csv"
    p = mpm("simulate", WIDE, "--out", csv_out)
    assert p.returncode == 0, p.stderr
    header = csv_out.read_text().splitlines()[0].split(",")
    assert header[:3] == ["time", "r_TI201", "r_TI202"] and header[-3:] == ["u_FIC111", "y_TI201", "y_TI202"]


def _run_in_process(path: Path, tmp_path: Path, capsys) -> dict:
    out = tmp_path / "r.json"
    rc = main(["run", str(path), "--json", str(out)])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert "Traceback" not in cap.err
    return json.loads(out.read_text())


def test_a_2x11_scenario_with_a_dither_runs_and_finds_its_changes(tmp_path, capsys):
    doc = _run_in_process(WIDE_DITHER, tmp_path, capsys)
    names = [sim.channel_name(i, j) for i in range(2) for j in range(11)]
    assert list(doc["channels"]) == names
    # the injected changes: p1_11 gain +50 %, FIC103->TI202 (p23) one sample more delay
    assert doc["channels"]["p1_11"]["gain"] == "increased" and doc["channels"]["p23"]["delay"] == "increased"
    assert doc["conclusions"] == {"p1_11": ["gain"], "p23": ["delay"]}


def test_an_11x2_scenario_with_a_dither_on_one_input_runs_and_finds_its_changes(tmp_path, capsys):
    doc = _run_in_process(TALL_DITHER, tmp_path, capsys)
    assert len(doc["channels"]) == 22
    # p11_1 gain +50 %, FIC102->TI210 (p10_2) one sample more delay
    assert doc["conclusions"] == {"p10_2": ["delay"], "p11_1": ["gain"]}


def test_2x11_mismatch_keys_by_name_and_by_tag():
    from mpm_testbed.scenarios import load_scenario

    scn = load_scenario(WIDE)
    assert scn.mismatch["gain"][0, 10] == 0.5  # p1_11
    assert scn.delay_shift[1, 2] == 1  # "FIC103->TI202"
    assert scn.mismatch["gain"].sum() == 0.5 and scn.delay_shift.sum() == 1


@pytest.mark.parametrize(
    ("key", "message"),
    [
        (
            "p111",
            r"unknown key 'p111': ambiguous, an index >= 10 needs the underscore \(did you mean p1_11\?\)",
        ),
        ("p3_1", r"unknown key 'p3_1': write it p31"),
        (
            "p3_11",
            r"unknown key 'p3_11': output 3 is out of range; this 2x11 model's channels are"
            r" p\{output\}\{input\} with output 1\.\.2, input 1\.\.11",
        ),
        ('"FIC112->TI201"', r"input 'FIC112' is not one of \['FIC101'"),
    ],
    ids=["p111", "underscore-not-needed", "out-of-range", "unknown-tag"],
)
def test_a_bad_channel_key_is_one_line_naming_the_key_and_the_range(tmp_path, key, message):
    bad = tmp_path / "bad.toml"
    bad.write_text(f'extends = "{WIDE.as_posix()}"\n[mismatch]\n{key} = {{ gain = 0.1 }}\n')
    p = mpm("run", bad)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    err = p.stderr.strip().splitlines()
    assert len(err) == 1, p.stderr
    assert __import__("re").search(message, err[0]), err[0]
    assert "[mismatch]" in err[0]


@pytest.mark.slow
def test_diagnose_json_to_stdout_and_csv(tmp_path):
    data = tmp_path / "today.csv"
    assert mpm("simulate", DATA / "mc_small.toml", "--out", data).returncode == 0
    model = ROOT / "scenarios" / "wood_berry_model.toml"
    p = mpm("diagnose", "--data", data, "--model", model, "--method", "varx", "--json", "-")
    assert p.returncode == 0, p.stderr
    doc = _json_only(p.stdout)
    assert list(doc["channels"]) == ["p11", "p12", "p21", "p22"] and "refit" in doc
    assert "conclusions: " in p.stderr and "p11 R→yT" in p.stderr
    p = mpm("diagnose", "--data", data, "--model", model, "--method", "varx", "--format", "csv")
    assert p.returncode == 0, p.stderr
    rows = list(csv.DictReader(io.StringIO(p.stdout)))
    assert [(r["channel"], r["input"], r["output"]) for r in rows] == [
        (n, c["input"], c["output"]) for n, c in doc["channels"].items()
    ]


@pytest.mark.slow
def test_montecarlo_formats_and_json_to_stdout(tmp_path):
    args = ["montecarlo", DATA / "mc_small.toml", "--runs", "2", "--workers", "0", "--no-progress"]
    p = mpm(*args, "--out", tmp_path / "a", "--json", "-")
    assert p.returncode == 0, p.stderr
    doc = _json_only(p.stdout)
    rates = doc["studies"]["mc_small"]["rates"]
    assert rates["runs"] == 2 and list(rates["channels"]) == ["p11", "p12", "p21", "p22"]
    assert json.loads((tmp_path / "a" / "summary.json").read_text()) == doc
    assert "mc_small (varx): " in p.stderr
    # the same records again, resumed: every other format from them
    p = mpm(*args, "--out", tmp_path / "a", "--resume", "--format", "csv")
    rows = list(csv.DictReader(io.StringIO(p.stdout)))
    assert len(rows) == 4 * 4 and {r["verdict"] for r in rows} == {
        "mismatch",
        "delay",
        "time_constant",
        "gain",
    }
    cell = rates["channels"]["p12"]["delay"]
    got = next(r for r in rows if r["channel"] == "p12" and r["verdict"] == "delay")
    assert (int(got["count"]), int(got["n"]), got["kind"]) == (cell["count"], cell["n"], cell["kind"])
    p = mpm(*args, "--out", tmp_path / "a", "--resume", "--format", "markdown")
    table = [line for line in p.stdout.splitlines() if line.startswith("| ")]
    assert len(table) == 1 + 4
    p = mpm(*args, "--out", tmp_path / "a", "--resume", "--format", "long")
    lines = p.stdout.strip().splitlines()
    assert lines[1].split() == ["channel", "mismatch", "delay", "time", "constant", "gain"]
    assert [line.split()[0] for line in lines[2:6]] == ["p11", "p12", "p21", "p22"]
