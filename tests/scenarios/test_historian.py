"""Historian exports for ``mpm diagnose``: timestamps, text tags, status words, separators, resampling,
Parquet and pandas, and the all-empty rows and look-alike numbers that must not pass as data."""

from __future__ import annotations

import csv
import json
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest

from mpm_testbed import RecordWarning
from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.recorded import load_recording, read_table
from mpm_testbed.scenarios.recorded.model_file import model_file_from_dict
from mpm_testbed.scenarios.recorded.recording import resample_zoh
from mpm_testbed.scenarios.recorded.table import TableFormat


def warned(*args, **kw):
    """``load_recording`` of a record that is used only in part: it must say so as a RecordWarning."""
    with pytest.warns(RecordWarning):
        return load_recording(*args, **kw)


ROOT = Path(__file__).resolve().parents[2]
SIGNALS = ["r_yT", "r_yB", "u_R", "u_S", "y_yT", "y_yB"]
WB_MODEL = {
    "sample_time": 1.0,
    "inputs": ["R", "S"],
    "outputs": ["yT", "yB"],
    "gain": [[12.8, -18.9], [6.6, -19.4]],
    "time_constant": [[16.7, 21.0], [10.9, 14.4]],
    "delay": [[1.0, 3.0], [7.0, 3.0]],
}
T0 = datetime(2024, 5, 1, 8, 0, tzinfo=timezone(timedelta(hours=2)))


def model_file(data=None, columns=None, lags=20):
    doc = {"model": WB_MODEL, "identification": {"lags": lags}, "data": data or {}, "columns": columns or {}}
    return model_file_from_dict(doc, source="m.toml")


