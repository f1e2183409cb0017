"""The structured estimator (method "foptd") through scenarios: it gets the control model's structure,
finds injected changes against its own measured noise floor, and is refused where the model has no
FOPTD structure to refit."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mpm_testbed import sim
from mpm_testbed.scenarios import ScenarioError, load_scenario, run_scenario
from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.run import estimate_markov, simulate_record

ROOT = Path(__file__).resolve().parents[2]
SUITE = ROOT / "scenarios" / "suite"
SOPTD = ROOT / "scenarios" / "models" / "soptd3.toml"


def test_the_estimate_starts_from_the_control_model_and_reaches_the_plant():
    scn = load_scenario(SUITE / "s01_2x2_easy_mismatch.toml").with_overrides(method="foptd")
    rec = simulate_record(scn, 4)
    est = estimate_markov(scn, rec, "foptd")
    plant, model = scn.plant, scn.model
    # p11's gain was raised 30 % and p12's time constant 60 %: the fit lands on the plant's values
    assert est.info["gain"][0, 0] == pytest.approx(plant.gain[0, 0], rel=0.05)
    assert est.info["time_constant"][0, 1] == pytest.approx(plant.time_constant[0, 1], rel=0.1)
    assert abs(est.info["gain"][0, 0] - model.gain[0, 0]) > 0.2 * abs(model.gain[0, 0])
    h = plant.markov(scn.lags)
    np.testing.assert_allclose(est.h, h, atol=0.05 * np.abs(h).max())


def test_a_weak_channel_collapsed_by_its_changed_neighbours_is_refitted_from_its_start():
    # s09's mismatch record 7: the passes over the outputs, with six channels changed around it, left the
    # unchanged weak p34 (gain 0.48, T 15, delay 6) at gain -0.03, T 0.6, a confident "gain decreased";
    # refitted from its own start it returns to the plant's values
    scn = load_scenario(SUITE / "s09_4x4_mismatch.toml")
    assert scn.method == "foptd"
    rec = simulate_record(scn, np.random.SeedSequence(1, spawn_key=(7,)))
    est = estimate_markov(scn, rec, "foptd")
    assert est.info["gain"][2, 3] == pytest.approx(scn.plant.gain[2, 3], rel=0.15)
    assert est.info["time_constant"][2, 3] == pytest.approx(scn.plant.time_constant[2, 3], rel=0.25)


def _s09_with(gain=(), delay=()):
    """s09's nominal scenario on a plant with channels ``(i, j, K, T, d)`` added and ``(i, j, shift)``
    dead times moved (samples; sample time 1)."""
    scn = load_scenario(SUITE / "s09_4x4.toml")
    m = scn.model
    K, T, d = (np.array(a, dtype=float) for a in (m.gain, m.time_constant, m.delay))
    for i, j, k, t, th in gain:
        K[i, j], T[i, j], d[i, j] = k, t, th
    for i, j, shift in delay:
        d[i, j] += shift
    return dataclasses.replace(scn, plant=sim.FOPTDModel(K, T, d, m.sample_time))


@pytest.mark.filterwarnings("ignore::mpm_testbed.EstimateWarning")  # inputs at a bound a quarter of the time
def test_strong_dead_times_shortened_by_two_samples_are_fitted_where_the_plant_has_them():
    # p24, p31 and p41 (gains 22-37) two samples shorter than the model's: from the model's start the fit
    # kept the model's dead times and bent the gains (p24's flipped sign); from the data's start alone a
    # weak channel of this record went 25 times its gain; settled, every channel is at the plant's
    scn = _s09_with(delay=[(1, 3, -2.0), (2, 0, -2.0), (3, 0, -2.0)])
    rec = simulate_record(scn, np.random.SeedSequence(1, spawn_key=(4,)))
    est = estimate_markov(scn, rec, "foptd")
    plant = scn.plant
    on = np.array(plant.gain) != 0
    np.testing.assert_allclose(est.info["delay"][on], np.array(plant.delay)[on], atol=0.3)
    np.testing.assert_allclose(est.info["gain"][on], np.array(plant.gain)[on], rtol=0.1)
    assert np.all(np.abs(est.info["gain"][~on]) < 0.1)
    model_only = estimate_markov(
        dataclasses.replace(scn, identification_options={"data_start": False}), rec, "foptd"
    )
    assert np.max(np.abs(model_only.info["delay"][on] - np.array(plant.delay)[on])) > 1.0


def test_a_channel_absent_from_the_model_that_appears_is_fitted_and_bends_no_other():
    # p23 appears with gain -10.9, T 11.7 and dead time 7, where the output's typical dynamics the fit
    # starts it on have dead time 0 (and p11 with 5.3, 15, 1): fitted with a gain alone on those
    # dynamics, its misfit bent p33, p34, p42 and p43 in most records
    scn = _s09_with(gain=[(1, 2, -10.87, 11.7, 7.0), (0, 0, 5.29, 15.0, 1.0)])
    rec = simulate_record(scn, np.random.SeedSequence(1, spawn_key=(0,)))
    est = estimate_markov(scn, rec, "foptd")
    K = np.array(scn.plant.gain)
    np.testing.assert_allclose(est.info["gain"], K, rtol=0.1)
    np.testing.assert_allclose(est.info["delay"][[1, 0], [2, 0]], [7.0, 1.0], atol=0.5)


@pytest.mark.filterwarnings("ignore::mpm_testbed.EstimateWarning")  # the MPC holds an input at a bound
def test_a_run_finds_the_injected_changes_against_its_floor():
    scn = load_scenario(SUITE / "s01_2x2_easy_mismatch.toml").with_overrides(method="foptd", null_runs=10)
    res = run_scenario(scn, baseline_seed=7)
    assert res.diagnosis.conclusions() == {"p11": ["gain"], "p12": ["time_constant"], "p22": ["delay"]}


def test_a_model_without_foptd_structure_is_refused_in_one_line(tmp_path, capsys):
    scn = load_scenario(SOPTD)
    with pytest.raises(ScenarioError, match=r"--method = 'foptd' refits FOPTD channels") as exc:
        scn.with_overrides(method="foptd")
    assert "\n" not in str(exc.value)
    rc = main(["run", str(SOPTD), "--method", "foptd"])
    err = capsys.readouterr().err
    assert rc == 2 and "needs an FOPTD model" in err and "Traceback" not in err
    bad = tmp_path / "bad.toml"
    bad.write_text(f'extends = "{SOPTD.as_posix()}"\n[identification]\nmethod = "foptd"\n')
    with pytest.raises(ScenarioError, match=r"\[identification\] method = 'foptd' refits FOPTD channels"):
        load_scenario(bad)


def test_the_default_is_foptd_for_fopdt_models_up_to_the_size_limit_and_kernel_otherwise(tmp_path):
    from mpm_testbed import sim
    from mpm_testbed.scenarios.methods import FOPTD_DEFAULT_CHANNELS, default_method

    assert load_scenario(SUITE / "s04_3x2.toml").method == "foptd"  # names no method
    assert load_scenario(ROOT / "scenarios" / "paper" / "table2.toml").method == "kernel"  # names kernel
    assert load_scenario(SOPTD).method == "kernel"  # other channel kinds: nothing to refit

    def square(n, zeros=0):
        gain = np.ones((n, n))
        gain.flat[:zeros] = 0.0
        return sim.FOPTDModel(gain=gain, time_constant=np.full((n, n), 5.0), delay=np.zeros((n, n)))

    n = int(np.ceil(np.sqrt(FOPTD_DEFAULT_CHANNELS + 1)))
    extra = n * n - FOPTD_DEFAULT_CHANNELS  # zeros that leave exactly the limit present
    assert default_method(square(n, zeros=extra)) == "foptd"
    assert default_method(square(n, zeros=extra - 1)) == "kernel"  # one present channel more


def test_a_model_file_with_measured_disturbances_defaults_to_kernel_and_refuses_foptd():
    from mpm_testbed.scenarios.recorded.model_file import model_file_from_dict

    doc = {
        "model": {
            "gain": [[1.0]],
            "time_constant": [[5.0]],
            "delay": [[1.0]],
            "inputs": ["u"],
            "outputs": ["y"],
        },
        "columns": {"setpoints": ["r"], "inputs": ["u"], "outputs": ["y"]},
    }
    assert model_file_from_dict(doc).method == "foptd"
    doc["columns"]["measured"] = ["F"]
    mf = model_file_from_dict(doc)
    assert mf.method == "kernel"
    with pytest.raises(ScenarioError, match="measured disturbances"):
        mf.with_method("foptd")
    with pytest.raises(ScenarioError, match=r"\[identification\] method = 'foptd' does not take measured"):
        model_file_from_dict({**doc, "identification": {"method": "foptd"}})
