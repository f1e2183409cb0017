"""Channel names: one formatter, one parser, unambiguous at any size, tag names accepted."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mpm_testbed import sim
from mpm_testbed.diagnose._validate import channel_name as diagnose_channel_name
from mpm_testbed.identify.result import channel_name as identify_channel_name
from mpm_testbed.sim import ChannelNameError, FOPTDModel, channel_name, parse_channel

ROOT = Path(__file__).resolve().parents[2]
MAX = 30


def spelled_out(i: int, j: int) -> str:
    """The documented rule, written independently of the code: 1-based, underscore past 9."""
    a, b = str(i + 1), str(j + 1)
    return "p" + a + b if len(a) == 1 and len(b) == 1 else "p" + a + "_" + b


@st.composite
def channels(draw, max_size: int = MAX):
    ny = draw(st.integers(1, max_size))
    nu = draw(st.integers(1, max_size))
    return (ny, nu), draw(st.integers(0, ny - 1)), draw(st.integers(0, nu - 1))


# tag names as a historian would have them, the arrow and surrounding spaces included
_tag = st.text(
    alphabet=st.characters(codec="utf-8", categories=("L", "N", "P", "S", "Zs")), min_size=1, max_size=12
).filter(lambda s: s.strip() == s)


@st.composite
def tagged_model(draw):
    (ny, nu), i, j = draw(channels())
    ins = draw(st.lists(_tag, min_size=nu, max_size=nu, unique=True))
    outs = draw(st.lists(_tag, min_size=ny, max_size=ny, unique=True))
    return (ny, nu), i, j, ins, outs


def test_every_name_up_to_30x30_is_the_documented_rule_and_distinct():
    names = {channel_name(i, j): (i, j) for i in range(MAX) for j in range(MAX)}
    assert len(names) == MAX * MAX
    for name, (i, j) in names.items():
        assert name == spelled_out(i, j)
        assert parse_channel(name, (MAX, MAX)) == (i, j)


@pytest.mark.parametrize(
    ("i", "j", "name"),
    [
        (0, 0, "p11"),
        (0, 1, "p12"),
        (8, 8, "p99"),
        (9, 2, "p10_3"),
        (2, 11, "p3_12"),
        (0, 10, "p1_11"),
        (10, 0, "p11_1"),
        (8, 9, "p9_10"),
        (29, 29, "p30_30"),
    ],
    ids=lambda v: str(v),
)
def test_examples_of_both_forms(i, j, name):
    assert channel_name(i, j) == name
    assert parse_channel(name, (30, 30)) == (i, j)


@settings(max_examples=300, deadline=None)
@given(channels())
def test_round_trip_of_the_p_form(case):
    shape, i, j = case
    name = channel_name(i, j)
    assert parse_channel(name, shape) == (i, j)
    assert channel_name(*parse_channel(name, shape)) == name


@settings(max_examples=300, deadline=None)
@given(tagged_model())
def test_round_trip_of_the_tag_form(case):
    shape, i, j, ins, outs = case
    for text in (f"{ins[j]}->{outs[i]}", f"{ins[j]} -> {outs[i]}"):
        try:
            got = parse_channel(text, shape, ins, outs)
        except ChannelNameError as exc:  # only when the arrow inside a tag makes it read two ways
            assert "reads as" in str(exc)
            assert any("->" in s for s in (*ins, *outs))
            continue
        assert got == (i, j)
    assert parse_channel(channel_name(i, j), shape, ins, outs) == (i, j)


@settings(max_examples=200, deadline=None)
@given(channels(), st.integers(1, 40), st.integers(1, 40))
def test_out_of_range_is_refused_with_the_valid_range(case, a, b):
    shape, _, _ = case
    ny, nu = shape
    name = spelled_out(a - 1, b - 1)
    if a <= ny and b <= nu:
        assert parse_channel(name, shape) == (a - 1, b - 1)
    else:
        with pytest.raises(ChannelNameError, match=rf"output 1\.\.{ny}, input 1\.\.{nu}"):
            parse_channel(name, shape)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("p111", r"'p111': ambiguous, an index >= 10 needs the underscore \(did you mean p1_11\?\)"),
        ("p1_2", r"write it p12"),
        ("p01", r"not a channel name"),
        ("p0_1", r"not a channel name"),
        ("p10_03", r"not a channel name"),
        ("P12", r"not a channel name"),
        (" p12", r"not a channel name"),
        ("p", r"not a channel name"),
        ("", r"not a channel name"),
        ("p12_", r"not a channel name"),
        ("p3_11", r"output 3 is out of range; this 2x11 model's channels"),
        ("p2_12", r"input 12 is out of range"),
        ("R->yT", r"not a channel name"),  # no tag names given: the arrow form cannot be read
    ],
    ids=lambda v: repr(v),
)
def test_bad_names_in_a_2x11_model(name, message):
    with pytest.raises(ChannelNameError, match=message):
        parse_channel(name, (2, 11))


def test_tag_errors_name_the_unknown_tag():
    ins, outs = ["R", "S"], ["yT", "yB"]
    with pytest.raises(ChannelNameError, match=r"input 'X' is not one of \['R', 'S'\]"):
        parse_channel("X->yT", (2, 2), ins, outs)
    with pytest.raises(ChannelNameError, match=r"output 'yZ' is not one of"):
        parse_channel("S->yZ", (2, 2), ins, outs)
    # an arrow inside a tag: read the one split that names tags, refuse two
    assert parse_channel("a->b->c", (1, 1), ["a->b"], ["c"]) == (0, 0)
    with pytest.raises(ChannelNameError, match=r"reads as p11, p22"):
        parse_channel("a->b->c", (2, 2), ["a", "a->b"], ["b->c", "c"])


def test_the_error_is_a_value_error_and_carries_the_reason():
    with pytest.raises(ValueError) as info:
        parse_channel("p31", (2, 2))
    assert isinstance(info.value, sim.SimError)
    assert info.value.name == "p31"
    assert str(info.value) == f"channel 'p31': {info.value.reason}"
    assert "\n" not in str(info.value)


def test_model_channel_index_reads_its_tags():
    m = sim.wood_berry()
    assert [m.channel_index(c) for c in m.channels] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert m.channel_index("S->yT") == (0, 1)
    assert m.channel_index("R -> yB") == (1, 0)
    big = FOPTDModel(gain=[[1.0] * 12] * 11, time_constant=[[5.0] * 12] * 11, delay=[[0.0] * 12] * 11)
    assert big.channels[-1] == "p11_12" and big.channels[12 * 9 + 2] == "p10_3"
    assert big.channel_index("u12->y11") == (10, 11)


# ------------------------------------------------------- diagnose's own copy of the formatter
def test_diagnose_and_identify_copies_agree_with_sim_up_to_30x30():
    for i in range(MAX):
        for j in range(MAX):
            assert diagnose_channel_name(i, j) == channel_name(i, j)
            assert identify_channel_name(i, j) == channel_name(i, j)


def _packages_imported(source: str, module: str) -> set[str]:
    """The project packages (``sim``, ``mpc``, ...) that ``source``, the module ``module``, imports."""
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            targets = [a.name.split(".") for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = module.split(".")[: len(module.split(".")) - node.level] if node.level else []
            full = base + (node.module.split(".") if node.module else [])
            targets = [[*full, a.name] for a in node.names]
        else:
            continue
        out |= {t[1] for t in targets if len(t) > 1 and t[0] == "mpm_testbed"}
    return out


@pytest.mark.parametrize("package", ["diagnose", "identify"])
def test_array_packages_never_import_the_simulator_or_its_users(package):
    forbidden = {"sim", "mpc", "identify", "diagnose", "scenarios"} - {package}
    found = []
    for path in sorted((ROOT / package).rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("").parts
        module = ".".join(("mpm_testbed", *rel))
        found += [f"{path.relative_to(ROOT)}: {p}" for p in _packages_imported(path.read_text(), module)]
    assert [f for f in found if f.split(": ")[1] in forbidden] == []
    code = f"import sys, mpm_testbed.{package}; print(sorted(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert [p for p in forbidden if f"'mpm_testbed.{p}'" in out] == []


@pytest.mark.parametrize(
    ("source", "found"),
    [
        ("from mpm_testbed import sim", {"sim"}),
        ("from ..sim import names", {"sim"}),
        ("from .. import mpc, identify", {"mpc", "identify"}),
        ("import mpm_testbed.scenarios.run", {"scenarios"}),
        ("from mpm_testbed.sim.names import channel_name", {"sim"}),
        ("from ._validate import channel_name", {"diagnose"}),
        ("import numpy", set()),
    ],
    ids=["from-namespace", "relative-up", "relative-names", "dotted", "deep", "own", "third-party"],
)
def test_the_import_checker_resolves_what_it_should(source, found):
    assert _packages_imported(source, "mpm_testbed.diagnose.verdict") == found


def test_a_channel_model_of_any_types_reads_names_the_same_way():
    m = sim.ChannelModel(
        [[sim.FOPTD(1.0, 4.0, 1.0)] * 11, [sim.Integrating(0.2, delay=2.0)] * 11],
        sample_time=1.0,
        output_names=("L", "T"),
    )
    assert m.channels[10] == "p1_11" and m.channels[-1] == "p2_11"
    assert [m.channel_index(c) for c in m.channels] == [(i, j) for i in range(2) for j in range(11)]
    assert m.channel_index("u11->T") == (1, 10)
    with pytest.raises(ChannelNameError, match=r"did you mean p1_11\?"):
        m.channel_index("p111")
