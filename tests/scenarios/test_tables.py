"""Result tables at any size: wide text up to 4 channels, long beyond; Markdown, CSV and JSON parse back."""

from __future__ import annotations

import csv
import io
import json
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mpm_testbed import diagnose, sim
from mpm_testbed.scenarios.report.tables import (
    FORMATS,
    LINE_WIDTH,
    format_long,
    format_table,
    render,
    shorten,
)
from mpm_testbed.scenarios.run import RunResult, diagnose_signatures
from mpm_testbed.scenarios.schema import scenario_from_dict

KEYS = (
    "eta",
    "sigma",
    "alpha",
    "beta",
    "I_eta",
    "I_alpha",
    "I_beta",
    "mismatch",
    "delay",
    "time_constant",
    "gain",
)
VERDICTS = {
    "delay": ("unchanged", "increased", "decreased"),
    "time_constant": ("unchanged", "changed"),
    "gain": ("unchanged", "increased", "decreased", "undetermined"),
}


def run_doc(ny: int, nu: int, ins=None, outs=None, rng=None) -> dict:
    """A run document as ``RunResult.to_json`` writes it, with made-up numbers."""
    rng = np.random.default_rng(0) if rng is None else rng
    ins = ins or [f"u{j + 1}" for j in range(nu)]
    outs = outs or [f"y{i + 1}" for i in range(ny)]
    chans = {}
    for i in range(ny):
        for j in range(nu):
            chans[sim.channel_name(i, j)] = {
                "input": ins[j],
                "output": outs[i],
                "eta": float(rng.uniform(0, 0.5)),
                "sigma": int(rng.integers(-2, 3)),
                "alpha": float(rng.normal(0, 0.2)),
                "beta": float(rng.normal(0, 0.05)),
                "I_eta": float(rng.uniform(-1, 1)),
                "I_alpha": float(rng.uniform(-1, 1)),
                "I_beta": float(rng.uniform(-1, 1)),
                "mismatch": bool(rng.integers(2)),
                **{k: str(rng.choice(v)) for k, v in VERDICTS.items()},
            }
    return {"scenario": "test", "seed": 1, "method": "kernel", "lags": 80, "channels": chans}


def wood_berry_doc() -> dict:
    return run_doc(2, 2, ["R", "S"], ["yT", "yB"])


# ------------------------------------------------------------------------------ text
def test_text_is_the_wide_table_up_to_four_channels():
    doc = wood_berry_doc()
    assert render(doc, "text") == format_table(doc)
    assert render(doc, "text").splitlines()[1].split() == [
        "p11",
        "R→yT",
        "p12",
        "S→yT",
        "p21",
        "R→yB",
        "p22",
        "S→yB",
    ]
    assert render(doc, "long") == format_long(doc)


@pytest.mark.parametrize(("ny", "nu"), [(1, 5), (5, 1), (3, 3), (11, 2)], ids=["1x5", "5x1", "3x3", "11x2"])
def test_text_is_the_long_table_past_four_channels(ny, nu):
    doc = run_doc(ny, nu)
    text = render(doc, "text")
    assert text == format_long(doc)
    lines = text.splitlines()
    assert len(lines) == 2 + ny * nu  # title, header, a row per channel
    assert [line.split()[0] for line in lines[2:]] == list(doc["channels"])


def test_long_rows_hold_the_values_of_their_channel():
    doc = run_doc(11, 2)
    for line in format_long(doc).splitlines()[2:]:
        cells = line.split()
        c = doc["channels"][cells[0]]
        assert cells[1] == f"{c['input']}→{c['output']}"
        assert cells[2] == f"{c['eta']:.4f}" and cells[3] == str(c["sigma"])
        assert cells[4] == f"{c['alpha']:+.4f}" and cells[5] == f"{c['beta']:+.4f}"
        assert cells[6:9] == [f"{c[k]:+.0%}" for k in ("I_eta", "I_alpha", "I_beta")]
        assert cells[9:] == ["yes" if c["mismatch"] else "no", c["delay"], c["time_constant"], c["gain"]]


_tag = st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126), min_size=1, max_size=60)
_value = st.one_of(
    st.floats(-1e6, 1e6, allow_nan=False), st.floats(-1e300, 1e300, allow_nan=False), st.just(0.0)
)


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 40),
    st.integers(1, 40),
    st.data(),
)
def test_the_long_table_stays_under_120_characters_at_any_size(ny, nu, data):
    ins = data.draw(st.lists(_tag, min_size=nu, max_size=nu))
    outs = data.draw(st.lists(_tag, min_size=ny, max_size=ny))
    doc = run_doc(ny, nu, ins, outs, np.random.default_rng(data.draw(st.integers(0, 2**32 - 1))))
    # extreme numbers in some channels: they must not push the line past the limit either
    for name in data.draw(st.lists(st.sampled_from(list(doc["channels"])), max_size=3)):
        c = doc["channels"][name]
        c.update({k: data.draw(_value) for k in ("eta", "alpha", "beta", "I_eta", "I_alpha", "I_beta")})
        c["sigma"] = data.draw(st.integers(-(10**6), 10**6))
    lines = format_long(doc).splitlines()
    assert max(len(line) for line in lines) < 120
    assert len(lines) == 2 + ny * nu
    for line, (name, c) in zip(lines[2:], doc["channels"].items(), strict=True):
        assert line.split("  ")[0].rstrip() == name  # the key is never shortened
        full = f"{c['input']}→{c['output']}"
        if len(full) <= 9:  # short tags are always shown whole
            assert f"  {full}  " in line


