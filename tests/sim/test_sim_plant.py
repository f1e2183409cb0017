"""Plant stepping and batch simulation against python-control and Markov convolution."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plants import foptd_models, siso, two_by_two, wood_berry, wood_berry_disturbance

from mpm_testbed.sim import FOPTDModel, ModelError, Plant, SignalError, realise

FAST = settings(max_examples=30, deadline=None)


def convolve(h: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``y[k] = Σ_{m=1..k} h_m u[k-m]`` by explicit double loop over channels (independent oracle)."""
    n = u.shape[0]
    y = np.zeros((n, h.shape[1]))
    for i in range(h.shape[1]):
        for j in range(h.shape[2]):
            full = np.convolve(np.concatenate([[0.0], h[:, i, j]]), u[:, j])
            y[:, i] += full[:n]
    return y


def random_input(seed: int, n: int, nu: int) -> np.ndarray:
    return np.random.default_rng(seed).standard_normal((n, nu))


# ------------------------------------------------------------------------ realisation
def test_realise_state_count_shares_one_delay_line_per_input():
    A, B, C = realise(wood_berry())
    # R feeds delays (1, 7) -> 7 registers; S feeds (3, 3) -> 3; plus 4 first-order states
    assert A.shape == (14, 14) and B.shape == (14, 2) and C.shape == (2, 14)
    A, B, C = realise(two_by_two(with_zero=True))  # p21 absent: no state, no register for it
    assert A.shape == (0 + 4 + 3, 0 + 4 + 3)


def test_realise_is_stable_with_the_model_poles():
    m = wood_berry()
    eig = np.sort(np.linalg.eigvals(realise(m)[0]).real)
    np.testing.assert_allclose(eig[-4:], np.sort(m.pole.ravel()), rtol=1e-12)
    assert np.all(np.abs(eig) < 1)


