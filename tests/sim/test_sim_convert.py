"""python-control in and out: from_control, to_control/to_dlti, and MarkovEstimate exports.

Oracles: python-control's ``c2d(..., 'zoh')`` and responses of the systems
given to ``from_control``; scipy's ``dimpulse``; for estimates, their own ``h``.
"""

from __future__ import annotations

import importlib.util

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plants import two_by_two, wood_berry

from mpm_testbed import sim
from mpm_testbed.identify.result import MarkovEstimate
from mpm_testbed.sim import ModelError

FAST = settings(max_examples=30, deadline=None)
N = 50


def siso(g, i, j):
    """The SISO channel ``(i, j)`` of ``g`` (MIMO transfer-function algebra needs slycot; SISO does not)."""
    if isinstance(g, control.TransferFunction):
        return control.tf(g.num[i][j], g.den[i][j], g.dt)
    return g[i, j]


def delayed_markov(g, delays, ts, n, *, discretise=False):
    """``h (n, outputs, inputs)`` of ``g`` with per-channel whole-sample delays, from python-control.

    ``discretise``: ``g`` is continuous; each channel goes through ``c2d(..., 'zoh')`` first.
    """
    h = np.zeros((n, g.noutputs, g.ninputs))
    for i in range(g.noutputs):
        for j in range(g.ninputs):
            gij = siso(g, i, j)
            if discretise:
                gij = control.c2d(gij, ts, "zoh")
            _, y = control.impulse_response(gij, T=np.arange(n + 1) * ts)
            d = int(delays[i][j])
            h[d:, i, j] = np.asarray(y)[1 : n - d + 1] * ts  # unit-area pulse: times ts
    return h


def test_slycot_is_not_needed():
    assert importlib.util.find_spec("slycot") is None  # the exports below run without it
    m = sim.from_control(
        control.tf(
            [[[1.0], [2.0]], [[0.0], [1.0, 1.0]]], [[[3.0, 1.0], [1.0, 2.0, 1.0]], [[1.0], [1.0, 4.0, 1.0]]]
        ),
        sample_time=1.0,
    )
    assert isinstance(m.to_control(), control.StateSpace)
    assert isinstance(sim.to_control(wood_berry()), control.StateSpace)


def test_continuous_mimo_tf_with_delays():
    num = [[[1.0], [-2.0, 1.0]], [[0.5], [1.0]]]
    den = [[[4.0, 1.0], [3.0, 4.0, 1.0]], [[1.0, 0.0], [1.0, 0.6, 0.25]]]
    g = control.tf(num, den)
    delays = [[1, 0], [3, 2]]
    m = sim.from_control(g, sample_time=0.5, delay_samples=delays)
    assert m.shape == (2, 2) and m.sample_time == 0.5
    assert m.delay_samples.tolist() == delays
    assert m.integrating.tolist() == [[False, False], [True, False]]
    want = delayed_markov(g, delays, 0.5, N, discretise=True)
    np.testing.assert_allclose(m.markov(N), want, rtol=0, atol=1e-9)


def test_continuous_state_space_and_names():
    a = [[-1.0, 0.0], [0.5, -0.3]]
    b = [[1.0, 0.0], [0.5, 1.0]]
    c = [[1.0, 0.0], [0.2, 1.0], [0.0, 0.7]]
    g = control.ss(a, b, c, 0, inputs=["F", "Q"], outputs=["L", "T", "P"])
    m = sim.from_control(g, sample_time=1.0, delay_samples=2)
    assert m.input_names == ("F", "Q") and m.output_names == ("L", "T", "P")
    want = delayed_markov(g, [[2, 2]] * 3, 1.0, N, discretise=True)
    np.testing.assert_allclose(m.markov(N), want, rtol=0, atol=1e-9)
    assert not m.active[0, 1]  # L reads state 0 only, which input Q does not reach
    assert m.active[1, 1] and m.active[0, 0]


def test_discrete_systems_keep_their_sample_time():
    gd = control.tf([[[0.3]], [[0.2, 0.1]]], [[[1.0, -0.7]], [[1.0, -1.2, 0.5]]], 2.0)
    m = sim.from_control(gd)
    assert m.sample_time == 2.0
    np.testing.assert_allclose(m.markov(N), delayed_markov(gd, [[0], [0]], 2.0, N), rtol=0, atol=1e-12)
    sd = control.ss([[0.7, 0.2], [0.0, 0.5]], [[1.0], [0.4]], [[0.3, 0.0], [0.1, 1.0]], 0, 2.0)
    m2 = sim.from_control(sd, delay_samples=[[1], [0]])
    np.testing.assert_allclose(m2.markov(N), delayed_markov(sd, [[1], [0]], 2.0, N), rtol=0, atol=1e-12)


def test_round_trip_through_control_and_dlti():
    for model in (wood_berry(), two_by_two()):
        back = sim.from_control(sim.to_control(model))
        np.testing.assert_allclose(back.markov(N), model.markov(N), rtol=0, atol=1e-12)
        _, h = sim.to_dlti(model).impulse(n=N + 1)
        np.testing.assert_allclose(
            np.stack([hj[1:] for hj in h], axis=2), model.markov(N), rtol=0, atol=1e-12
        )


