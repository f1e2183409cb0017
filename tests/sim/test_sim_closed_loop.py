"""closed_loop: timing, what the controller sees, disturbance and noise, against an explicit recursion.

The test controllers are defined here; the oracle is the Markov convolution
``y_k = Σ_{m>=1} h_m u_{k-m}`` evaluated sample by sample in the test.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from plants import siso, two_by_two, wood_berry, wood_berry_disturbance

from mpm_testbed.sim import ClosedLoopResult, SignalError, closed_loop, random_steps


class Playback:
    """Ignores the measurement: plays a fixed input record, logging what it was shown."""

    def __init__(self, u):
        self.u = np.asarray(u, dtype=float)
        self.k = 0
        self.seen_y, self.seen_r = [], []

    def step(self, y_measured, r):
        self.seen_y.append(np.array(y_measured))
        self.seen_r.append(np.array(r))
        uk = self.u[self.k]
        self.k += 1
        return uk

    def stats(self):
        return {"steps": self.k}


class Proportional:
    """Diagonal proportional feedback u = Kp (r - y) on a square plant."""

    def __init__(self, kp):
        self.kp = np.asarray(kp, dtype=float)

    def step(self, y_measured, r):
        return self.kp * (r - y_measured)


def recursion(model, controller_law, r, y_offset):
    """Explicit closed-loop recursion through the Markov parameters (independent of sim.plant)."""
    n = r.shape[0]
    h = model.markov(n)
    u = np.zeros((n, model.n_inputs))
    y = np.zeros((n, model.n_outputs))
    for k in range(n):
        y[k] = y_offset[k] + sum((h[m - 1] @ u[k - m] for m in range(1, k + 1)), np.zeros(model.n_outputs))
        u[k] = controller_law(y[k], r[k])
    return u, y


def conv(model, x):
    n = x.shape[0]
    h = model.markov(n)
    zero = np.zeros(model.n_outputs)
    return np.array([sum((h[m - 1] @ x[k - m] for m in range(1, k + 1)), zero) for k in range(n)])


def test_open_loop_playback_is_the_plant_response_plus_disturbance_plus_noise():
    wb, wd = wood_berry(), wood_berry_disturbance()
    rng = np.random.default_rng(5)
    n = 120
    u = rng.standard_normal((n, 2))
    d = rng.standard_normal((n, 1))
    r = random_steps(n, [1.0, 1.0], (10, 30), 1)
    ctrl = Playback(u)
    res = closed_loop(wb, ctrl, r, disturbance_model=wd, disturbance=d, noise_std=[0.032, 0.05], rng=3)
    assert isinstance(res, ClosedLoopResult)
    for name in ("r", "u", "y", "y_true", "y_disturbance", "noise"):
        assert getattr(res, name).shape[0] == n
    assert res.u.shape == (n, 2) and res.y.shape == (n, 2) and res.d.shape == (n, 1)
    np.testing.assert_array_equal(res.u, u)
    np.testing.assert_array_equal(res.r, r)
    np.testing.assert_array_equal(res.d, d)
    np.testing.assert_allclose(res.y_disturbance, conv(wd, d), atol=1e-10)
    np.testing.assert_allclose(res.y_true, conv(wb, u) + conv(wd, d), atol=1e-10)
    np.testing.assert_allclose(res.y, res.y_true + res.noise, atol=1e-14)
    np.testing.assert_array_equal(res.noise, np.random.default_rng(3).standard_normal((n, 2)) * [0.032, 0.05])
    # the controller saw y_k and r_k, in order, before choosing u_k
    np.testing.assert_array_equal(np.array(ctrl.seen_y), res.y)
    np.testing.assert_array_equal(np.array(ctrl.seen_r), r)
    assert res.sample_time == 1.0 and res.t.tolist() == list(range(n))
    assert (
        res.input_names == ("R", "S") and res.output_names == ("yT", "yB") and res.disturbance_names == ("F",)
    )
    assert res.controller_info == {"steps": n} and res.n_samples == n and res.elapsed >= 0


def test_feedback_matches_explicit_recursion():
    m = two_by_two(with_zero=False)
    n = 80
    r = random_steps(n, [1.0, 0.5], (5, 15), 2)
    kp = np.array([0.3, 0.2])
    res = closed_loop(m, Proportional(kp), r, noise_std=0.01, rng=7)
    u, y = recursion(m, lambda yk, rk: kp * (rk - yk), r, res.noise)
    np.testing.assert_allclose(res.y, y, atol=1e-10)
    np.testing.assert_allclose(res.u, u, atol=1e-10)
    np.testing.assert_allclose(res.u, kp * (res.r - res.y), atol=1e-14)  # u_k uses y_k, the noisy one


def test_measurement_timing_strictly_proper():
    # a zero-delay plant: u_k must not affect y_k, only y_{k+1}
    m = siso(2.0, 4.0, 0.0)
    u = np.zeros((6, 1))
    u[2] = 1.0
    res = closed_loop(m, Playback(u), np.zeros((6, 1)))
    np.testing.assert_array_equal(res.y[:3], 0.0)
    assert res.y[3, 0] == pytest.approx(2.0 * (1 - np.exp(-0.25)), rel=1e-14)


def test_noise_statistics_and_determinism():
    m = wood_berry()
    n = 20_000
    zero = np.zeros((n, 2))
    run = lambda seed: closed_loop(m, Playback(zero), zero, noise_std=0.032, rng=seed)  # noqa: E731
    a, b, c = run(11), run(11), run(12)
    np.testing.assert_allclose(a.noise.std(axis=0), [0.032, 0.032], rtol=0.03)
    assert abs(np.corrcoef(a.noise.T)[0, 1]) < 0.03
    np.testing.assert_array_equal(a.y, b.y)
    assert not np.array_equal(a.y, c.y)
    np.testing.assert_array_equal(a.y, a.noise)  # nothing else moves
    # a Generator works as well as a seed and gives the same stream
    g = closed_loop(m, Playback(zero), zero, noise_std=0.032, rng=np.random.default_rng(11))
    np.testing.assert_array_equal(g.y, a.y)


def test_no_noise_needs_no_rng_and_records_zeros():
    res = closed_loop(siso(), Proportional(0.5), np.ones((10, 1)))
    assert np.all(res.noise == 0.0) and res.d.shape == (10, 0) and res.disturbance_names == ()
    assert np.all(res.y_disturbance == 0.0) and res.controller_info == {}


def test_result_is_frozen():
    res = closed_loop(siso(), Proportional(0.5), np.ones((3, 1)))
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.y = None


def test_caller_arrays_untouched():
    r = np.ones((20, 2))
    d = np.ones((20, 1))
    closed_loop(
        wood_berry(),
        Proportional([0.01, -0.01]),
        r,
        disturbance_model=wood_berry_disturbance(),
        disturbance=d,
    )
    assert np.all(r == 1.0) and np.all(d == 1.0)


class NanAt:
    def __init__(self, k):
        self.k, self.i = k, 0

    def step(self, y, r):
        self.i += 1
        return np.array([np.nan if self.i > self.k else 0.0])


BAD = [
    (
        "plant_type",
        lambda: closed_loop("P", Proportional(1), np.ones((3, 1))),
        r"^plant: expected an FOPTDModel",
    ),
    (
        "no_step",
        lambda: closed_loop(siso(), object(), np.ones((3, 1))),
        r"^controller: needs a step\(y_measured, r\)",
    ),
    (
        "setpoint_width",
        lambda: closed_loop(wood_berry(), Proportional(1), np.ones((3, 1))),
        r"^setpoints: has 1 channels, expected 2",
    ),
    (
        "setpoint_nan",
        lambda: closed_loop(siso(), Proportional(1), [0.0, np.nan]),
        r"^setpoints: non-finite value at sample 1",
    ),
    (
        "dist_without_model",
        lambda: closed_loop(siso(), Proportional(1), np.ones(3), disturbance=np.ones(3)),
        r"^disturbance: given without a disturbance_model",
    ),
    (
        "model_without_dist",
        lambda: closed_loop(
            wood_berry(), Proportional(1), np.ones((3, 2)), disturbance_model=wood_berry_disturbance()
        ),
        r"^disturbance: a disturbance_model needs a disturbance signal",
    ),
    (
        "dist_model_outputs",
        lambda: closed_loop(
            wood_berry(), Proportional(1), np.ones((3, 2)), disturbance_model=siso(), disturbance=[1]
        ),
        r"^disturbance_model: must have the plant's outputs and sample time",
    ),
    (
        "dist_length",
        lambda: closed_loop(
            wood_berry(),
            Proportional(1),
            np.ones((3, 2)),
            disturbance_model=wood_berry_disturbance(),
            disturbance=np.ones(4),
        ),
        r"^disturbance: has 4 samples, expected 3",
    ),
    (
        "noise_negative",
        lambda: closed_loop(siso(), Proportional(1), np.ones(3), noise_std=-0.1, rng=0),
        r"^noise_std: must be >= 0",
    ),
    (
        "noise_width",
        lambda: closed_loop(siso(), Proportional(1), np.ones(3), noise_std=[0.1, 0.1], rng=0),
        r"^noise_std: expected a number or a list of 1 numbers",
    ),
    (
        "noise_without_rng",
        lambda: closed_loop(siso(), Proportional(1), np.ones(3), noise_std=0.1),
        r"^rng: expected a numpy.random.Generator or a seed >= 0, got None",
    ),
    (
        "controller_nan",
        lambda: closed_loop(siso(), NanAt(4), np.ones(10)),
        r"^controller: returned a non-finite input at sample 4",
    ),
]


@pytest.mark.parametrize(("call", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_closed_loop_validation(call, message):
    with pytest.raises(SignalError, match=message) as err:
        call()
    assert "\n" not in str(err.value)


class Returns:
    def __init__(self, value):
        self.value = value

    def step(self, y, r):
        return self.value


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (1.0, r"^controller: returned shape \(\) at sample 0; expected \(2,\), one value per input"),
        (np.ones(3), r"^controller: returned shape \(3,\) at sample 0; expected \(2,\)"),
        ([[1.0, 2.0]], r"^controller: returned shape \(1, 2\) at sample 0"),
        ("up", r"^controller: returned 'up' at sample 0; expected 2 numbers"),
    ],
    ids=["scalar", "too_long", "2d", "text"],
)
def test_controller_output_shape_is_checked_not_broadcast(value, message):
    with pytest.raises(SignalError, match=message):
        closed_loop(wood_berry(), Returns(value), np.zeros((3, 2)))


def test_controller_may_return_a_list():
    res = closed_loop(wood_berry(), Returns([1.0, 2.0]), np.zeros((3, 2)))
    np.testing.assert_array_equal(res.u, [[1.0, 2.0]] * 3)


class Mutates:
    def step(self, y, r):
        y += 100.0  # a careless controller filtering in place
        r -= 5.0
        return np.zeros(2)


def test_controller_mutating_its_arguments_does_not_corrupt_the_record():
    r = np.zeros((3, 2))
    res = closed_loop(wood_berry(), Mutates(), r)
    np.testing.assert_array_equal(res.y, 0.0)
    np.testing.assert_array_equal(res.r, 0.0)
    np.testing.assert_array_equal(r, 0.0)


def test_disturbance_model_type_is_checked():
    with pytest.raises(SignalError, match=r"^disturbance_model: expected an FOPTDModel, got list"):
        closed_loop(
            wood_berry(), Proportional(1), np.zeros((3, 2)), disturbance_model=[[1.0]], disturbance=[1.0]
        )
