"""Scenario files: the shipped ones load with the paper's mismatches; bad ones fail with one clear line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]
PAPER = json.loads((Path(__file__).parents[1] / "data" / "paper_tables.json").read_text())
CH = ["p11", "p12", "p21", "p22"]


@pytest.mark.parametrize("k", range(1, 9), ids=[f"table{k}" for k in range(1, 9)])
def test_table_files_inject_the_papers_mismatches(k):
    scn = load_scenario(ROOT / "scenarios" / "paper" / f"table{k}.toml")
    m = PAPER["tables"][str(k)]["mismatch"]
    base = scn.model
    # gains and time constants of the plant are the model's scaled by the table's relative changes
    np.testing.assert_allclose(scn.plant.gain.ravel(), base.gain.ravel() * (1 + np.array(m["gain"])))
    np.testing.assert_allclose(
        scn.plant.time_constant.ravel(), base.time_constant.ravel() * (1 + np.array(m["time_constant"]))
    )
    # the paper's 33.33 % of a 3-minute delay is one whole sample
    want_shift = np.rint(np.array(m["delay"]) * base.delay_samples.ravel()).astype(int)
    assert scn.delay_shift.ravel().tolist() == want_shift.tolist()
    assert scn.samples == 3000 and scn.model.sample_time == 1.0
    np.testing.assert_allclose(scn.noise_std, [0.032, 0.032])
    assert scn.model.input_names == ("R", "S") and scn.model.output_names == ("yT", "yB")


def test_wood_berry_file_is_eq_20():
    scn = load_scenario(ROOT / "scenarios" / "wood_berry.toml")
    np.testing.assert_allclose(scn.model.gain, [[12.8, -18.9], [6.6, -19.4]])
    np.testing.assert_allclose(scn.model.time_constant, [[16.7, 21.0], [10.9, 14.4]])
    np.testing.assert_allclose(scn.model.delay, [[1, 3], [7, 3]])
    np.testing.assert_allclose(scn.disturbance_model.gain, [[-3.8], [4.9]])
    np.testing.assert_allclose(scn.disturbance_model.delay, [[8], [3]])
    assert np.array_equal(scn.plant.gain, scn.model.gain)


BASE = """
seed = 3
samples = 500
[model]
gain = [[1.0, 0.5], [0.2, 2.0]]
time_constant = [[5.0, 4.0], [3.0, 6.0]]
delay = [[1.0, 0.0], [2.0, 1.0]]
[setpoints]
kind = "random_steps"
amplitude = 1.0
dwell = [10, 20]
[identification]
lags = 40
"""


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_minimal_file_and_extends(tmp_path):
    _write(tmp_path, BASE, "base.toml")
    p = _write(tmp_path, 'extends = "base.toml"\nseed = 9\n[mismatch]\np12 = { delay_samples = 2 }\n')
    scn = load_scenario(p)
    assert scn.seed == 9 and scn.samples == 500 and scn.name == "s"
    assert scn.delay_shift.tolist() == [[0, 2], [0, 0]]


def test_matrix_and_channel_mismatch_forms_agree(tmp_path):
    a = load_scenario(_write(tmp_path, BASE + "[mismatch]\ngain = [[0.2, 0.0], [0.0, -0.1]]\n", "a.toml"))
    b = load_scenario(
        _write(tmp_path, BASE + "[mismatch]\np11 = {gain = 0.2}\np22 = {gain = -0.1}\n", "b.toml")
    )
    np.testing.assert_allclose(a.plant.gain, b.plant.gain)
    np.testing.assert_allclose(a.plant.gain, [[1.2, 0.5], [0.2, 1.8]])


BAD = [
    ("unknown-top", BASE + "colour = 1\n", r"unknown key 'colour'"),
    ("unknown-model", BASE.replace("[model]", "[model]\ngains = 1"), r"\[model\]: unknown key 'gains'"),
    ("negative-tc", BASE.replace("[[5.0, 4.0]", "[[-5.0, 4.0]"), r"time_constant of p11 = -5.0"),
    ("fractional-delay", BASE.replace("[[1.0, 0.0]", "[[1.5, 0.0]"), r"delay of p11 = 1.5 is not a whole"),
    ("shape", BASE.replace("[[5.0, 4.0], [3.0, 6.0]]", "[[5.0, 4.0]]"), r"time_constant: has shape"),
    ("bad-kind", BASE.replace('"random_steps"', '"sine"'), r"kind = 'sine'"),
    ("missing-dwell", BASE.replace("dwell = [10, 20]", ""), r"needs key 'dwell'"),
    ("bad-channel", BASE + "[mismatch]\np31 = {gain = 0.1}\n", r"unknown key 'p31'"),
    ("bad-param", BASE + "[mismatch]\np11 = {gian = 0.1}\n", r"\[mismatch\]\.p11: unknown key 'gian'"),
    ("twice", BASE + "[mismatch]\ngain = 0.1\np11 = {gain = 0.1}\n", r"gain of p11 given twice"),
    ("frac-delay-change", BASE + "[mismatch]\np11 = {delay = 0.3}\n", r"delay change of p11"),
    ("tc-to-zero", BASE + "[mismatch]\np11 = {time_constant = -1.0}\n", r"would make T <= 0"),
    ("samples", BASE.replace("samples = 500", "samples = 0"), r"samples = 0"),
    ("seed", BASE.replace("seed = 3", "seed = -1"), r"seed: expected a whole number >= 0"),
    ("lags", BASE.replace("lags = 40", "lags = 400"), r"lags = 400"),
    ("method", BASE + 'method = "magic"\n', r"unknown method 'magic'"),
    ("noise", BASE + "[noise]\nstd = -1\n", r"\[noise\] std = -1; give a finite number >= 0$"),
    ("baseline", BASE + '[diagnosis]\nbaseline = "yesterday"\n', r"baseline = 'yesterday'"),
    ("tolerance", BASE + "[diagnosis]\ntolerance = {gain = 2.0}\n", r"tolerance gain = 2.0"),
    ("tolerance-key", BASE + "[diagnosis]\ntolerance = {gainn = 0.1}\n", r"unknown key 'gainn'"),
    ("mpc-key", BASE + "[mpc]\nhorizon = 3\n", r"\[mpc\]: unknown key 'horizon'"),
    ("not-toml", "this is = = not toml", r"invalid TOML"),
    ("empty", "", r"empty scenario file"),
    ("no-model", "seed = 1\n", r"missing the \[model\] table"),
    (
        "model-not-table",
        BASE.replace("[model]", "model = 3\n[modelx]"),
        r"unknown key 'modelx'|expected a table",
    ),
]


@pytest.mark.parametrize("text,pattern", [(t, p) for _, t, p in BAD], ids=[i for i, _, _ in BAD])
def test_bad_files_raise_one_line(tmp_path, text, pattern):
    with pytest.raises(ScenarioError, match=pattern) as info:
        load_scenario(_write(tmp_path, text))
    assert "\n" not in str(info.value)


def test_missing_file_and_extends_cycle(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "nope.toml")
    _write(tmp_path, 'extends = "b.toml"\n', "a.toml")
    _write(tmp_path, 'extends = "a.toml"\n', "b.toml")
    with pytest.raises(ScenarioError, match="forms a cycle"):
        load_scenario(tmp_path / "a.toml")


def test_binary_junk(tmp_path):
    p = tmp_path / "junk.toml"
    p.write_bytes(bytes(range(256)))
    with pytest.raises(ScenarioError, match=r"not a UTF-8 text file|invalid TOML"):
        load_scenario(p)


DIST = """
[disturbance]
inputs = ["F"]
gain = [[1.0], [1.0]]
time_constant = [[5.0], [5.0]]
delay = [[1.0], [1.0]]
"""
STEPS = 'kind = "random_steps"\namplitude = 1.0\ndwell = [10, 20]'

# Everything a scenario file can get wrong is found when it is loaded, not when it is simulated.
LOAD_ERRORS = [
    ("model-bool", BASE.replace("gain = [[1.0, 0.5]", "gain = [[true, 0.5]"), r"\[model\] gain = true"),
    ("mismatch-bool", BASE + "[mismatch]\ngain = true\n", r"\[mismatch\] gain = true; give a number"),
    ("channel-bool", BASE + "[mismatch]\np11 = {gain = true}\n", r"p11: gain must be a number, got True"),
    ("noise-bool", BASE + "[noise]\nstd = true\n", r"\[noise\] std = true; give a number, not true/false$"),
    ("noise-nan", BASE + "[noise]\nstd = nan\n", r"\[noise\] std = nan; give a finite number >= 0$"),
    ("noise-inf-item", BASE + "[noise]\nstd = [0.1, inf]\n", r"\[noise\] std\[1\] = inf; give a finite"),
    ("samples-bool", BASE.replace("samples = 500", "samples = true"), r"samples = true; give a whole number"),
    ("lags-bool", BASE.replace("lags = 40", "lags = true"), r"lags = True; give a whole number"),
    ("mpc-bool", BASE + "[mpc]\nu_max = true\n", r"\[mpc\] u_max = true; give a number"),
    (
        "amplitude-bool",
        BASE.replace("amplitude = 1.0", "amplitude = true"),
        r"\[setpoints\] \(kind 'random_steps'\) amplitude = true; give a number, not true/false$",
    ),
    ("amplitude-nan", BASE.replace("amplitude = 1.0", "amplitude = nan"), r"amplitude = nan; give a finite"),
    ("amplitude-neg", BASE.replace("amplitude = 1.0", "amplitude = -1.0"), r"amplitude = -1.0; .* >= 0$"),
    (
        "amplitude-count",
        BASE.replace("amplitude = 1.0", "amplitude = [1.0, 1.0, 1.0]"),
        r"^\S+: \[setpoints\]: amplitude",
    ),
    ("dwell-inf", BASE.replace("dwell = [10, 20]", "dwell = [10, inf]"), r"dwell\[1\] = inf; give a whole"),
    (
        "dwell-order",
        BASE.replace("dwell = [10, 20]", "dwell = [20, 10]"),
        r"dwell = \[20, 10\]; .*min <= max",
    ),
    (
        "dwell-zero",
        BASE.replace("dwell = [10, 20]", "dwell = [0, 20]"),
        r"dwell\[0\] = 0; give a whole number",
    ),
    (
        "prbs-clock",
        BASE.replace(STEPS, 'kind = "prbs"\namplitude = 1.0\nclock = 0'),
        r"\(kind 'prbs'\) clock = 0; give a whole number of samples >= 1$",
    ),
    (
        "disturbance-nan",
        BASE + DIST + 'signal = {kind = "random_steps", amplitude = nan, dwell = [10, 20]}\n',
        r"\[disturbance.signal\] \(kind 'random_steps'\) amplitude = nan; give a finite number >= 0$",
    ),
    (
        "disturbance-std",
        BASE + DIST + 'signal = {kind = "white", std = -0.1}\n',
        r"\[disturbance.signal\] \(kind 'white'\) std = -0.1; give a finite number >= 0$",
    ),
    (
        "disturbance-given-short",
        BASE + DIST + 'signal = {kind = "given", values = [1.0, 2.0]}\n',
        r"\[disturbance.signal\]: values: 2 samples given, 500 needed$",
    ),
    (
        "delay-samples-1e9",
        BASE + "[mismatch]\ndelay_samples = 1000000000\n",
        r"\[mismatch\] delay: the plant's state space \(2000000007 states\) would need a"
        r" 2000000007 x 2000000007 array \(2.98e\+10 GiB\); the limit is 1 GiB$",
    ),
    (
        "delay-samples-1e20",
        BASE + "[mismatch]\ndelay_samples = 99999999999999999999\n",
        r"\[mismatch\] delay: the plant's state space \(2\d{20} states\) would need a .* GiB\)",
    ),
    (
        "model-delay-1e5",
        BASE.replace("[[1.0, 0.0], [2.0, 1.0]]", "[[100000.0, 0.0], [2.0, 1.0]]"),
        r"\[model\] delay: the model's state space \(100005 states\) would need a 100005 x 100005 array"
        r" \(74.5 GiB\)",
    ),
    (
        "horizon-1e8",
        BASE + "[mpc]\nprediction_horizon = 100000000\n",
        r"\[mpc\] prediction_horizon: prediction_horizon = 100000000 \(200000000 predicted outputs\)"
        r" would need a 200000000 x 200000000 array",
    ),
]


@pytest.mark.parametrize(
    "text,pattern", [(t, p) for _, t, p in LOAD_ERRORS], ids=[i for i, _, _ in LOAD_ERRORS]
)
def test_load_refuses_with_one_line(tmp_path, text, pattern):
    with pytest.raises(ScenarioError, match=pattern) as info:
        load_scenario(_write(tmp_path, text))
    assert "\n" not in str(info.value)


def test_a_file_that_extends_without_a_name_takes_its_own(tmp_path):
    _write(tmp_path, 'name = "parent"\n' + BASE, "base.toml")
    child = _write(tmp_path, 'extends = "base.toml"\nseed = 9\n', "child.toml")
    named = _write(tmp_path, 'extends = "base.toml"\nname = "mine"\n', "named.toml")
    grandchild = _write(tmp_path, 'extends = "named.toml"\n', "grandchild.toml")
    assert load_scenario(tmp_path / "base.toml").name == "parent"
    assert load_scenario(child).name == "child"
    assert load_scenario(named).name == "mine"
    assert load_scenario(grandchild).name == "grandchild"


def test_settings_are_typed_once_loaded(tmp_path):
    from mpm_testbed import diagnose
    from mpm_testbed.mpc import MPCSettings
    from mpm_testbed.scenarios import ParameterChange

    text = (
        BASE
        + "[mpc]\nprediction_horizon = 25\n[diagnosis]\nthresholds = {eta = 0.2}\ntolerance = {gain = 0.05}\n"
    )
    scn = load_scenario(_write(tmp_path, text))
    assert scn.mpc == MPCSettings(prediction_horizon=25)
    assert scn.thresholds == diagnose.Thresholds(eta=0.2)
    assert scn.tolerance == ParameterChange(gain=0.05, time_constant=0.25, delay=1)