def signals(n=400, seed=0, dwell=15):
    rng = np.random.default_rng(seed)
    steps = np.repeat(rng.uniform(-1, 1, (n // dwell + 1, 2)), dwell, axis=0)[:n]
    return np.column_stack([steps, rng.standard_normal((n, 4))])


def historian_csv(path, data, times, *, cells=None, delimiter=",", decimal=".", tag="FIC-101"):
    """A historian-style export: ISO timestamps, a text tag column, then the signals."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh, delimiter=delimiter)
        w.writerow(["Timestamp", "Tag", *SIGNALS])
        for k, row in enumerate(data):
            vals = [repr(float(v)).replace(".", decimal) for v in row]
            for (kk, c), text in (cells or {}).items():
                if kk == k:
                    vals[c] = text
            w.writerow([times[k] if isinstance(times[k], str) else times[k].isoformat(), tag, *vals])
    return path


def minutes(n, start=T0):
    return [start + timedelta(minutes=k) for k in range(n)]


HIST = {"time": "Timestamp"}


# ---- strict numbers, gaps ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "cell", ["1_0", "١٢", "１２", "0x10", "1,5"], ids=["underscore", "arabic", "fullwidth", "hex", "comma"]
)
def test_look_alike_numbers_are_refused(tmp_path, cell):
    path = tmp_path / "a.csv"
    path.write_text(f'a,b\n1,2\n3,"{cell}"\n')
    with pytest.raises(ScenarioError, match=r"column 'b': non-numeric value .* in row 3"):
        read_table(path)


def test_float_accepts_what_the_reader_refuses():
    # the reason for the strict pattern: Python's float() takes these
    assert float("1_0") == 10.0 and float("١٢") == 12.0
    with pytest.raises(ValueError):
        TableFormat().parse("1_0")
    with pytest.raises(ValueError):
        TableFormat().parse("١٢")


def test_all_empty_row_without_time_column_is_a_gap(tmp_path):
    data = signals(600)
    path = tmp_path / "a.csv"
    lines = [",".join(SIGNALS)] + [",".join(repr(float(v)) for v in row) for row in data]
    lines[301] = ",,,,,"  # spreadsheet row 302
    path.write_text("\n".join(lines) + "\n")
    tab = read_table(path)
    assert tab.values.shape == (600, 6) and np.isnan(tab.values[300]).all()
    assert tab.row_numbers[300] == 302
    rec = warned(path, model_file(columns={"time": ""}))
    assert rec.rows[1] < 302 or rec.rows[0] > 302  # never joined across the missing sample
    assert any("NaN or empty in row 302;" in w for w in rec.warnings)


def test_blank_line_inside_is_a_gap_but_trailing_blank_lines_are_not_rows(tmp_path):
    path = tmp_path / "a.csv"
    path.write_text("a,b\n1,2\n\n3,4\n\n\n")
    tab = read_table(path)
    assert tab.row_numbers.tolist() == [2, 3, 4]
    assert np.isnan(tab.values[1]).all()


# ---- columns the model file does not map ------------------------------------------------------


def test_unmapped_text_and_timestamp_columns_are_not_parsed(tmp_path):
    path = historian_csv(tmp_path / "a.csv", signals(400), minutes(400))
    rec = load_recording(path, model_file({"time_unit": "min"}, HIST))
    assert rec.rows == (2, 401) and rec.warnings == ()
    with pytest.raises(ScenarioError, match=r"column 'Tag': non-numeric value 'FIC-101' in rows 2-401"):
        read_table(path, ["Tag"])


def test_status_words_are_gaps_and_user_words_add_to_them(tmp_path):
    cells = {(100, 4): "Bad Input", (101, 4): " i/o timeout ", (102, 2): "Shutdown", (300, 5): "Frozen"}
    path = historian_csv(tmp_path / "a.csv", signals(600), minutes(600), cells=cells)
    with pytest.raises(ScenarioError, match=r"column 'y_yB': non-numeric value 'Frozen' in row 302"):
        load_recording(path, model_file({"time_unit": "min"}, HIST))
    rec = warned(path, model_file({"time_unit": "min", "missing": ["Frozen"]}, HIST))
    assert any("column 'u_R': NaN or empty in row 104" in w for w in rec.warnings)
    assert rec.rows == (304, 601) or rec.rows[0] > 104


def test_semicolon_and_decimal_comma(tmp_path):
    data = signals(400)
    path = historian_csv(tmp_path / "a.csv", data, minutes(400), delimiter=";", decimal=",")
    rec = load_recording(path, model_file({"time_unit": "min", "delimiter": ";", "decimal": ","}, HIST))
    np.testing.assert_array_equal(rec.y, data[:, 4:])
    bad = historian_csv(
        tmp_path / "b.csv", data, minutes(400), delimiter=";", decimal=",", cells={(5, 0): "1.5"}
    )
    with pytest.raises(ScenarioError, match=r"column 'r_yT': non-numeric value '1.5' in row 7"):
        load_recording(bad, model_file({"time_unit": "min", "delimiter": ";", "decimal": ","}, HIST))


@pytest.mark.parametrize(
    ("data", "match"),
    [
        ({"delimiter": ";;"}, r"\[data\] delimiter = ';;'; give one character"),
        ({"decimal": ";"}, r"\[data\] decimal = ';'; use '.' or ','"),
        ({"decimal": ","}, r"\[data\] decimal = ',' is also the delimiter"),
        ({"missing": "Bad"}, r"\[data\] missing = 'Bad'; give a list of strings"),
        ({"time_unit": "fortnight"}, r"\[data\] time_unit = 'fortnight'; use one of s, min, h, d"),
        ({"resample": "linear"}, r"\[data\] resample = 'linear'; use 'none' or 'zoh'"),
        ({"max_gap": 0}, r"\[data\] max_gap = 0; give a whole number >= 1"),
    ],
    ids=["delimiter", "decimal", "decimal-is-delimiter", "missing", "time-unit", "resample", "max-gap"],
)
def test_data_options_are_checked(data, match):
    with pytest.raises(ScenarioError, match=match):
        model_file(data)


# ---- timestamps -------------------------------------------------------------------------------


def test_timestamps_need_a_time_unit(tmp_path):
    path = historian_csv(tmp_path / "a.csv", signals(400), minutes(400))
    with pytest.raises(ScenarioError, match=r"column 'Timestamp' holds timestamps; set \[data\] time_unit"):
        load_recording(path, model_file(columns=HIST))


def test_timestamps_across_a_dst_change_with_offsets_are_regular(tmp_path):
    # 2024-10-27 03:00 CEST = 02:00 CET: local clock repeats an hour, the offsets keep time regular
    start = datetime(2024, 10, 27, 2, 0, tzinfo=timezone(timedelta(hours=2)))
    times = [
        (start + timedelta(minutes=k)).astimezone(timezone(timedelta(hours=2 if k < 60 else 1)))
        for k in range(400)
    ]
    assert times[60].hour == times[0].hour  # the wall clock repeats 02:00
    path = historian_csv(tmp_path / "a.csv", signals(400), times)
    rec = load_recording(path, model_file({"time_unit": "min"}, HIST))
    assert rec.rows == (2, 401)


def test_mixed_time_zones_are_refused(tmp_path):
    times = minutes(400)
    times = [t.isoformat() for t in times]
    times[9] = times[9][:-6]
    path = historian_csv(tmp_path / "a.csv", signals(400), times)
    with pytest.raises(
        ScenarioError, match=r"column 'Timestamp': row 11: timestamp .* mixes timestamps with"
    ):
        load_recording(path, model_file({"time_unit": "min"}, HIST))


def test_epoch_seconds_at_a_tenth_of_a_second_are_a_constant_step(tmp_path):
    n = 400
    t = 1.7e9 + 0.1 * np.arange(n)
    data = signals(n)
    path = tmp_path / "a.csv"
    path.write_text(
        "time,"
        + ",".join(SIGNALS)
        + "\n"
        + "\n".join(f"{t[k]:.1f}," + ",".join(repr(float(v)) for v in data[k]) for k in range(n))
        + "\n"
    )
    # the Wood-Berry model on a 0.1 s clock: every time scaled by 0.1 (the same channels in samples)
    scaled = {k: (np.array(WB_MODEL[k]) * 0.1).tolist() for k in ("time_constant", "delay")}
    model = {**WB_MODEL, **scaled, "sample_time": 0.1}
    mf = model_file_from_dict({"model": model, "identification": {"lags": 40}}, source="m.toml")
    diffs = np.diff(np.array([float(f"{x:.1f}") for x in t]))
    assert np.ptp(diffs) > 1e-6 * 0.1  # the float rounding the old check tripped on
    rec = load_recording(path, mf)
    assert rec.rows == (2, n + 1)


# ---- resampling -------------------------------------------------------------------------------


def test_resample_zoh_holds_missing_scans_and_absorbs_jitter():
    t = np.array([0.0, 1.1, 1.9, 3.05, 6.0, 7.0])  # jitter, and samples 4 and 5 missing
    data = np.arange(6.0)[:, None]
    rows = np.arange(2, 8)
    d, r, g, warn = resample_zoh(data, rows, t, 1.0, max_gap=5)
    np.testing.assert_array_equal(g, np.arange(8.0))
    np.testing.assert_array_equal(d[:, 0], [0, 1, 2, 3, 3, 3, 4, 5])
    np.testing.assert_array_equal(r, [2, 3, 4, 5, 5, 5, 6, 7])
    assert warn == [
        "time: resampled to sample_time = 1 by zero-order hold: 2 of 8 samples filled by holding row 5"
    ]


def test_resample_refuses_a_gap_longer_than_max_gap_naming_the_rows():
    t = np.r_[np.arange(10.0), 16.5 + np.arange(5)]
    with pytest.raises(
        ScenarioError,
        match=r"gap of 7.5 \(= 7.5 samples\) between rows 11-12 is longer than \[data\] max_gap = 5",
    ):
        resample_zoh(np.zeros((15, 1)), np.arange(2, 17), t, 1.0, max_gap=5)
    resample_zoh(np.zeros((15, 1)), np.arange(2, 17), t, 1.0, max_gap=8)


def test_resample_refuses_time_going_backwards():
    with pytest.raises(ScenarioError, match=r"time goes backwards at rows 3-4"):
        resample_zoh(np.zeros((3, 1)), np.arange(2, 5), np.array([0.0, 2.0, 1.0]), 1.0, max_gap=5)


def test_irregular_record_is_refused_unless_resampled(tmp_path):
    times = minutes(400)
    times[200] += timedelta(seconds=20)
    del times[250]
    data = signals(399)
    path = historian_csv(tmp_path / "a.csv", data, times)
    with pytest.raises(
        ScenarioError, match=r"sample time not constant: step 1.33333 at rows 201-202.*resample = \"zoh\""
    ):
        load_recording(path, model_file({"time_unit": "min"}, HIST))
    rec = warned(path, model_file({"time_unit": "min", "resample": "zoh"}, HIST))
    assert rec.n_samples == 400
    assert any("1 of 400 samples filled by holding row 251" in w for w in rec.warnings)


# ---- Parquet and pandas -----------------------------------------------------------------------


def test_parquet_with_timestamps_text_tags_and_status_words(tmp_path):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    data = signals(400)
    cols = {"Timestamp": pa.array(minutes(400), pa.timestamp("ms", tz="Europe/Berlin")), "Tag": ["FIC"] * 400}
    for k, name in enumerate(SIGNALS):
        cols[name] = data[:, k]
    status = [str(float(v)) for v in data[:, 5]]
    status[10] = "Bad Input"
    cols["y_yB"] = status
    pq.write_table(pa.table(cols), tmp_path / "a.parquet")
    rec = warned(tmp_path / "a.parquet", model_file({"time_unit": "min"}, HIST))
    assert any("column 'y_yB': NaN or empty in row 11" in w for w in rec.warnings)
    np.testing.assert_array_equal(rec.u, data[rec.rows[0] - 1 :, 2:4])
    status[12] = "1_0"
    cols["y_yB"] = status
    pq.write_table(pa.table(cols), tmp_path / "b.parquet")
    with pytest.raises(ScenarioError, match=r"column 'y_yB': non-numeric value '1_0' in row 13"):
        load_recording(tmp_path / "b.parquet", model_file({"time_unit": "min"}, HIST))


def test_parquet_missing_column(tmp_path):
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    pq.write_table(pa.table({"r_yT": [1.0, 2.0]}), tmp_path / "a.parquet")
    with pytest.raises(ScenarioError, match=r"missing columns 'r_yB', 'u_R'.*the file has r_yT"):
        load_recording(tmp_path / "a.parquet", model_file())


def test_pandas_dataframe_with_a_datetime_index(tmp_path):
    pd = pytest.importorskip("pandas")
    data = signals(400)
    df = pd.DataFrame(data, columns=SIGNALS, index=pd.DatetimeIndex(minutes(400), name="Timestamp"))
    df["Tag"] = "FIC"
    df["y_yT"] = df["y_yT"].astype(object)
    df.iloc[5, df.columns.get_loc("y_yT")] = "No Data"
    rec = warned(df, model_file({"time_unit": "min"}, HIST))
    assert rec.source == "<DataFrame>"
    assert any("column 'y_yT': NaN or empty in row 6" in w for w in rec.warnings)
    df2 = pd.DataFrame(data, columns=SIGNALS)
    rec2 = load_recording(df2, model_file(columns={"time": ""}))
    np.testing.assert_array_equal(rec2.y, data[:, 4:])


# ---- the acceptance case: a Table 8 run exported by a historian ---------------------------------


def table8_historian(tmp_path, *, gap_hours=0):
    """mpm simulate of Table 8, rewritten as a historian would export it."""
    sim_csv = tmp_path / "t8.csv"
    assert main(["simulate", str(ROOT / "scenarios/paper/table8.toml"), "--out", str(sim_csv)]) == 0
    raw = np.loadtxt(sim_csv, delimiter=",", skiprows=1)
    data = raw[:, 1:]
    times = minutes(len(data))
    for k in range(1500, 1520):  # an irregular stretch: scan jitter of up to 20 s
        times[k] += timedelta(seconds=(-1) ** k * 20)
    keep = [k for k in range(len(data)) if k not in (1600, 1601)]  # two scans lost
    if gap_hours:
        times = [t + timedelta(hours=gap_hours) if k >= 2200 else t for k, t in enumerate(times)]
    cells = {(3, 4): "Bad Input", (4, 5): "I/O Timeout"}
    path = historian_csv(tmp_path / "hist.csv", data[keep], [times[k] for k in keep], cells=cells)
    model = (ROOT / "scenarios/wood_berry_model.toml").read_text()
    model = model.replace('time = "time"', 'time = "Timestamp"')
    model = model.replace("max_quiet = 0 ", 'time_unit = "min"\nresample = "zoh"\nmax_quiet = 0 ')
    (tmp_path / "model.toml").write_text(model)
    return path, tmp_path / "model.toml"


@pytest.mark.slow
def test_table8_historian_export_gives_the_table8_conclusions(tmp_path, capsys):
    path, model = table8_historian(tmp_path)
    out = tmp_path / "o.json"
    assert main(["diagnose", "--data", str(path), "--model", str(model), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    paper = json.loads((ROOT / "scenarios/paper/tables.json").read_text())["conclusions"]["8"]
    assert {k: sorted(v) for k, v in doc["conclusions"].items()} == {k: sorted(v) for k, v in paper.items()}
    err = capsys.readouterr().err
    assert "2 of 3000 samples filled" in err and "NaN or empty in row 5" in err


@pytest.mark.slow
def test_table8_historian_export_with_a_two_hour_gap_is_refused(tmp_path, capsys):
    path, model = table8_historian(tmp_path, gap_hours=2)
    assert main(["diagnose", "--data", str(path), "--model", str(model)]) == 2
    err = [x for x in capsys.readouterr().err.splitlines() if not x.startswith("mpm: warning")]
    assert len(err) == 1
    assert "gap of 121 (= 121 samples) between rows 2199-2200 is longer than [data] max_gap = 5" in err[0]


def test_record_warnings_are_warnings_of_the_package_class_and_printed_once_by_the_cli(tmp_path, capsys):
    from mpm_testbed import EstimateWarning, MPMWarning

    assert issubclass(RecordWarning, MPMWarning) and issubclass(EstimateWarning, MPMWarning)
    assert issubclass(MPMWarning, UserWarning)
    data = signals(600)
    data[100, 4] = np.nan
    path = historian_csv(tmp_path / "a.csv", data, minutes(600))
    with pytest.warns(RecordWarning) as got:
        rec = load_recording(path, model_file({"time_unit": "min"}, HIST))
    assert [str(w.message) for w in got if issubclass(w.category, MPMWarning)] == list(rec.warnings)
    assert "column 'y_yT': NaN or empty in row 102" in rec.warnings[0]
    model = tmp_path / "m.toml"
    model.write_text(
        (ROOT / "scenarios/wood_berry_model.toml")
        .read_text()
        .replace('time = "time"', 'time = "Timestamp"')
        .replace("lags = 80", "lags = 20")
        .replace("max_quiet = 0 ", 'time_unit = "min"\nmax_quiet = 0 ')
    )
    main(["diagnose", "--data", str(path), "--model", str(model)])
    err = capsys.readouterr().err
    assert err.count("NaN or empty in row 102") == 1 and "RecordWarning" not in err
