"""identify.foptd: the prediction-error fit of FOPTD channels.

Checks against what is known independently of the code under test: the simulator's exact
zero-order-hold discretisation (sim.FOPTDModel.markov) for the channel response, the true plant for
the fitted parameters, and the spread over independent records for the standard errors.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from plants import PI, foptd_channels, two_by_two
from records import closed_loop_record

from mpm_testbed import identify, sim
from mpm_testbed.identify import IdentifyError, InsufficientExcitation, foptd
from mpm_testbed.identify.foptd_channel import foptd_impulse

LAGS = 40


def structure(model: sim.FOPTDModel, **change) -> dict:
    ts = model.sample_time
    out = {
        "gain": np.array(model.gain, dtype=float),
        "time_constant": np.array(model.time_constant, dtype=float) / ts,
        "delay": np.array(model.delay, dtype=float) / ts,
    }
    for k, v in change.items():
        out[k] = v
    return out


@settings(max_examples=40, deadline=None)
@given(foptd_channels(max_delay=6, Ts=1.0))
def test_the_channel_response_is_the_simulators_exact_discretisation(model):
    h = foptd_impulse(
        LAGS, float(model.gain[0, 0]), float(model.time_constant[0, 0]), float(model.delay[0, 0])
    )
    np.testing.assert_allclose(h, model.markov(LAGS)[:, 0, 0], rtol=1e-10, atol=1e-12)


def test_a_delay_between_samples_interpolates_the_neighbouring_whole_delays():
    # at theta = d + f the response is continuous in theta: f -> 0 and f -> 1 meet the whole delays
    k, t = 2.0, 5.0
    for d in (0, 3):
        np.testing.assert_allclose(
            foptd_impulse(LAGS, k, t, d + 1e-9), foptd_impulse(LAGS, k, t, d), atol=1e-8
        )
        np.testing.assert_allclose(
            foptd_impulse(LAGS, k, t, d + 1 - 1e-9), foptd_impulse(LAGS, k, t, d + 1), atol=1e-8
        )
    # and the area (the DC gain) does not depend on the delay
    assert foptd_impulse(400, k, t, 2.4).sum() == pytest.approx(k, rel=1e-6)


def test_noise_free_closed_loop_data_give_the_plant_from_a_wrong_start():
    plant = two_by_two(with_zero=False)
    res = closed_loop_record(plant, PI(), 1500, seed=3, disturbance_std=0.0, noise_std=0.0)
    start = structure(plant)
    start["gain"] = start["gain"] * 1.2
    start["time_constant"] = start["time_constant"] * 0.8
    start["delay"] = start["delay"] + np.array([[0.4, -0.6], [0.5, 0.7]])
    est = foptd(res.r, res.u, res.y, lags=LAGS, **start)
    np.testing.assert_allclose(est.info["gain"], plant.gain, rtol=1e-4)
    np.testing.assert_allclose(est.info["time_constant"], plant.time_constant, rtol=1e-4)
    np.testing.assert_allclose(est.info["delay"], plant.delay, atol=1e-3)
    np.testing.assert_allclose(est.h, plant.markov(LAGS), atol=1e-4 * np.abs(plant.markov(LAGS)).max())


def test_a_changed_plant_is_found_from_the_models_structure_under_noise():
    plant = two_by_two(with_zero=False)
    model = sim.FOPTDModel(
        gain=[[1.5, -0.8], [0.6, 2.0 / 1.3]],
        time_constant=[[4.0 / 1.6, 7.0], [3.0, 2.5]],
        delay=[[0.0, 2.0], [0.0, 4.0]],
    )
    res = closed_loop_record(plant, PI(), 3000, seed=5)
    est = foptd(res.r, res.u, res.y, lags=LAGS, **structure(model))
    # each changed parameter moves most of the way from the model's value to the plant's (a coloured
    # disturbance of about twice the noise leaves a few per cent of scatter)
    for got, want, start in (
        (est.info["gain"][1, 1], 2.0, 2.0 / 1.3),
        (est.info["time_constant"][0, 0], 4.0, 2.5),
        (est.info["delay"][1, 0], 1.0, 0.0),
    ):
        assert abs(got - want) < 0.3 * abs(start - want)
    assert all(est.info["converged"])


def test_a_change_beyond_the_restart_widths_is_kept():
    # p11's time constant 8 times the model's (log ratio 2.1 prior widths): the fit ends far from the
    # start, the restart from the model's value finds a lower likelihood there, and the change stays
    plant = two_by_two(with_zero=False)
    model = sim.FOPTDModel(
        gain=plant.gain, time_constant=[[4.0 / 8.0, 7.0], [3.0, 2.5]], delay=plant.delay, sample_time=1.0
    )
    res = closed_loop_record(plant, PI(), 3000, seed=5)
    est = foptd(res.r, res.u, res.y, lags=LAGS, **structure(model))
    assert np.log(est.info["time_constant"][0, 0] / 0.5) > 2.0  # beyond RESET_WIDTHS of the start
    assert est.info["time_constant"][0, 0] == pytest.approx(4.0, rel=0.15)


def test_dead_times_shorter_than_the_models_are_found_from_the_data_start():
    # every dead time of the model 2 samples longer than the plant's: from the model's start alone the
    # fit keeps p12's old dead time on seed 2 (the noise model predicts the misfit one step ahead); the
    # start read off the data (the VARX estimate's nearest FOPTD) finds every channel
    plant = two_by_two(with_zero=False)
    start = structure(plant)
    start["delay"] = start["delay"] + 2.0
    res = closed_loop_record(plant, PI(), 3000, seed=2)
    model_only = foptd(res.r, res.u, res.y, lags=LAGS, data_start=False, **start)
    assert np.max(np.abs(model_only.info["delay"] - plant.delay)) > 0.5
    assert model_only.info["start"] == "model" and model_only.info["data_start"] == "off"
    for seed in range(3):
        res = closed_loop_record(plant, PI(), 3000, seed=seed)
        est = foptd(res.r, res.u, res.y, lags=LAGS, **start)
        np.testing.assert_allclose(est.info["delay"], plant.delay, atol=0.25)
        np.testing.assert_allclose(est.info["gain"], plant.gain, rtol=0.1)
    assert est.info["data_start"] == "fitted"
    # from the plant's own structure there is no other basin: the second fit is skipped
    nominal = foptd(res.r, res.u, res.y, lags=LAGS, **structure(plant))
    assert nominal.info["data_start"] == "skipped" and nominal.info["start"] == "model"


@pytest.mark.parametrize(("k", "t", "d"), [(2.0, 5.0, 3), (-0.7, 30.0, 0), (1.0, 0.7, 12)])
def test_the_data_start_of_a_channel_is_its_nearest_foptd(k, t, d):
    from mpm_testbed.identify._foptd_start import _TC_GRID, channel_start

    h = foptd_impulse(LAGS, k, t, float(d))
    gain, tc, delay, explained = channel_start(h, None, LAGS - 2)
    assert explained == np.inf  # no standard errors: no scale to say how far it stands out
    step = _TC_GRID[1] / _TC_GRID[0]  # the grid's ratio: the start lands within one step of the truth
    assert delay == d
    assert 1 / step < tc / t < step
    assert gain == pytest.approx(k, rel=0.25)
    # weights by the standard errors: coefficients known 100 times better dominate the fit
    se = np.full(LAGS, 1.0)
    se[d : d + 10] = 0.01
    noisy = h + np.where(se == 1.0, 0.3 * np.cos(np.arange(LAGS)), 0.0)
    assert channel_start(noisy, se, LAGS - 2)[2] == d


def test_standard_errors_match_the_spread_over_independent_records():
    plant = two_by_two(with_zero=False)
    h0 = plant.markov(LAGS)
    z, se = [], []
    for seed in range(12):
        res = closed_loop_record(plant, PI(), 2000, seed=100 + seed)
        est = foptd(res.r, res.u, res.y, lags=LAGS, **structure(plant))
        z.append(est.h - h0)
        se.append(est.stderr)
    spread = np.std(np.array(z), axis=0, ddof=1)
    typical = np.median(np.array(se), axis=0)
    peak = np.abs(h0) > 0.2 * np.abs(h0).max(axis=0)  # coefficients well inside the responses
    ratio = spread[peak] / typical[peak]
    # 12 records estimate a spread to about 20 %; the linearised error must be of that size
    assert 0.5 < np.median(ratio) < 1.6


def test_an_absent_channel_that_appeared_is_fitted_with_its_own_dynamics():
    plant = two_by_two(with_zero=False)  # p21: gain 0.6, T 3, delay 1
    res = closed_loop_record(plant, PI(), 3000, seed=7)
    start = structure(plant)
    start["gain"][1, 0] = 0.0
    est = foptd(res.r, res.u, res.y, lags=LAGS, **start)
    dc = est.h[:, 1, 0].sum()
    assert abs(dc) > 5 * est.stderr[:, 1, 0].sum() / np.sqrt(LAGS)
    # it starts at gain 0 on its output's typical dynamics (T 2.5, delay 4); fitted like a present
    # channel, it comes to the plant's (a gain-only fit on those dynamics gave 0.2-0.9)
    assert est.info["gain"][1, 0] == pytest.approx(0.6, rel=0.15)
    assert est.info["delay"][1, 0] == pytest.approx(1.0, abs=0.5)
    assert est.info["time_constant"][1, 0] == pytest.approx(3.0, rel=0.5)
    # the other channels are not bent by it
    np.testing.assert_allclose(est.info["gain"][[0, 0, 1], [0, 1, 1]], [1.5, -0.8, 2.0], rtol=0.1)
    # an absent channel that stayed absent is near zero
    res0 = closed_loop_record(two_by_two(with_zero=True), PI(), 3000, seed=7)
    est0 = foptd(res0.r, res0.u, res0.y, lags=LAGS, **start)
    assert abs(est0.info["gain"][1, 0]) < 0.1


def test_the_method_is_registered_under_its_name():
    assert identify.resolve("foptd") is foptd


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"gain": None}, "option gain is missing"),
        ({"time_constant": np.ones((3, 2))}, "time_constant has shape (3, 2)"),
        ({"delay": np.array([[0.0, -1.0], [1.0, 4.0]])}, "delay has negative entries"),
        ({"gain": np.array([[1.0, np.nan], [0.0, 1.0]])}, "gain has NaN"),
        ({"noise_order": 0}, "noise_order = 0"),
        ({"max_delay": -1}, "max_delay = -1"),
        ({"data_start": "yes"}, "data_start = 'yes'"),
    ],
)
def test_bad_structure_is_a_one_line_error_naming_the_option(change, needle):
    plant = two_by_two(with_zero=False)
    res = closed_loop_record(plant, PI(), 600, seed=1)
    kw = structure(plant)
    kw.update(change)
    kw = {k: v for k, v in kw.items() if v is not None}
    with pytest.raises(IdentifyError) as exc:
        foptd(res.r, res.u, res.y, lags=LAGS, **kw)
    assert needle in str(exc.value) and "\n" not in str(exc.value)


def test_measured_disturbances_and_short_records_are_refused():
    plant = two_by_two(with_zero=False)
    res = closed_loop_record(plant, PI(), 600, seed=1)
    with pytest.raises(IdentifyError, match="measured disturbances are not supported"):
        foptd(res.r, res.u, res.y, lags=LAGS, measured=res.u[:, :1], **structure(plant))
    with pytest.raises(InsufficientExcitation, match="noise_order = 60 is too high for 600 samples"):
        foptd(res.r, res.u, res.y, lags=LAGS, noise_order=60, **structure(plant))
    with pytest.raises(InsufficientExcitation, match="too few"):
        foptd(res.r[:30], res.u[:30], res.y[:30], lags=LAGS, **structure(plant))


def test_the_callers_arrays_are_untouched():
    plant = two_by_two(with_zero=False)
    res = closed_loop_record(plant, PI(), 800, seed=2)
    u, y, kw = res.u.copy(), res.y.copy(), structure(plant)
    before = {k: v.copy() for k, v in kw.items()}
    foptd(res.r, u, y, lags=LAGS, **kw)
    np.testing.assert_array_equal(u, res.u)
    np.testing.assert_array_equal(y, res.y)
    for k, v in kw.items():
        np.testing.assert_array_equal(v, before[k])
