"""The MPC on channel types other than FOPTD: offset-free on integrating plants, bounds, conversions.

Oracles: the setpoint itself (offset-free at rest), the bounds, and the FOPTD
controller for models that describe the same plant in another form.
"""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mixed_plants import mixed_2x2, mixed_models
from plants import wood_berry

from mpm_testbed import sim
from mpm_testbed.mpc import MPC, MPCSettings, MPCSettingsError

WIDE = MPCSettings(u_min=-5.0, u_max=5.0, du_max=1.0)


class Plain:
    """The controller without its fast-path protocol, so the loop calls ``step`` every sample."""

    def __init__(self, c):
        self.step, self.stats = c.step, c.stats


def setpoints(n=500, at=20, value=(1.0, -0.5)):
    r = np.zeros((n, len(value)))
    r[at:] = value
    return r


@pytest.mark.parametrize(
    ("plain", "kappa"), [(False, 1.0), (True, 1.0), (False, 0.2)], ids=["fast", "plain", "filtered"]
)
def test_integrating_plant_with_constant_input_disturbance_is_offset_free(plain, kappa):
    m = mixed_2x2()  # L integrates F (0.2 / s, 2 samples dead time)
    load = sim.ChannelModel([[sim.Integrating(0.2, delay=2.0)], [0]], output_names=m.output_names)
    d = np.zeros((500, 1))
    d[150:] = 0.3  # a constant load on F: the plant's L ramps unless u_F settles at -0.3
    c = MPC(m, dataclasses.replace(WIDE, ramp_filter=kappa))
    res = sim.closed_loop(m, Plain(c) if plain else c, setpoints(), disturbance_model=load, disturbance=d)
    np.testing.assert_allclose(res.y[-60:], setpoints()[-60:], rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.u[-1, 0], -0.3, rtol=0, atol=1e-8)


def test_fast_and_plain_loops_agree_on_a_mixed_plant():
    m = mixed_2x2()
    plant = m.perturbed(gain=0.1, lead=0.3)
    r = sim.random_steps(800, [1.0, 1.0], (30, 90), np.random.default_rng(3))
    fast = sim.closed_loop(plant, MPC(m, WIDE), r, noise_std=0.01, rng=4)
    plain = sim.closed_loop(plant, Plain(MPC(m, WIDE)), r, noise_std=0.01, rng=4)
    np.testing.assert_allclose(fast.u, plain.u, rtol=0, atol=1e-9)


def test_foptd_channels_give_the_foptd_controller():
    wb = wood_berry()
    k, t, dl = wb.gain, wb.time_constant, wb.delay
    cm = sim.ChannelModel(
        [[sim.FOPTD(k[i, j], t[i, j], dl[i, j]) for j in range(2)] for i in range(2)],
        input_names=wb.input_names,
        output_names=wb.output_names,
    )
    r = sim.random_steps(600, [1.0, 1.0], (30, 90), np.random.default_rng(1))
    a = sim.closed_loop(wb, MPC(wb), r, noise_std=0.032, rng=2)
    b = sim.closed_loop(cm, MPC(cm), r, noise_std=0.032, rng=2)
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-9)


def test_step_response_model_controls_like_the_parametric_one():
    wb = wood_berry()
    sr = sim.from_markov(wb.markov(400), input_names=wb.input_names, output_names=wb.output_names)
    r = sim.random_steps(600, [1.0, 1.0], (30, 90), np.random.default_rng(1))
    a = sim.closed_loop(wb, MPC(wb), r)
    b = sim.closed_loop(wb, MPC(sr), r)
    np.testing.assert_allclose(b.u, a.u, rtol=0, atol=1e-6)  # the FIR drops tails below 1e-8


def test_inverse_response_plant_reaches_the_setpoint():
    m = sim.ChannelModel([[sim.LeadLag(1.0, -4.0, 3.0, 6.0, 1.0)]])
    res = sim.closed_loop(
        m, MPC(m, MPCSettings(prediction_horizon=40, u_min=-5, u_max=5)), setpoints(300, 10, (1.0,))
    )
    assert res.y[15:25].min() < 0  # it first moves the wrong way (the right-half-plane zero)
    np.testing.assert_allclose(res.y[-30:], 1.0, rtol=0, atol=1e-8)


def test_control_systems_as_models():
    gd = control.c2d(control.tf([2.0], [5.0, 1.0]), 1.0, "zoh")
    c = MPC(gd, MPCSettings(prediction_horizon=10, control_horizon=2))
    assert isinstance(c.model, sim.ChannelModel)
    np.testing.assert_allclose(
        c.model.markov(5)[:, 0, 0], sim.FOPTDModel([[2.0]], [[5.0]], [[0.0]]).markov(5)[:, 0, 0]
    )
    with pytest.raises(
        MPCSettingsError, match=r"^model: this control system has no sample time; convert it with"
    ):
        MPC(control.tf([2.0], [5.0, 1.0]))
    with pytest.raises(MPCSettingsError, match=r"^model: p11: lti: discrete direct feed-through"):
        MPC(control.tf([1.0, 0.0], [1.0, -0.5], 1.0))


@settings(max_examples=25, deadline=None)
@given(
    m=mixed_models(max_size=2),
    seed=st.integers(0, 2**16),
    u_max=st.floats(0.2, 2.0),
    du_max=st.floats(0.05, 0.5),
)
def test_bounds_are_never_violated(m, seed, u_max, du_max):
    s = MPCSettings(prediction_horizon=25, control_horizon=3, u_min=-u_max, u_max=u_max, du_max=du_max)
    rng = np.random.default_rng(seed)
    r = sim.random_steps(200, [2.0] * m.n_outputs, (10, 40), rng)
    res = sim.closed_loop(m.perturbed(gain=0.3), MPC(m, s), r, noise_std=0.05, rng=rng)
    tol = 1e-9
    assert np.all(res.u <= u_max + tol) and np.all(res.u >= -u_max - tol)
    du = np.diff(np.vstack([np.zeros((1, m.n_inputs)), res.u]), axis=0)
    assert np.all(np.abs(du) <= du_max + tol)


def test_fast_loop_on_long_delay_lines_equals_the_plain_loop():
    # 120 step-response coefficients per channel: the fused map is mostly register copies
    # (sim._copy_split splits it), and the default bounds bind on the largest setpoint moves.
    wb = wood_berry()
    sr = sim.from_markov(wb.markov(120), input_names=wb.input_names, output_names=wb.output_names)
    r = sim.random_steps(1500, [1.0, 1.0], (30, 90), np.random.default_rng(5))
    fast_c, plain_c = MPC(sr), MPC(sr)
    fast = sim.closed_loop(sr, fast_c, r, noise_std=0.032, rng=6)
    plain = sim.closed_loop(sr, Plain(plain_c), r, noise_std=0.032, rng=6)
    assert fast_c.stats()["solver_calls"] > 0  # the handover path ran
    np.testing.assert_allclose(fast.u, plain.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.y, plain.y, rtol=0, atol=1e-9)
    assert fast_c.stats()["steps"] == plain_c.stats()["steps"] == 1500


@pytest.mark.parametrize("bad", [0.0, 1.5, -0.1, True, "0.5"], ids=str)
def test_ramp_filter_must_be_in_the_unit_interval(bad):
    with pytest.raises(MPCSettingsError, match=r"^ramp_filter = .*; it must be a number in \(0, 1\]"):
        MPCSettings(ramp_filter=bad)
