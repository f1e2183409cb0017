"""FOPTDModel: validation, exact ZOH Markov parameters, step response, perturbations.

Oracles: the closed form K (1 - a) a^(k-θ-1) evaluated with ``math`` scalars, and
python-control's own ``c2d`` + impulse response, never the code under test.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plants import foptd_channels, foptd_models, siso, two_by_two, wood_berry

from mpm_testbed.sim import FOPTDModel, ModelError, SimError, channel_name

FAST = settings(max_examples=40, deadline=None)


def closed_form(K: float, T: float, theta: int, Ts: float, N: int) -> np.ndarray:
    """Eq. (7) with the exact ZOH numerator, term by term in scalar arithmetic."""
    a = math.exp(-Ts / T)
    return np.array([0.0 if k <= theta else K * (1 - a) * a ** (k - theta - 1) for k in range(1, N + 1)])


def _cases(table):
    return [c[1:] for c in table]


def _ids(table):
    return [c[0] for c in table]


# --------------------------------------------------------------------------- construction
def test_attributes_are_read_only_copies():
    K = np.array([[1.0, 2.0]])
    m = FOPTDModel(K, [[3.0, 4.0]], [[0.0, 2.0]], sample_time=1.0)
    K[0, 0] = 99.0
    assert m.gain[0, 0] == 1.0
    with pytest.raises(ValueError, match="read-only"):
        m.gain[0, 0] = 5.0
    assert m.shape == (1, 2) and m.n_outputs == 1 and m.n_inputs == 2
    assert m.delay_samples.tolist() == [[0, 2]]
    assert m.input_names == ("u1", "u2") and m.output_names == ("y1",)
    assert m.channels == ["p11", "p12"]


def test_wood_berry_is_eq_20():
    wb = wood_berry()
    assert wb.gain.tolist() == [[12.8, -18.9], [6.6, -19.4]]
    assert wb.time_constant.tolist() == [[16.7, 21.0], [10.9, 14.4]]
    assert wb.delay_samples.tolist() == [[1, 3], [7, 3]]
    assert wb.channel_label(0, 1) == "p12 (S -> yT)"
    assert channel_name(1, 0) == "p21"


def test_zero_gain_is_no_channel():
    m = two_by_two(with_zero=True)  # p21 has gain 0
    h = m.markov(30)
    assert np.all(h[:, 1, 0] == 0.0)
    assert m.delay_samples[1, 0] == 0
    # an absent channel may carry T = 0 (it is ignored)
    FOPTDModel([[1.0, 0.0]], [[2.0, 0.0]], [[0.0, 0.0]])


def test_sample_time_tolerance_for_non_binary_steps():
    m = FOPTDModel([[1.0]], [[2.0]], [[0.3]], sample_time=0.1)  # 0.3 / 0.1 = 2.9999999999999996
    assert m.delay_samples[0, 0] == 3


BAD_MODELS = [
    ("gain_ragged", dict(gain=[[1.0, 2.0], [3.0]]), r"^gain: expected a numeric"),
    ("gain_1d", dict(gain=[1.0, 2.0]), r"^gain: expected an \(outputs, inputs\) matrix, got shape \(2,\)"),
    ("gain_empty", dict(gain=np.zeros((0, 2))), r"^gain: the model needs at least one output"),
    ("gain_nan", dict(gain=[[1.0, np.nan]]), r"^gain of p12 is nan; all entries must be finite"),
    ("gain_text", dict(gain=[["a"]]), r"^gain: expected a numeric"),
    ("T_shape", dict(time_constant=[[1.0]]), r"^time_constant: has shape \(1, 1\), expected \(1, 2\)"),
    ("T_inf", dict(time_constant=[[1.0, np.inf]]), r"^time_constant of p12 is inf; all entries must"),
    ("T_zero", dict(time_constant=[[1.0, 0.0]]), r"^time_constant of p12 = 0.0; it must be > 0 \(use gain 0"),
    ("T_negative", dict(time_constant=[[-2.0, 1.0]]), r"^time_constant of p11 = -2.0; it must be > 0"),
    ("delay_shape", dict(delay=[[1.0, 2.0, 3.0]]), r"^delay: has shape \(1, 3\), expected \(1, 2\)"),
    ("delay_nan", dict(delay=[[np.nan, 0.0]]), r"^delay of p11 is nan; all entries must be finite"),
    ("delay_negative", dict(delay=[[0.0, -1.0]]), r"^delay of p12 = -1.0; it must be >= 0"),
    (
        "delay_fractional",
        dict(delay=[[0.0, 2.5]]),
        r"^delay of p12 = 2.5 is not a whole number of samples \(sample_time = 1\); use a multiple",
    ),
    (
        "delay_nearly_whole",
        dict(delay=[[0.0, 2.0 + 1e-6]]),
        r"^delay of p12 = 2 is not a whole number of samples",
    ),
    ("Ts_zero", dict(sample_time=0.0), r"^sample_time = 0.0; it must be a finite number > 0"),
    ("Ts_negative", dict(sample_time=-1.0), r"^sample_time = -1.0; it must be a finite number > 0"),
    ("Ts_nan", dict(sample_time=float("nan")), r"^sample_time = nan; it must be a finite number > 0"),
    ("Ts_text", dict(sample_time="fast"), r"^sample_time: expected a number > 0, got 'fast'"),
    ("Ts_bool", dict(sample_time=True), r"^sample_time: expected a number > 0, got True"),
    ("Ts_huge", dict(sample_time=10**400), r"^sample_time: expected a number > 0, got 1000"),
    ("gain_huge", dict(gain=[[1.0, 10**400]]), r"^gain: expected a numeric \(outputs, inputs\) matrix, got"),
    ("inputs_count", dict(input_names=("R",)), r"^input_names: expected 2 non-empty strings, got \['R'\]"),
    ("inputs_string", dict(input_names="RS"), r"^input_names: expected a list of 2 names, got the single"),
    ("inputs_int", dict(input_names=3), r"^input_names: expected a list of 2 names, got 3"),
    ("inputs_dup", dict(input_names=("R", "R")), r"^input_names: names must be unique"),
    ("outputs_empty", dict(output_names=("",)), r"^output_names: expected 1 non-empty strings"),
]


@pytest.mark.parametrize(("changes", "message"), _cases(BAD_MODELS), ids=_ids(BAD_MODELS))
def test_model_validation(changes, message):
    args = dict(gain=[[1.0, 2.0]], time_constant=[[3.0, 4.0]], delay=[[0.0, 2.0]], sample_time=1.0)
    args.update(changes)
    with pytest.raises(ModelError, match=message) as err:
        FOPTDModel(**args)
    assert isinstance(err.value, SimError) and isinstance(err.value, ValueError)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("lags", [0, -3, 2.0, True, "5"], ids=str)
def test_markov_lags_validation(lags):
    with pytest.raises(ModelError, match=r"^lags = .*; it must be a whole number >= 1"):
        siso().markov(lags)
    with pytest.raises(ModelError, match=r"^lags = "):
        siso().step_response(lags)


# ------------------------------------------------------------------------ discretisation
def test_markov_matches_closed_form_by_hand():
    # K = 2, T = 5, θ = 1, Ts = 1: h1 = 0, h2 = 2 (1 - e^-0.2), h3 = h2 e^-0.2
    h = siso(2.0, 5.0, 1.0).markov(3)[:, 0, 0]
    b = 2.0 * (1.0 - math.exp(-0.2))
    np.testing.assert_allclose(h, [0.0, b, b * math.exp(-0.2)], rtol=1e-14)


@FAST
@given(foptd_models())
def test_markov_closed_form_every_channel(m):
    N = 25
    h = m.markov(N)
    assert h.shape == (N, *m.shape)
    for i in range(m.n_outputs):
        for j in range(m.n_inputs):
            K, T = m.gain[i, j], m.time_constant[i, j]
            if K == 0:
                assert np.all(h[:, i, j] == 0)
                continue
            theta = round(m.delay[i, j] / m.sample_time)
            np.testing.assert_allclose(h[:, i, j], closed_form(K, T, theta, m.sample_time, N), rtol=1e-12)


@FAST
@given(foptd_channels())
def test_markov_equals_python_control_impulse_response(m):
    K, T, Ts, theta = m.gain[0, 0], m.time_constant[0, 0], m.sample_time, int(m.delay_samples[0, 0])
    N = theta + 20
    g = control.c2d(control.tf([K], [T, 1.0]), Ts, method="zoh")
    u = np.zeros(N + 1)
    u[0] = 1.0  # unit pulse at k = 0 -> y[k] = h_k
    y = control.forced_response(g, T=np.arange(N + 1) * Ts, U=u).y[0]
    expected = np.concatenate([np.zeros(theta), y[1 : N + 1 - theta]])
    np.testing.assert_allclose(m.markov(N)[:, 0, 0], expected, rtol=1e-9, atol=1e-14 * abs(K))


@FAST
@given(foptd_channels())
def test_first_nonzero_markov_parameter_at_lag_theta_plus_one(m):
    theta = int(m.delay_samples[0, 0])
    h = m.markov(theta + 5)[:, 0, 0]
    nonzero = np.flatnonzero(h)
    assert nonzero[0] + 1 == theta + 1  # h[k-1] is lag k
    assert np.all(h[:theta] == 0)
    assert np.sign(h[theta]) == np.sign(m.gain[0, 0])


@FAST
@given(foptd_models(max_delay=5))
def test_markov_sum_approaches_gain(m):
    # the tail after N lags is K a^(N-θ); 40 time constants make it < 5e-18 K
    N = int(m.delay_samples.max() + math.ceil(40 * m.time_constant.max() / m.sample_time))
    h = m.markov(N)
    np.testing.assert_allclose(h.sum(axis=0), m.gain, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(m.steady_state_gain, m.gain, rtol=0)
    # the partial sums close in on K monotonically (no overshoot for first order)
    err = np.abs(np.cumsum(h, axis=0) - m.gain)
    assert np.all(np.diff(err, axis=0) <= 1e-12 * np.abs(m.gain).max())


@FAST
@given(foptd_models())
def test_step_response_is_cumulative_markov_and_closed_form(m):
    N = 30
    s = m.step_response(N)
    np.testing.assert_allclose(s, np.cumsum(m.markov(N), axis=0), rtol=1e-10, atol=1e-12)
    a = np.exp(-m.sample_time / np.where(m.gain != 0, m.time_constant, 1.0))
    k = np.arange(1, N + 1)[:, None, None]
    e = k - m.delay_samples
    expected = np.where(e >= 1, m.gain * (1 - a ** np.clip(e, 0, None)), 0.0)
    np.testing.assert_allclose(s, expected, rtol=1e-12, atol=1e-14)


def test_steady_state_gain_is_a_copy():
    m = wood_berry()
    g = m.steady_state_gain
    g[0, 0] = 0.0
    assert m.gain[0, 0] == 12.8


def test_pole():
    m = two_by_two()
    np.testing.assert_allclose(m.pole[0, 1], math.exp(-1 / 7.0), rtol=1e-15)
    assert m.pole[1, 0] == 0.0  # absent channel


# ---------------------------------------------------------------------------- perturbing
@FAST
@given(foptd_models(), st.floats(-0.9, 2.0))
def test_gain_change_scales_markov_exactly(m, g):
    p = m.perturbed(gain=g)
    np.testing.assert_allclose(p.markov(20), (1.0 + g) * m.markov(20), rtol=1e-13, atol=0)
    np.testing.assert_array_equal(p.time_constant, m.time_constant)
    np.testing.assert_array_equal(p.delay_samples, m.delay_samples)


@FAST
@given(foptd_models(), st.integers(0, 6))
def test_delay_change_in_samples_shifts_markov_exactly(m, shift):
    N = 30
    p = m.perturbed(delay_samples=shift)
    h, hp = m.markov(N), p.markov(N)
    np.testing.assert_array_equal(hp[:shift], 0.0)
    np.testing.assert_allclose(hp[shift:], h[: N - shift], rtol=1e-13, atol=0)


@FAST
@given(foptd_channels(max_delay=6).filter(lambda m: m.delay_samples[0, 0] > 0), st.integers(-6, 6))
def test_relative_delay_change_landing_on_whole_samples_shifts_markov(m, shift):
    theta = int(m.delay_samples[0, 0])
    if theta + shift < 0:
        with pytest.raises(ModelError, match=r"^delay change of p11 makes the delay -\d+ samples; it must"):
            m.perturbed(delay=shift / theta)
        return
    p = m.perturbed(delay=shift / theta)
    assert p.delay_samples[0, 0] == theta + shift
    N = 20
    h, hp = m.markov(N)[:, 0, 0], p.markov(N)[:, 0, 0]
    if shift >= 0:
        np.testing.assert_allclose(hp[shift:], h[: N - shift], rtol=1e-13)
    else:
        np.testing.assert_allclose(hp[: N + shift], h[-shift:], rtol=1e-13)


@FAST
@given(foptd_channels(), st.floats(-0.8, 3.0))
def test_time_constant_change_matches_closed_form(m, c):
    p = m.perturbed(time_constant=c)
    K, T, Ts, theta = m.gain[0, 0], m.time_constant[0, 0], m.sample_time, int(m.delay_samples[0, 0])
    np.testing.assert_allclose(p.markov(15)[:, 0, 0], closed_form(K, T * (1 + c), theta, Ts, 15), rtol=1e-12)


def test_paper_33_percent_delay_change_snaps_to_one_sample():
    wb = wood_berry()
    p = wb.perturbed(delay=[[0, 0.3333], [0, 0]])  # Table 4: p12's 3 min -> 4 min
    assert p.delay_samples.tolist() == [[1, 4], [7, 3]]
    assert p.delay[0, 1] == 4.0
    p = wb.perturbed(delay=[[0, 1 / 3], [0, 0]])
    assert p.delay_samples[0, 1] == 4


def test_perturbed_is_a_new_model_with_the_same_names():
    wb = wood_berry()
    p = wb.perturbed(gain=[[0.2, 0.05], [0.5, 0.02]], time_constant=0.1, delay_samples=[[0, 1], [0, 0]])
    assert p is not wb and p.input_names == wb.input_names and p.output_names == wb.output_names
    np.testing.assert_allclose(p.gain, [[12.8 * 1.2, -18.9 * 1.05], [6.6 * 1.5, -19.4 * 1.02]], rtol=1e-15)
    np.testing.assert_allclose(p.time_constant, wb.time_constant * 1.1, rtol=1e-15)
    assert p.delay_samples.tolist() == [[1, 4], [7, 3]]
    assert wb.gain[0, 0] == 12.8 and wb.delay_samples[0, 1] == 3  # original untouched


def test_perturbed_does_not_mutate_caller_arrays():
    g = np.array([[0.2, 0.0], [0.0, 0.0]])
    wood_berry().perturbed(gain=g, delay_samples=np.array([[1, 0], [0, 0]]))
    assert g.tolist() == [[0.2, 0.0], [0.0, 0.0]]


def test_perturbed_arguments_are_keyword_only():
    with pytest.raises(TypeError):
        wood_berry().perturbed(0.2)


BAD_CHANGES = [
    (
        "delay_not_whole",
        dict(delay=[[0, 0.25], [0, 0]]),
        r"^delay change of p12 = \+0.25 gives 3.75 samples, not a whole number; give delay changes",
    ),
    (
        "delay_just_outside_snap",
        dict(delay=[[0, 0.329], [0, 0]]),
        r"^delay change of p12 = \+0.329 gives 3.987",
    ),
    (
        "delay_negative",
        dict(delay_samples=[[-2, 0], [0, 0]]),
        r"^delay change of p11 makes the delay -1 samples; it must be >= 0",
    ),
    ("delay_relative_below", dict(delay=-2.0), r"^delay change of p11 makes the delay -1 samples"),
    (
        "delay_samples_fractional",
        dict(delay_samples=[[0, 0], [0.5, 0]]),
        r"^delay_samples change of p21 = 0.5; it must be a whole number",
    ),
    (
        "T_to_zero",
        dict(time_constant=[[0, 0], [0, -1.0]]),
        r"^time_constant change of p22 = -100% would make T <= 0; relative changes must be > -100 %",
    ),
    ("gain_shape", dict(gain=[0.1, 0.2, 0.3]), r"^gain change: expected a number or an \(2, 2\) matrix"),
    ("gain_nan", dict(gain=np.nan), r"^gain change: must be finite"),
    ("T_text", dict(time_constant="big"), r"^time_constant change: expected a number"),
    ("delay_inf", dict(delay=[[0, np.inf], [0, 0]]), r"^delay change: must be finite"),
]


@pytest.mark.parametrize(("changes", "message"), _cases(BAD_CHANGES), ids=_ids(BAD_CHANGES))
def test_perturbed_validation(changes, message):
    with pytest.raises(ModelError, match=message) as err:
        wood_berry().perturbed(**changes)
    assert "\n" not in str(err.value)


def test_relative_change_of_a_zero_delay_is_an_error():
    m = two_by_two()  # p11 has delay 0
    with pytest.raises(ModelError, match=r"^delay change of p11 = \+0.5 is relative, but its delay is 0"):
        m.perturbed(delay=[[0.5, 0.0], [0.0, 0.0]])
    assert m.perturbed(delay_samples=[[2, 0], [0, 0]]).delay_samples[0, 0] == 2


def test_repr_is_compact():
    assert repr(wood_berry()) == "FOPTDModel(2x2, Ts=1, inputs=['R', 'S'], outputs=['yT', 'yB'])"
