"""Property: any edit of a valid scenario either runs to a complete result or is refused in one line.

Random edits of a small valid scenario (one to three keys set to numbers, special floats,
booleans, strings, lists or tables) go through ``mpm run FILE --json OUT``.  Allowed outcomes:
exit 0 with a JSON holding every channel of the model, or exit 2 with one ``mpm: error:`` line
on stderr and no file left.  Never a traceback, never exit 0 with a channel missing.
"""

from __future__ import annotations

import json
import tomllib
import warnings
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.schema import load_scenario

# A short, fast scenario: 400 samples, 20 lags, VARX; Wood-Berry model (every field spelled out,
# so an edit replaces a value instead of merging into a base file's).
BASE = """
name = "prop"
seed = 3
samples = 400

[model]
sample_time = 1.0
inputs = ["R", "S"]
outputs = ["yT", "yB"]
gain = [[12.8, -18.9], [6.6, -19.4]]
time_constant = [[16.7, 21.0], [10.9, 14.4]]
delay = [[1.0, 3.0], [7.0, 3.0]]

[noise]
std = 0.032

[setpoints]
kind = "random_steps"
amplitude = [1.0, 1.0]
dwell = [30, 90]

[mismatch]
p11 = { gain = 0.2 }

[identification]
method = "varx"
lags = 20

[diagnosis]
baseline = "nominal"
"""

# (table path, key): where an edit goes
KEYS = [
    ((), "seed"),
    ((), "samples"),
    (("model",), "gain"),
    (("model",), "time_constant"),
    (("model",), "delay"),
    (("model",), "sample_time"),
    (("noise",), "std"),
    (("setpoints",), "amplitude"),
    (("setpoints",), "dwell"),
    (("mismatch", "p11"), "gain"),
    (("mismatch", "p11"), "time_constant"),
    (("mismatch", "p11"), "delay_samples"),
    (("mismatch",), "delay_samples"),
    (("identification",), "lags"),
    (("diagnosis",), "baseline"),
    (("diagnosis", "tolerance"), "gain"),
    (("diagnosis", "thresholds"), "eta"),
]

_numbers = st.one_of(
    st.integers(-3, 120),
    st.floats(-50, 50, allow_nan=False),
    st.sampled_from([0.0, -0.0, 1e-300, 1e300, 1e200, float("nan"), float("inf"), -1.0, 0.5, 2.0]),
)
_values = st.one_of(
    _numbers,
    st.booleans(),
    st.sampled_from(["", "x", "nominal", "model", "1"]),
    st.lists(_numbers, min_size=0, max_size=3),
    st.lists(st.lists(_numbers, min_size=2, max_size=2), min_size=2, max_size=2),
    st.just({}),
)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if v != v:
            return "nan"
        if v in (float("inf"), float("-inf")):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def _dump(doc: dict, prefix: tuple[str, ...] = ()) -> str:
    scalars = {k: v for k, v in doc.items() if not isinstance(v, dict) or not v}
    tables = {k: v for k, v in doc.items() if isinstance(v, dict) and v}
    out = []
    if prefix:
        out.append(f"[{'.'.join(prefix)}]")
    out += [f"{k} = {_toml_value(v)}" for k, v in scalars.items()]
    for k, v in tables.items():
        out.append(_dump(v, (*prefix, k)))
    return "\n".join(out) + "\n"


@settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(edits=st.lists(st.tuples(st.sampled_from(KEYS), _values), min_size=1, max_size=3))
def test_any_edit_runs_completely_or_is_refused_in_one_line(edits, tmp_path_factory, capsys):
    tmp = tmp_path_factory.mktemp("prop")
    doc = tomllib.loads(BASE)
    for (path, key), value in edits:
        t = doc
        for p in path:
            t = t.setdefault(p, {}) if isinstance(t.get(p, {}), dict) else {}
        t[key] = value
    scn = tmp / "s.toml"
    scn.write_text(_dump(doc))
    out = tmp / "out" / "r.json"
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning printed before the error line is a failure too
        rc = main(["run", str(scn), "--json", str(out)])
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    if rc == 0:
        res = json.loads(out.read_text())
        gain = load_scenario(scn).model.gain  # a gain of exactly 0 means "no channel" (README)
        want = {f"p{i + 1}{j + 1}" for i, j in zip(*gain.nonzero(), strict=True)}
        # absent channels are listed too when their response was tested, with their own status
        tested = {k for k, v in res["channels"].items() if v["status"] in ("absent", "appeared")}
        assert set(res["channels"]) - tested == want, (scn.read_text(), res["channels"].keys())
        assert not tested & want
    else:
        assert rc == 2, (scn.read_text(), cap.err)
        err = [x for x in cap.err.splitlines() if not x.startswith("mpm: warning: ")]
        assert len(err) == 1 and err[0].startswith("mpm: error: "), (scn.read_text(), cap.err)
        assert not (tmp / "out").exists()
    assert not [p for p in tmp.rglob("*.tmp")]


def test_the_base_scenario_is_valid(tmp_path):
    scn = tmp_path / "s.toml"
    scn.write_text(_dump(tomllib.loads(BASE)))
    assert tomllib.loads(scn.read_text()) == tomllib.loads(BASE)
    assert main(["run", str(scn), "--json", str(tmp_path / "r.json")]) == 0
    assert len(json.loads((tmp_path / "r.json").read_text())["channels"]) == 4


def test_dump_writes_special_floats_and_tables(tmp_path):
    doc = {"a": float("nan"), "b": {"c": [1.0, float("-inf")], "d": {"e": True}}, "f": {}}
    back = tomllib.loads(_dump(doc))
    assert back["a"] != back["a"] and back["b"]["c"][1] == float("-inf") and back["b"]["d"] == {"e": True}
    assert back["f"] == {}
    assert Path(tmp_path).exists()
