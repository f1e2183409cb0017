"""The ``[excitation]`` table: a dither on the MPC's inputs, from the file to the estimate and the CLI.

A plant with more inputs than outputs cannot be identified from its setpoints alone (two setpoints
move eleven inputs in two independent directions); the dither adds one external, measured signal
per dithered input, and identification takes them as more columns of ``r``.  The 2x11 and 11x2
scenarios with a dither run end to end in ``test_cli_output.py``.
"""

from __future__ import annotations

import importlib.util
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mpm_testbed import identify, sim
from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.montecarlo import scenario_digest
from mpm_testbed.scenarios.run import estimate_markov, simulate_record
from mpm_testbed.scenarios.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]

BASE = """
seed = 3
samples = 400
[model]
inputs = ["F", "Q", "V"]
outputs = ["L", "T"]
gain = [[1.0, 0.5, -0.4], [0.2, 2.0, 0.7]]
time_constant = [[5.0, 4.0, 3.0], [3.0, 6.0, 4.0]]
delay = [[1.0, 0.0, 2.0], [2.0, 1.0, 0.0]]
[setpoints]
kind = "random_steps"
amplitude = 1.0
dwell = [10, 20]
[mpc]
u_min = -0.8
u_max = 0.8
[identification]
method = "varx"
lags = 20
"""


def _load(tmp_path, excitation: str):
    f = tmp_path / "s.toml"
    f.write_text(BASE + excitation)
    return load_scenario(f)


BAD = [
    (
        "unknown-key",
        'kind = "prbs"\namplitude = 0.1\nclock = 2\nlevel = 3',
        r"\[excitation\]: unknown key 'level'",
    ),
    (
        "kind",
        'kind = "given"\nvalues = [1, 2]',
        r"\[excitation\]: kind = 'given'; use one of prbs, random_steps, white",
    ),
    ("missing-clock", 'kind = "prbs"\namplitude = 0.1', r"\[excitation\]: kind 'prbs' needs key 'clock'"),
    ("clock", 'kind = "prbs"\namplitude = 0.1\nclock = 0', r"\[excitation\] \(kind 'prbs'\) clock = 0"),
    ("negative", 'kind = "white"\nstd = -0.1', r"\[excitation\] \(kind 'white'\) std = -0.1"),
    (
        "zero",
        'kind = "prbs"\namplitude = [0.1, 0.0, 0.1]\nclock = 2',
        r"\[excitation\] amplitude = \[0.1, 0.0, 0.1\]; give a level > 0",
    ),
    (
        "width",
        'kind = "prbs"\namplitude = [0.1, 0.2]\nclock = 2',
        r"\[excitation\]: amplitude: expected a number or a list of 3 numbers",
    ),
    (
        "width-subset",
        'kind = "random_steps"\namplitude = [0.1, 0.2]\ndwell = [2, 5]\ninputs = ["Q"]',
        r"\[excitation\]: amplitude: expected a number or a list of 1 numbers",
    ),
    (
        "bool",
        'kind = "prbs"\namplitude = true\nclock = 2',
        r"\[excitation\] \(kind 'prbs'\) amplitude = true",
    ),
    (
        "input-name",
        'kind = "white"\nstd = 0.1\ninputs = ["F", "X"]',
        r"\[excitation\] inputs: 'X' is not an input of the model; inputs: \['F', 'Q', 'V'\]",
    ),
    (
        "input-twice",
        'kind = "white"\nstd = 0.1\ninputs = ["F", "F"]',
        r"\[excitation\] inputs = \['F', 'F'\]; an input is named twice",
    ),
    (
        "inputs-type",
        'kind = "white"\nstd = 0.1\ninputs = "F"',
        r"\[excitation\] inputs = 'F'; give a non-empty list of input names",
    ),
    (
        "inputs-empty",
        'kind = "white"\nstd = 0.1\ninputs = []',
        r"\[excitation\] inputs = \[\]; give a non-empty list",
    ),
    ("not-a-table", None, r"\[excitation\]: expected a table"),
]