@FAST
@given(
    tau=st.floats(0.5, 30.0),
    zeta=st.floats(0.1, 2.0),
    k=st.floats(-5.0, 5.0).filter(lambda v: abs(v) > 1e-3),
    d=st.integers(0, 6),
    ts=st.sampled_from([0.5, 1.0, 3.0]),
)
def test_random_second_order_tf(tau, zeta, k, d, ts):
    g = control.tf([k], [tau * tau, 2 * zeta * tau, 1.0])
    m = sim.from_control(g, sample_time=ts, delay_samples=d)
    want = delayed_markov(g, [[d]], ts, N, discretise=True)
    np.testing.assert_allclose(m.markov(N), want, rtol=0, atol=1e-9 * max(1.0, np.abs(want).max()))


BAD = [
    ("not_control", lambda: sim.from_control([[1.0]]), r"^sys: expected a control.TransferFunction"),
    (
        "improper",
        lambda: sim.from_control(
            control.tf([[[1.0, 0.0, 1.0], [1.0]]], [[[1.0, 1.0], [1.0, 1.0]]]), sample_time=1.0
        ),
        r"^p11: improper transfer function \(numerator degree 2 > denominator degree 1\)",
    ),
    (
        "no_sample_time",
        lambda: sim.from_control(control.tf([1.0], [1.0, 1.0])),
        r"^sample_time: the system is continuous; give sample_time=",
    ),
    (
        "dt_true",
        lambda: sim.from_control(control.tf([1.0], [1.0, 0.5], True)),
        r"^sample_time: the system is discrete with dt = True",
    ),
    (
        "dt_mismatch",
        lambda: sim.from_control(control.tf([1.0], [1.0, 0.5], 1.0), sample_time=2.0),
        r"^sample_time = 2 differs from the system's dt = 1",
    ),
    (
        "fractional_delay",
        lambda: sim.from_control(
            control.tf([[[1.0], [1.0]]], [[[1.0, 1.0], [2.0, 1.0]]]),
            sample_time=1.0,
            delay_samples=[[0, 1.5]],
        ),
        r"^delay_samples of p12 = 1.5; it must be a whole number of samples >= 0",
    ),
    (
        "discrete_feedthrough",
        lambda: sim.from_control(control.tf([1.0, 0.0], [1.0, -0.5], 1.0)),
        r"^p11: lti: discrete direct feed-through d = 1; .* give d = 0",
    ),
    (
        "non_finite",
        lambda: sim.from_control(control.ss([[np.nan]], [[1.0]], [[1.0]], 0), sample_time=1.0),
        r"^p11: the state space's A has non-finite entries",
    ),
]


@pytest.mark.parametrize(("make", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_control_systems(make, message):
    with pytest.raises(ModelError, match=message) as err:
        make()
    assert "\n" not in str(err.value)


# ----------------------------------------------------------------- identified estimates
def estimate(seed=0, lags=12, ny=2, nu=3):
    h = np.random.default_rng(seed).standard_normal((lags, ny, nu))
    return MarkovEstimate(h, None, "test", {}, 100, 0.0, input_names=("a", "b", "c"), output_names=("y", "z"))


def test_markov_estimate_step_response():
    e = estimate()
    s = e.step_response()
    assert s.shape == e.h.shape
    np.testing.assert_allclose(s[0], e.h[0])
    np.testing.assert_allclose(s[3, 1, 2], e.h[0, 1, 2] + e.h[1, 1, 2] + e.h[2, 1, 2] + e.h[3, 1, 2])


def test_markov_estimate_exports_are_the_fir():
    e = estimate()
    sys = e.to_control(sample_time=2.0)
    assert sys.dt == 2.0 and sys.input_labels == ["a", "b", "c"] and sys.nstates == 12 * 3
    _, y = control.impulse_response(sys, T=np.arange(20) * 2.0)
    y = np.moveaxis(np.asarray(y) * 2.0, 2, 0)  # unit-area pulse: times dt
    np.testing.assert_allclose(y[1:13], e.h, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(y[13:], 0.0)
    assert e.to_control().dt is True
    _, h = e.to_dlti(1.0).impulse(n=14)
    np.testing.assert_allclose(np.stack([hj[1:13] for hj in h], axis=2), e.h, rtol=0, atol=1e-12)
    m = sim.from_control(e.to_control(1.0))  # and back into the simulator
    np.testing.assert_allclose(m.markov(15)[:12], e.h, rtol=0, atol=1e-12)


def test_continuous_feedthrough_is_seen_one_sample_after_the_delayed_step():
    g = control.tf([-3.0, 1.0], [5.0, 1.0])  # inverse response with a jump of -0.6 at the step
    m = sim.from_control(g, sample_time=1.0, delay_samples=2)
    _, s = control.step_response(control.c2d(g, 1.0, "zoh"), T=np.arange(N + 1))
    want = np.zeros(N)
    want[2:] = s[1 : N - 1]  # s_k = the continuous step response at (k - 2) Ts, sampled before u moves
    np.testing.assert_allclose(m.step_response(N)[:, 0, 0], want, rtol=0, atol=1e-12)
    assert m.step_response(3)[2, 0, 0] == pytest.approx(1.0 - 1.6 * np.exp(-0.2), abs=1e-12)