@FAST
@given(foptd_models(), st.integers(0, 2**32 - 1))
def test_simulate_equals_python_control_forced_response(m, seed):
    u = random_input(seed, 60, m.n_inputs)
    sys = m.to_control()
    assert sys.dt == m.sample_time
    assert sys.ninputs == m.n_inputs and sys.noutputs == m.n_outputs
    t = np.arange(u.shape[0]) * m.sample_time
    y_ctrl = np.atleast_2d(control.forced_response(sys, T=t, U=u.T).y).T
    scale = max(1.0, float(np.abs(y_ctrl).max()))
    np.testing.assert_allclose(Plant(m).simulate(u), y_ctrl, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(m.simulate(u), y_ctrl, rtol=0, atol=1e-9 * scale)


@FAST
@given(foptd_models(), st.integers(0, 2**32 - 1), st.integers(1, 40))
def test_simulate_equals_markov_convolution_for_short_inputs(m, seed, n):
    N = 40  # inputs shorter than (or as long as) N see every lag that matters
    u = random_input(seed, n, m.n_inputs)
    np.testing.assert_allclose(Plant(m).simulate(u), convolve(m.markov(N), u), rtol=1e-10, atol=1e-10)


@FAST
@given(foptd_models(), st.integers(0, 2**32 - 1))
def test_step_loop_equals_batch_simulate(m, seed):
    u = random_input(seed, 40, m.n_inputs)
    p = Plant(m)
    y = [p.output()]
    for k in range(u.shape[0] - 1):
        y.append(p.step(u[k]))
    np.testing.assert_allclose(np.array(y), p.simulate(u), rtol=1e-11, atol=1e-12)
    p.reset()
    np.testing.assert_array_equal(p.output(), np.zeros(m.n_outputs))


def test_to_control_of_an_all_zero_model_keeps_names_and_gives_zero():
    m = FOPTDModel([[0.0, 0.0]], [[1.0, 1.0]], [[0.0, 0.0]], input_names=("a", "b"), output_names=("c",))
    sys = m.to_control()
    assert sys.nstates == 0 and sys.input_labels == ["a", "b"] and sys.output_labels == ["c"]
    assert np.all(Plant(m).simulate(np.ones((5, 2))) == 0.0)


def test_to_control_names_and_dc_gain():
    wb = wood_berry()
    sys = wb.to_control()
    assert sys.input_labels == ["R", "S"] and sys.output_labels == ["yT", "yB"]
    np.testing.assert_allclose(sys.dcgain(), wb.gain, rtol=1e-9)


# ------------------------------------------------------------------------------ timing
def test_output_depends_on_inputs_strictly_before():
    m = siso(1.0, 3.0, 0.0)  # no dead time: the earliest possible response
    u = np.zeros((10, 1))
    base = Plant(m).simulate(u)
    u[4] = 1.0
    y = Plant(m).simulate(u)
    np.testing.assert_array_equal(y[:5], base[:5])  # y_4 is measured before u_4 acts
    assert y[5, 0] == pytest.approx(1.0 - np.exp(-1 / 3.0), rel=1e-14)
    p = Plant(m)
    assert p.output()[0] == 0.0
    assert p.step([1.0])[0] == pytest.approx(1.0 - np.exp(-1 / 3.0), rel=1e-14)


def test_step_response_from_plant_equals_model_step_response():
    wb = wood_berry()
    N = 50
    for j in range(2):
        u = np.zeros((N + 1, 2))
        u[:, j] = 1.0
        y = Plant(wb).simulate(u)
        np.testing.assert_allclose(y[1:], wb.step_response(N)[:, :, j], rtol=1e-12, atol=1e-14)


# ------------------------------------------------------------------------ disturbances
def test_disturbance_block_adds_to_the_outputs():
    wb, wd = wood_berry(), wood_berry_disturbance()
    rng = np.random.default_rng(1)
    u, d = rng.standard_normal((80, 2)), rng.standard_normal((80, 1))
    p = Plant(wb, wd)
    y = p.simulate(u, d)
    np.testing.assert_allclose(y, convolve(wb.markov(80), u) + convolve(wd.markov(80), d), atol=1e-10)
    np.testing.assert_allclose(p.simulate(u), Plant(wb).simulate(u), rtol=0, atol=0)
    assert p.n_disturbances == 1 and Plant(wb).n_disturbances == 0


def test_stepping_with_and_without_disturbance_matches_batch():
    wb, wd = wood_berry(), wood_berry_disturbance()
    rng = np.random.default_rng(2)
    u = rng.standard_normal((60, 2))
    d = np.zeros((60, 1))
    d[:20] = rng.standard_normal((20, 1))  # then omitted: the disturbance response must keep decaying
    p = Plant(wb, wd)
    y = [p.output()]
    for k in range(59):
        y.append(p.step(u[k], d[k] if k < 20 else None))
    np.testing.assert_allclose(np.array(y), p.simulate(u, d), rtol=1e-11, atol=1e-12)


def test_plant_does_not_mutate_inputs():
    u = np.ones((10, 2))
    d = np.ones((10, 1))
    p = Plant(wood_berry(), wood_berry_disturbance())
    p.simulate(u, d)
    uk = np.array([1.0, 2.0])
    p.step(uk, np.array([3.0]))
    assert np.all(u == 1.0) and np.all(d == 1.0) and uk.tolist() == [1.0, 2.0]


BAD_PLANTS = [
    ("process_type", lambda: Plant("wood berry"), ModelError, r"^process: expected an FOPTDModel, got str"),
    (
        "disturbance_type",
        lambda: Plant(wood_berry(), [[1.0]]),
        ModelError,
        r"^disturbance: expected an FOPTDModel, got list",
    ),
    (
        "disturbance_outputs",
        lambda: Plant(wood_berry(), siso()),
        ModelError,
        r"^disturbance: has 1 outputs, the process has 2; give it one row per process output",
    ),
    (
        "disturbance_Ts",
        lambda: Plant(siso(), siso(Ts=2.0)),
        ModelError,
        r"^disturbance: sample_time 2 differs from the process's 1; use the same sample time",
    ),
    (
        "step_u_shape",
        lambda: Plant(wood_berry()).step([1.0]),
        SignalError,
        r"^u: expected shape \(2,\), got \(1,\)",
    ),
    ("step_u_nan", lambda: Plant(siso()).step([np.nan]), SignalError, r"^u: must be finite, got \[nan\]"),
    ("step_u_text", lambda: Plant(siso()).step("x"), SignalError, r"^u: expected 1 numbers, got 'x'"),
    (
        "step_u_huge",
        lambda: Plant(siso()).step([10**400]),
        SignalError,
        r"^u: expected 1 numbers, got \[1000",
    ),
    ("sim_u_huge", lambda: Plant(siso()).simulate([10**400]), SignalError, r"^u: not a numeric array"),
    (
        "step_d_none",
        lambda: Plant(siso()).step([1.0], [1.0]),
        SignalError,
        r"^d: this plant has no disturbance",
    ),
    (
        "step_d_shape",
        lambda: Plant(wood_berry(), wood_berry_disturbance()).step([0, 0], [1.0, 2.0]),
        SignalError,
        r"^d: expected shape \(1,\), got \(2,\)",
    ),
    (
        "sim_u_channels",
        lambda: Plant(wood_berry()).simulate(np.ones((5, 3))),
        SignalError,
        r"^u: has 3 channels, expected 2",
    ),
    (
        "sim_u_3d",
        lambda: Plant(siso()).simulate(np.ones((5, 1, 1))),
        SignalError,
        r"^u: expected a \(samples",
    ),
    ("sim_u_empty", lambda: Plant(siso()).simulate(np.ones((0, 1))), SignalError, r"^u: has no samples"),
    (
        "sim_u_inf",
        lambda: Plant(siso()).simulate([0.0, np.inf]),
        SignalError,
        r"^u: non-finite value at sample 1, channel 0; remove NaN/inf first",
    ),
    (
        "sim_d_none",
        lambda: Plant(siso()).simulate(np.ones(3), np.ones(3)),
        SignalError,
        r"^d: this plant has no",
    ),
    (
        "sim_d_length",
        lambda: Plant(wood_berry(), wood_berry_disturbance()).simulate(np.ones((5, 2)), np.ones(4)),
        SignalError,
        r"^d: has 4 samples, expected 5",
    ),
]


@pytest.mark.parametrize(
    ("call", "error", "message"), [c[1:] for c in BAD_PLANTS], ids=[c[0] for c in BAD_PLANTS]
)
def test_plant_validation(call, error, message):
    with pytest.raises(error, match=message) as err:
        call()
    assert isinstance(err.value, ValueError) and "\n" not in str(err.value)


def test_failed_step_leaves_the_state_alone():
    p = Plant(wood_berry(), wood_berry_disturbance())
    p.step([1.0, 0.5], [1.0])
    before = p.output()
    with pytest.raises(SignalError):
        p.step([1.0, 0.5], [1.0, 2.0])
    np.testing.assert_array_equal(p.output(), before)