def test_long_tags_are_shortened_in_the_middle_and_keep_both_ends():
    ins = ["FIC-10234.OUTPUT.REFLUX.SETPOINT.A", "FIC-10234.OUTPUT.REFLUX.SETPOINT.B"] * 3
    doc = run_doc(2, 6, ins, ["TIC-2034.PV.TRAY-12.TOP", "TIC-2034.PV.TRAY-40.BOTTOM"])
    lines = format_long(doc).splitlines()
    assert max(len(line) for line in lines) <= LINE_WIDTH
    tags = [line.split()[1] for line in lines[2:]]
    assert all("…" in t and "→" in t for t in tags)
    assert tags[0].split("→")[0].startswith("FIC") and tags[0].split("→")[0].endswith("A")
    assert tags[1].split("→")[0].endswith("B")  # the end that tells the tags apart survives


@pytest.mark.parametrize(
    ("text", "width", "expected"),
    [("abcdefghij", 5, "ab…ij"), ("abc", 5, "abc"), ("abcdef", 4, "ab…f"), ("abcdef", 1, "…")],
)
def test_shorten(text, width, expected):
    assert shorten(text, width) == expected


# -------------------------------------------------------------- markdown, csv, json
def test_markdown_has_a_row_per_channel_and_escapes_pipes():
    doc = run_doc(3, 4, ["a|b", "c", "d", "e"], ["y1", "y2", "y3"])
    lines = render(doc, "markdown").splitlines()
    assert len(lines) == 2 + 12 and all(line.startswith("| ") or line.startswith("|-") for line in lines)
    header = [c.strip() for c in lines[0].strip("|").split(" | ")]
    assert header[:3] == ["channel", "input", "output"] and len(header) == 14
    first = lines[2]
    assert first.startswith("| p11 | a\\|b | y1 |")
    assert first.replace("\\|", "").count("|") == 15  # 14 cells


def test_csv_parses_back_to_the_document():
    doc = run_doc(2, 11, [f'F,"{j}"' for j in range(11)], ["T 1", "T;2"])
    rows = list(csv.DictReader(io.StringIO(render(doc, "csv"))))
    assert [r["channel"] for r in rows] == list(doc["channels"])
    for r in rows:
        c = doc["channels"][r["channel"]]
        assert (r["input"], r["output"]) == (c["input"], c["output"])
        for k in ("eta", "alpha", "beta", "I_eta", "I_alpha", "I_beta"):
            assert float(r[k]) == c[k]  # full precision
        assert int(r["sigma"]) == c["sigma"]
        assert r["mismatch"] == ("true" if c["mismatch"] else "false")
        assert [r[k] for k in VERDICTS] == [c[k] for k in VERDICTS]


def test_json_is_the_document():
    from mpm_testbed import __version__
    from mpm_testbed.scenarios.report.files import SCHEMA_VERSION

    doc = run_doc(4, 3)
    got = json.loads(render(doc, "json"))
    assert got == {"tool_version": __version__, "schema_version": SCHEMA_VERSION, **doc}


def test_every_format_is_rendered_and_unknown_is_refused():
    doc = run_doc(3, 2)
    assert all(render(doc, f) for f in FORMATS)
    with pytest.raises(ValueError, match="format 'xml'"):
        render(doc, "xml")


# ------------------------------------------------------------------ a 10x10 run's JSON
def test_a_10x10_run_labels_every_channel_by_its_own_input_and_output():
    n = 10
    lags = 40
    ins, outs = [f"FIC{j + 1}" for j in range(n)], [f"TI{i + 1}" for i in range(n)]
    doc = {
        "model": {
            "inputs": ins,
            "outputs": outs,
            "gain": (np.eye(n) * 2 + 0.3).tolist(),
            "time_constant": np.full((n, n), 5.0).tolist(),
            "delay": np.add.outer(np.arange(n) % 3, np.arange(n) % 2).astype(float).tolist(),
        },
        "setpoints": {"kind": "random_steps", "amplitude": [1.0] * n, "dwell": [10, 30]},
        "mismatch": {"p9_10": {"gain": 0.5}, "FIC3 -> TI10": {"delay_samples": 1}},
        "identification": {"lags": lags},
        "diagnosis": {"baseline": "model"},
    }
    scn = scenario_from_dict(doc, source="ten.toml")
    assert scn.mismatch["gain"][8, 9] == 0.5 and scn.delay_shift[9, 2] == 1
    # the exact Markov parameters stand in for an estimate: this checks the labels, not identification
    h0, h = scn.model.markov(lags), scn.plant.markov(lags)
    sig = diagnose.signatures(h, h0)
    diag = diagnose_signatures(scn.model, lags, sig, None, tolerance=scn.tolerance, thresholds=scn.thresholds)
    record = SimpleNamespace(controller_info={})
    res = RunResult(scn, 1, "exact", h0, record, SimpleNamespace(warnings=()), sig, diag)
    out = res.to_json()
    assert len(out["channels"]) == n * n
    for name, c in out["channels"].items():
        i, j = sim.parse_channel(name, (n, n))
        assert (c["input"], c["output"]) == (ins[j], outs[i]), name
    assert out["channels"]["p9_10"]["input"] == "FIC10" and out["channels"]["p9_10"]["output"] == "TI9"
    assert out["conclusions"] == {"p9_10": ["gain"], "p10_3": ["delay"]}
    text = render(out, "text")
    assert max(len(line) for line in text.splitlines()) < 120
    assert "p9_10    FIC10→TI9" in text
