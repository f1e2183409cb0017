"""Fuzzing the loaders: random bytes and random TOML documents either load or raise ScenarioError.

Nothing else may escape (TypeError, KeyError, OverflowError, numpy warnings turned errors...):
the CLI turns only the package's error types into a one-line message.
"""

from __future__ import annotations

import json
import math
import tomllib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.recorded.model_file import load_model_file, model_file_from_dict
from mpm_testbed.scenarios.schema import load_scenario, scenario_from_dict

# Keys the schemas know, so random documents get past the first key check and deep into validation.
KEYS = [
    "name", "description", "seed", "samples", "model", "disturbance", "noise", "setpoints", "mismatch",
    "mpc", "identification", "diagnosis", "columns", "limits", "data", "sample_time", "inputs", "outputs",
    "gain", "time_constant", "delay", "delay_samples", "signal", "std", "kind", "amplitude", "dwell",
    "steps", "clock", "values", "method", "lags", "options", "baseline", "thresholds", "tolerance",
    "p11", "p12", "p21", "p22", "time", "setpoints", "measured", "u_min", "u_max", "nan",
    "min_setpoint_changes", "max_quiet", "prediction_horizon", "control_horizon",
]  # fmt: skip
WORDS = ["random_steps", "prbs", "piecewise", "white", "given", "kernel", "varx", "nominal", "model",
         "split", "refuse", "R", "S", "yT", "yB", "", "x"]  # fmt: skip

scalars = (
    st.integers(-(2**63), 2**63 - 1)
    | st.integers(-3, 100)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.floats(-5, 50)
    | st.booleans()
    | st.sampled_from(WORDS)
    | st.text(max_size=5)
)
values = st.recursive(
    scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.sampled_from(KEYS), inner, max_size=5),
    max_leaves=25,
)
documents = st.dictionaries(st.sampled_from(KEYS) | st.text(min_size=1, max_size=6), values, max_size=8)

WOOD_BERRY = {
    "model": {
        "sample_time": 1.0,
        "gain": [[12.8, -18.9], [6.6, -19.4]],
        "time_constant": [[16.7, 21.0], [10.9, 14.4]],
        "delay": [[1.0, 3.0], [7.0, 3.0]],
    },
    "setpoints": {"kind": "random_steps", "amplitude": 1.0, "dwell": [30, 90]},
}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"


def _toml(doc: dict) -> str:
    return "".join(f"{json.dumps(k)} = {_toml_value(v)}\n" for k, v in doc.items())


def _merge(base: dict, doc: dict) -> dict:
    out = dict(base)
    for k, v in doc.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _loads_or_scenario_error(loaders, *args, **kw) -> None:
    """Each loader either loads ``args`` or raises ScenarioError; anything else escapes and fails."""
    for loader in loaders:
        try:
            loader(*args, **kw)
        except ScenarioError:
            pass


FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@FUZZ
@given(raw=st.binary(max_size=300))
def test_random_bytes_load_or_raise_scenario_error(raw, tmp_path):
    path = tmp_path / "s.toml"
    path.write_bytes(raw)
    _loads_or_scenario_error((load_scenario, load_model_file), path)


@FUZZ
@given(doc=documents)
def test_random_toml_documents_load_or_raise_scenario_error(doc, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(_toml(doc))
    try:  # the serializer is ours: check it wrote the document it was given
        parsed = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError:  # e.g. a raw DEL character in a key; the loaders must say so too
        parsed = None
    if parsed is not None:
        assert json.dumps(parsed, sort_keys=True) == json.dumps(doc, sort_keys=True)
    _loads_or_scenario_error((load_scenario, load_model_file), path)


@FUZZ
@given(doc=documents)
def test_random_changes_to_a_valid_document_load_or_raise_scenario_error(doc):
    merged = _merge(WOOD_BERRY, doc)
    _loads_or_scenario_error((scenario_from_dict, model_file_from_dict), merged, source="fuzz")


def test_model_file_rejects_integers_beyond_64_bits():
    doc = _merge(WOOD_BERRY, {"model": {"gain": [[10**400, 1], [1, 1]]}})
    doc.pop("setpoints")
    with pytest.raises(ScenarioError, match=r"fuzz: model.gain: integer 100000000000\.\.\. is out of range"):
        model_file_from_dict(doc, source="fuzz")


def test_scenario_loader_rejects_integers_beyond_64_bits():
    # found by the fuzz test above (an OverflowError escaped); fixed in f9e5e35
    doc = _merge(WOOD_BERRY, {"mismatch": {"gain": 10**400}})
    with pytest.raises(ScenarioError, match=r"fuzz: \[mismatch\]: gain must be a number or a 2x2 matrix"):
        scenario_from_dict(doc, source="fuzz")