@pytest.mark.parametrize(("body", "pattern"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_excitation_table_is_one_line_naming_the_field(tmp_path, body, pattern):
    text = "excitation = 0.1\n" if body is None else f"[excitation]\n{body}\n"
    f = tmp_path / "s.toml"
    f.write_text(text + BASE if body is None else BASE + text)
    with pytest.raises(ScenarioError, match=pattern) as err:
        load_scenario(f)
    assert "\n" not in str(err.value)


def test_inputs_default_to_all_and_pick_the_named_ones(tmp_path):
    every = _load(tmp_path, '[excitation]\nkind = "prbs"\namplitude = [0.1, 0.2, 0.3]\nclock = 2\n')
    assert every.excitation.inputs == (0, 1, 2)
    some = _load(tmp_path, '[excitation]\nkind = "white"\nstd = [0.1, 0.3]\ninputs = ["V", "F"]\n')
    assert some.excitation.inputs == (2, 0)
    d = some.excitation.generate(5000, 3, np.random.default_rng(0))
    assert np.all(d[:, 1] == 0)
    np.testing.assert_allclose(
        d[:, [2, 0]].std(axis=0), [0.1, 0.3], rtol=0.05
    )  # amplitudes in 'inputs' order
    assert _load(tmp_path, "").excitation is None


@pytest.fixture(scope="module")
def dithered(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ex")
    scn = _load(tmp, '[excitation]\nkind = "prbs"\namplitude = 0.5\nclock = 2\ninputs = ["Q", "V"]\n')
    return scn, simulate_record(scn)


def test_the_record_carries_the_dither_and_stays_within_the_mpc_bounds(dithered):
    scn, rec = dithered
    assert rec.dither.shape == (400, 3)
    assert np.all(rec.dither[:, 0] == 0) and set(np.unique(rec.dither[:, 1:])) == {-0.5, 0.5}
    assert np.all(np.abs(rec.u) <= 0.8)  # u = clip(MPC move + dither) to [-0.8, 0.8]
    assert np.sum(np.abs(rec.u[:, 1:]) == 0.8) > 0  # amplitude 0.5 on ~0.5 moves: the clip ran
    plain = simulate_record(replace(scn, excitation=None))
    # a new stream: setpoints and noise are those of the scenario without the dither
    np.testing.assert_array_equal(rec.r, plain.r)
    np.testing.assert_array_equal(rec.noise, plain.noise)
    assert plain.dither is None and np.abs(rec.u - plain.u).max() > 0.3


def test_same_seed_same_record_other_seed_other_dither(dithered):
    scn, rec = dithered
    again = simulate_record(scn)
    for key in ("r", "u", "y", "dither"):
        np.testing.assert_array_equal(getattr(again, key), getattr(rec, key))
    other = simulate_record(scn, 4)
    assert not np.array_equal(other.dither, rec.dither)


def test_the_estimate_gets_the_dither_as_more_columns_of_r(dithered, monkeypatch):
    scn, rec = dithered
    seen = {}
    real = identify.estimate

    def spy(method, r, u, y, **kw):
        seen["r"] = r
        return real(method, r, u, y, **kw)

    monkeypatch.setattr(identify, "estimate", spy)
    estimate_markov(scn, rec, "varx")
    np.testing.assert_array_equal(seen["r"], np.hstack([rec.r, rec.dither[:, [1, 2]]]))


def test_the_digest_sees_the_excitation(dithered):
    scn, _ = dithered
    a, b = scenario_digest(scn), scenario_digest(replace(scn, excitation=None))
    assert "excitation" in a["parts"] and "excitation" not in b["parts"]
    assert {k: v for k, v in a["parts"].items() if k != "excitation"} == b["parts"]
    louder = replace(
        scn.excitation, signal=replace(scn.excitation.signal, params={"amplitude": 0.6, "clock": 2})
    )
    assert scenario_digest(replace(scn, excitation=louder))["parts"]["excitation"] != a["parts"]["excitation"]


def _suite_generator():
    spec = importlib.util.spec_from_file_location(
        "make_plant_suite", ROOT / "benchmarks" / "make_plant_suite.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_suite_files_are_what_the_generator_writes_with_a_dither_where_inputs_exceed_outputs():
    gen = _suite_generator()
    for name, ny, nu, seed, opts in gen.PLANTS:
        plant = sim.random_plant(
            ny, nu, seed, **{k: tuple(v) if isinstance(v, list) else v for k, v in opts.items()}
        )
        table = gen.dither_table(plant)
        assert (table is not None) == (nu > ny), name
        path = ROOT / "scenarios" / "suite" / f"{name}.toml"
        assert path.read_text() == gen.nominal_text(name, ny, nu, seed, opts, table), (
            f"{name}: rerun the generator"
        )
        for variant in (path, path.with_name(f"{name}_mismatch.toml")):
            ex = load_scenario(variant).excitation
            assert (ex is not None) == (nu > ny), variant.name
            if ex is not None:  # the stated rule: a PRBS on every input at a third of the input scale
                assert ex.inputs == tuple(range(nu)) and ex.signal.kind == "prbs"
                assert float(ex.signal.params["amplitude"]) == pytest.approx(plant.input_scale / 3, abs=1e-6)
                fastest = plant.model.time_constant[~plant.absent].min() / plant.model.sample_time
                assert ex.signal.params["clock"] == max(1, round(fastest))
