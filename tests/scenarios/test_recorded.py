"""Recorded data for ``mpm diagnose``: CSV reading, validation, segment selection, model file, end to end."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from mpm_testbed import RecordWarning
from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.recorded import informative_segments, load_recording, read_table
from mpm_testbed.scenarios.recorded.model_file import ColumnMap, load_model_file, model_file_from_dict


def warned(*args, **kw):
    """``load_recording`` of a record that is used only in part: it must say so as a RecordWarning."""
    with pytest.warns(RecordWarning):
        return load_recording(*args, **kw)


ROOT = Path(__file__).resolve().parents[2]
MODEL_TOML = ROOT / "scenarios" / "wood_berry_model.toml"
HEADER = ["time", "r_yT", "r_yB", "u_R", "u_S", "y_yT", "y_yB"]
WB_MODEL = {
    "sample_time": 1.0,
    "inputs": ["R", "S"],
    "outputs": ["yT", "yB"],
    "gain": [[12.8, -18.9], [6.6, -19.4]],
    "time_constant": [[16.7, 21.0], [10.9, 14.4]],
    "delay": [[1.0, 3.0], [7.0, 3.0]],
}


def model_file(**tables):
    doc = {"model": WB_MODEL, "identification": {"lags": 20}, **tables}
    return model_file_from_dict(doc, source="m.toml")


def record(n=400, *, dwell=15, seed=0, quiet=(), ts=1.0):
    """A numeric record with steps every ``dwell`` samples (except in the ``quiet`` row ranges)."""
    rng = np.random.default_rng(seed)
    steps = np.repeat(rng.uniform(-1, 1, (n // dwell + 1, 2)), dwell, axis=0)[:n]
    for a, b in quiet:
        steps[a:b] = steps[a]
    u = rng.standard_normal((n, 2))
    y = rng.standard_normal((n, 2))
    return np.column_stack([ts * np.arange(n), steps, u, y])


def write(path: Path, data: np.ndarray, header=HEADER, cells=None) -> Path:
    rows = [[repr(float(v)) for v in row] for row in data]
    for (k, c), text in (cells or {}).items():
        rows[k][c] = text
    path.write_text(",".join(header) + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    return path


def test_default_columns_are_what_mpm_simulate_writes():
    mf = model_file()
    assert mf.columns == ColumnMap(
        setpoints=("r_yT", "r_yB"), inputs=("u_R", "u_S"), outputs=("y_yT", "y_yB"), measured=(), time="time"
    )
    shipped = load_model_file(MODEL_TOML)
    assert shipped.columns == mf.columns and shipped.lags == 80
    np.testing.assert_array_equal(shipped.model.gain, WB_MODEL["gain"])


def test_read_table_rows_are_numbered_like_a_spreadsheet(tmp_path):
    data = record(30)
    tab = read_table(write(tmp_path / "a.csv", data, cells={(4, 5): "", (6, 6): "NaN"}))
    assert tab.columns == tuple(HEADER)
    assert tab.row_numbers[0] == 2 and tab.row_numbers[-1] == 31
    assert np.isnan(tab.values[4, 5]) and np.isnan(tab.values[6, 6])
    np.testing.assert_array_equal(tab.values[:4], data[:4])


def test_recording_uses_all_rows_of_an_active_record(tmp_path):
    data = record(400)
    rec = load_recording(write(tmp_path / "a.csv", data), model_file())
    assert rec.rows == (2, 401) and rec.n_samples == 400 and rec.n_rows == 400
    np.testing.assert_array_equal(rec.r, data[:, 1:3])
    np.testing.assert_array_equal(rec.u, data[:, 3:5])
    np.testing.assert_array_equal(rec.y, data[:, 5:7])
    assert rec.measured is None and rec.warnings == ()


def test_quiet_lead_in_is_trimmed_to_lags_before_the_first_change(tmp_path):
    data = record(600, quiet=[(0, 200)])
    rec = warned(write(tmp_path / "a.csv", data), model_file())
    first_change = int(np.flatnonzero(np.any(np.diff(data[:, 1:3], axis=0) != 0, axis=1))[0]) + 1
    assert first_change >= 200
    assert rec.rows == (first_change - 20 + 2, 601)
    assert any("not used" in w for w in rec.warnings)


def test_max_quiet_splits_and_the_most_active_segment_wins(tmp_path):
    data = record(1000, dwell=10, quiet=[(300, 600)])
    mf = model_file(data={"max_quiet": 100})
    rec = warned(write(tmp_path / "a.csv", data), mf)
    assert len(rec.segments) == 2
    first, second = rec.segments
    assert first[0] == 2 and first[1] < 300 + 2 + 20 and second[0] > 600 - 20
    assert rec.rows == (second[0], second[1])  # 400 active rows beat 300
    assert second[2] > first[2]


def test_informative_segments_splits_at_invalid_rows():
    r = np.repeat(np.arange(20.0), 10)[:, None]
    valid = np.ones(200, dtype=bool)
    valid[95:105] = False
    segs = informative_segments(r, valid, lags=5)
    assert [(s, e) for s, e, _ in segs] == [(5, 95), (105, 195)]  # lags=5 around the changes
    assert [int(c[0]) for _, _, c in segs] == [9, 9]


def test_nan_gap_split_uses_the_larger_part_and_warns(tmp_path):
    data = record(600)
    data[100:103, 5] = np.nan
    rec = warned(write(tmp_path / "a.csv", data), model_file())
    assert rec.rows == (105, 601)
    assert any("column 'y_yT': NaN or empty in rows 102-104" in w for w in rec.warnings)


def test_nan_gap_refused(tmp_path):
    data = record(600)
    data[100:103, 5] = np.nan
    with pytest.raises(ScenarioError, match=r"column 'y_yT': NaN or empty in rows 102-104; fill the gaps"):
        load_recording(write(tmp_path / "a.csv", data), model_file(data={"nan": "refuse"}))


def test_no_time_column_is_a_warning(tmp_path):
    data = record(400)[:, 1:]
    rec = warned(write(tmp_path / "a.csv", data, header=HEADER[1:]), model_file())
    assert rec.warnings == (f"{tmp_path / 'a.csv'}: no time column 'time'; sample time not checked",)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d[:, [0, 1, 2, 3, 4, 5]], r"missing column 'y_yB'; the file has time, r_yT"),
        (
            lambda d: np.vstack([d[:50], d[51:]]),
            r"column 'time': sample time not constant: step 2 at rows 51-52",
        ),
        (lambda d: d * np.r_[2.0, np.ones(6)], r"column 'time': sample time 2 \(rows 2-401\) does not match"),
        (lambda d: np.column_stack([d[:, :3], np.zeros(400), d[:, 4:]]), r"column 'u_R' is constant \(0\)"),
        (
            lambda d: d[:40],
            r"too few samples: the longest informative segment \(rows 2-41\) has 40, lags = 20",
        ),
        (
            lambda d: np.column_stack([d[:, :2], np.repeat([0.0, 1.0], 200), d[:, 3:]]),
            r"insufficient excitation: column 'r_yB' changes 1 times in rows 2-401; at least 5 needed",
        ),
        (
            lambda d: np.where(np.arange(400)[:, None] == 7, 1e300, d),
            r"column 'time': value 1e\+300 in row 9",
        ),
    ],
    ids=["missing", "time-step", "ts-mismatch", "constant", "too-few", "excitation", "huge"],
)
def test_validation_errors_name_column_and_rows(tmp_path, edit, match):
    data = edit(record(400))
    header = HEADER[: data.shape[1]]
    with pytest.raises(ScenarioError, match=match):
        load_recording(write(tmp_path / "a.csv", data, header=header), model_file())


def test_non_numeric_cell_names_column_and_rows(tmp_path):
    path = write(tmp_path / "a.csv", record(50), cells={(3, 4): "abc", (8, 4): "x"})
    with pytest.raises(ScenarioError, match=r"column 'u_S': non-numeric value 'abc' in rows 5, 10"):
        read_table(path)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (b"", r"empty file; expected a header row and data rows"),
        (b"time,r_yT\n", r"no data rows after the header"),
        (b"a,b\n1,2,3\n", r"row 2 has 3 fields, the header has 2"),
        (b"a,a\n1,2\n", r"row 1: column 'a' appears more than once"),
        (b"a,\n1,2\n", r"row 1: empty column name"),
        (b"\x00\x01\x02", r"binary data \(NUL bytes\)"),
        (b"\xff\xfe\xfa", r"not a UTF-8 text file"),
    ],
    ids=["empty", "header-only", "ragged", "duplicate", "unnamed", "binary", "latin1"],
)
def test_malformed_csv(tmp_path, text, match):
    (tmp_path / "a.csv").write_bytes(text)
    with pytest.raises(ScenarioError, match=match):
        read_table(tmp_path / "a.csv")


def test_parquet_without_pyarrow_says_so(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import now raises ImportError, installed or not
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    (tmp_path / "a.parquet").write_bytes(b"PAR1")
    with pytest.raises(ScenarioError, match=r"reading Parquet needs pyarrow, which is not installed"):
        read_table(tmp_path / "a.parquet")


@pytest.mark.parametrize(
    ("tables", "match"),
    [
        ({"columns": {"inputs": ["u_R"]}}, r"\[columns\] inputs: expected 2 column names"),
        ({"columns": {"outputs": "y"}}, r"\[columns\] outputs: expected a list of column names"),
        ({"columns": {"inputs": ["a", "a"]}}, r"column 'a' is used twice \(inputs and inputs\)"),
        ({"columns": {"setpoints": []}}, r"\[columns\] setpoints: give at least one setpoint column"),
        ({"columns": {"colour": "x"}}, r"\[columns\]: unknown key 'colour'"),
        ({"limits": {"u_min": [1, 2], "u_max": 0}}, r"\[limits\] need u_min <= u_max per input"),
        ({"limits": {"u_min": "low"}}, r"\[limits\] u_min: expected a number or 2 numbers"),
        ({"data": {"nan": "drop"}}, r"\[data\] nan = 'drop'; use 'split' or 'refuse'"),
        (
            {"diagnosis": {"thresholds": {"critical_values": {"p11": 3.0}}}},
            r"critical_values: they test against a measured noise floor, which a recorded-data",
        ),
        ({"data": {"max_quiet": 10}}, r"\[data\] max_quiet = 10 is shorter than 2 \* lags = 40"),
        (
            {"data": {"min_setpoint_changes": 0}},
            r"\[data\] min_setpoint_changes = 0; give a whole number >= 1",
        ),
        (
            {"data": {"max_quiet": True}},
            r"\[data\] max_quiet = true; give a whole number, not true/false$",
        ),
        ({"diagnosis": {"baseline": "nominal"}}, r"\[diagnosis\]: unknown key 'baseline'"),
        (
            {"diagnosis": {"tolerance": {"gain": 2}}},
            r"\[diagnosis\] tolerance gain = 2; give a finite number > 0 and < 1",
        ),
        ({"identification": {"lags": 1}}, r"\[identification\] lags = 1; give a whole number from 2"),
        ({"identification": {"method": "magic"}}, r"\[identification\] method: unknown method 'magic'"),
        ({"model": {**WB_MODEL, "delay": [[1.5, 3], [7, 3]]}}, r"delay of p11 = 1.5 is not a whole number"),
        ({"mpc": {}}, r"m.toml: unknown key 'mpc'"),
    ],
    ids=[
        "inputs-count",
        "outputs-str",
        "dup-column",
        "no-setpoints",
        "unknown-column-key",
        "limits-order",
        "limits-type",
        "nan-policy",
        "critical-values",
        "max-quiet",
        "min-changes",
        "quiet-bool",
        "baseline-key",
        "tolerance",
        "lags",
        "method",
        "fractional-delay",
        "unknown-table",
    ],
)
def test_model_file_errors(tables, match):
    with pytest.raises(ScenarioError, match=match):
        model_file(**tables)


def test_measured_columns_are_read_and_passed(tmp_path):
    data = record(400)
    d = np.random.default_rng(5).standard_normal((400, 1))
    path = write(tmp_path / "a.csv", np.column_stack([data, d]), header=[*HEADER, "F"])
    rec = load_recording(path, model_file(columns={"measured": ["F"]}))
    np.testing.assert_array_equal(rec.measured, d)


# ----------------------------------------------------------------- end to end


@pytest.fixture(scope="module")
def records(tmp_path_factory):
    d = tmp_path_factory.mktemp("rec")
    assert main(["simulate", str(ROOT / "scenarios/paper/table4.toml"), "--out", str(d / "t4.csv")]) == 0
    assert main(["simulate", str(ROOT / "scenarios/wood_berry.toml"), "--out", str(d / "nominal.csv")]) == 0
    return d


def test_simulate_then_diagnose_finds_the_p12_delay(records, capsys, tmp_path):
    out = tmp_path / "d.json"
    rc = main(["diagnose", "--data", str(records / "t4.csv"), "--model", str(MODEL_TOML), "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc["channels"]["p12"]["delay"] == "increased" and doc["channels"]["p12"]["sigma"] == 1
    assert doc["baseline"] == "model" and doc["data"]["rows"] == [2, 3001] and doc["samples"] == 3000
    assert doc["refit"]["p12"]["delay_change"] == 1 and doc["refit"]["p12"]["reference"] == "model"
    assert all(doc["refit"][c]["delay_change"] == 0 for c in ("p11", "p21", "p22"))
    assert "p12 (S→yT): delay +1 sample" in text and doc["summary"]["p12"].startswith("p12 (S→yT): delay +1")


def test_diagnose_with_a_baseline_record(records, capsys, tmp_path):
    out = tmp_path / "d.json"
    args = [
        "diagnose",
        "--data",
        str(records / "t4.csv"),
        "--model",
        str(MODEL_TOML),
        "--plot",
        str(tmp_path),
    ]
    rc = main([*args, "--baseline", str(records / "nominal.csv"), "--method", "varx", "--json", str(out)])
    text = capsys.readouterr().out
    assert (tmp_path / "markov.png").read_bytes()[:4] == b"\x89PNG"
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc["baseline"] == "record" and doc["method"] == "varx"
    assert doc["conclusions"] == {"p12": ["delay"]}
    ref = doc["refit"]["p12"]
    assert ref["reference"] == "baseline record" and ref["delay_change"] == 1
    # only the delay changed: the refit's gain and time-constant changes are small
    for c in doc["refit"].values():
        assert abs(c["gain_change"]) < 0.06 and abs(c["time_constant_change"]) < 0.06
    assert list(doc["summary"]) == ["p12"]
    assert "refit vs baseline record" in text and "conclusions: p12: delay" in text


def test_saturated_inputs_are_a_warning(records, capsys, tmp_path):
    model = tmp_path / "m.toml"
    model.write_text(f'extends = "{MODEL_TOML}"\n[limits]\nu_min = -0.2\nu_max = 0.2\n')
    rc = main(["diagnose", "--data", str(records / "t4.csv"), "--model", str(model), "--method", "varx"])
    err = capsys.readouterr().err
    assert rc == 0
    assert re.search(r"^mpm: warning: inputs at a bound in \d+\.\d % of samples", err, re.M), err
