"""Scenarios that name a generated plant ([plant] table) and the plant suite that is built of them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mpm_testbed import sim
from mpm_testbed.scenarios import ScenarioError
from mpm_testbed.scenarios.montecarlo import expected_verdicts, load_suite
from mpm_testbed.scenarios.schema import load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[2]
SUITE = ROOT / "scenarios" / "suite"
PLANT = {"generator": "random", "seed": 7, "outputs": 3, "inputs": 5}


def _doc(**plant) -> dict:
    return {"name": "g", "seed": 1, "samples": 3000, "plant": {**PLANT, **plant}}


def test_plant_table_builds_the_generators_plant_and_excitation():
    scn = scenario_from_dict(_doc(weak_share=0.3, delay=[1, 4]))
    p = sim.random_plant(3, 5, 7, weak_share=0.3, delay=(1, 4))
    np.testing.assert_array_equal(scn.model.gain, p.model.gain)
    np.testing.assert_array_equal(scn.model.delay, p.model.delay)
    np.testing.assert_array_equal(scn.plant.gain, p.model.gain)  # no [mismatch]: plant = model
    np.testing.assert_array_equal(scn.disturbance_model.gain, p.disturbance.gain)
    assert scn.setpoints.params["amplitude"] == p.setpoint_amplitude.tolist()
    assert scn.noise_std.tolist() == [p.noise_std] * 3
    assert scn.mpc.prediction_horizon == p.prediction_horizon and scn.lags == p.lags


def test_file_tables_override_the_generated_keys():
    doc = _doc()
    doc["noise"] = {"std": 0.05}
    doc["identification"] = {"lags": 100}
    scn = scenario_from_dict(doc)
    assert scn.noise_std.tolist() == [0.05] * 3 and scn.lags == 100


@pytest.mark.parametrize(
    ("change", "rx"),
    [
        ({"generator": "fancy"}, r"\[plant\]: generator = 'fancy'; use one of random"),
        ({"seed": -1}, r"\[plant\]: seed = -1; give a whole number >= 0"),
        ({"colour": 1}, r"\[plant\]: unknown key 'colour'"),
        ({"time_constant": [9.0, 2.0]}, r"\[plant\] time_constant = \[9.0, 2.0\]; give finite low <= high"),
        ({"absent_share": 0.9}, r"\[plant\] absent_share = 0.9; give a fraction|leaves"),
        ({"outputs": 101}, r"\[plant\] outputs = 101; give a whole number from 1 to 100"),
    ],
    ids=["generator", "seed", "unknown-key", "range", "share", "size"],
)
def test_bad_plant_table_is_one_line_error(change, rx):
    with pytest.raises(ScenarioError, match=rx) as info:
        scenario_from_dict(_doc(**change))
    assert "\n" not in str(info.value)


def test_missing_plant_key_and_model_with_plant_are_errors():
    doc = _doc()
    del doc["plant"]["seed"]
    with pytest.raises(ScenarioError, match=r"\[plant\]: missing required key 'seed'"):
        scenario_from_dict(doc)
    doc = _doc()
    doc["model"] = {"gain": [[1.0]], "time_constant": [[1.0]], "delay": [[0.0]]}
    with pytest.raises(ScenarioError, match=r"give \[plant\] .* or \[model\] .*, not both"):
        scenario_from_dict(doc)


def _suite_shapes(index: str) -> set[tuple[int, int]]:
    """The plant shapes of a suite index, checking each plant's two variants on the way."""
    shapes = set()
    for p in load_suite(SUITE / index):
        nom, mis = load_scenario(p.nominal), load_scenario(p.mismatch)
        shapes.add(nom.model.shape)
        np.testing.assert_array_equal(nom.model.gain, mis.model.gain)  # same plant, changed variant
        changed = {c for c, e in expected_verdicts(mis).items() if e["mismatch"]}
        assert changed and not any(e["mismatch"] for e in expected_verdicts(nom).values())
        # the changes reach weak channels too wherever the plant has some
        gp = sim.random_plant(*nom.model.shape, int(_plant_seed(p.nominal)), **_plant_options(p.nominal))
        weak = {sim.channel_name(int(i), int(j)) for i, j in np.argwhere(gp.weak)}
        if weak:
            assert changed & weak, p.name
        assert changed - weak, p.name
    return shapes


def test_suite_lists_twelve_or_more_plants_from_2x2_to_8x8():
    assert len(load_suite(SUITE / "suite.toml")) >= 12
    assert {(2, 2), (3, 5), (5, 3), (8, 8)} <= _suite_shapes("suite.toml")


def test_the_large_suite_holds_10x10_and_15x15_plants_named_past_9():
    assert _suite_shapes("large.toml") == {(10, 10), (15, 15)}


def _plant_table(path):
    import tomllib

    return tomllib.loads(Path(path).read_text())["plant"]


def _plant_seed(path):
    return _plant_table(path)["seed"]


def _plant_options(path):
    t = _plant_table(path)
    skip = {"generator", "seed", "outputs", "inputs"}
    return {k: tuple(v) if isinstance(v, list) else v for k, v in t.items() if k not in skip}


def test_suite_naming_a_missing_plant_is_one_line_error(tmp_path):
    (tmp_path / "a.toml").write_text("x = 1\n")
    f = tmp_path / "suite.toml"
    f.write_text('[[plant]]\nname = "a"\nnominal = "a.toml"\nmismatch = "gone.toml"\n')
    with pytest.raises(ScenarioError, match=r"plant 'a': mismatch = 'gone.toml' is not a file") as info:
        load_suite(f)
    assert "\n" not in str(info.value)
    f.write_text('[[plant]]\nname = "a"\nnominal = "a.toml"\n')
    with pytest.raises(ScenarioError, match=r"plant 1: mismatch must be a non-empty string"):
        load_suite(f)


def test_cli_bad_plant_exits_2_without_traceback(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text(
        'seed = 1\n[plant]\ngenerator = "random"\nseed = 1\noutputs = 2\ninputs = 2\ncondition = [0, 1]\n'
    )
    p = subprocess.run(
        [sys.executable, "-m", "mpm_testbed", "run", str(f)], capture_output=True, text=True, timeout=120
    )
    assert p.returncode == 2
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert "[plant] condition = [0, 1]; give finite low <= high with low >= 1" in p.stderr
