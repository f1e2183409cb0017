"""MPC settings, the unconstrained DMC law and offset-free feedback.

Oracles: the closed-form DMC law ``(Su'Q Su + R)^-1 Su'Q e`` built in
``mpc_oracle`` from the model's step response and ``lfilter`` simulation, and
the plant itself (zero steady-state error under a constant disturbance).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plants import foptd_models, siso, two_by_two, wood_berry, wood_berry_disturbance
from test_mpc_oracle import dmc_moves

from mpm_testbed import sim
from mpm_testbed.mpc import MPC, MPCError, MPCSettings, MPCSettingsError, SignalError, SolverError

FAST = settings(max_examples=25, deadline=None)
FREE = dict(u_min=-math.inf, u_max=math.inf, du_max=math.inf)


# ----------------------------------------------------------------- settings
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(prediction_horizon=0), r"prediction_horizon = 0; it must be a whole number >= 1"),
        (dict(prediction_horizon=2.5), r"prediction_horizon = 2.5"),
        (dict(prediction_horizon=True), r"prediction_horizon = True"),
        (dict(control_horizon=40), r"control_horizon = 40 exceeds prediction_horizon = 30"),
        (dict(output_weight=-1.0), r"output_weight = -1.0; weights must be >= 0 and not all 0"),
        (dict(output_weight=[0.0, 0.0]), r"output_weight = \[0.0, 0.0\]; .* not all 0"),
        (dict(output_weight=math.inf), r"output_weight = inf; it must be a finite number"),
        (dict(move_weight=0.0), r"move_weight = 0.0; every move weight must be > 0"),
        (dict(move_weight=[1.0, math.nan]), r"move_weight\[1\] = nan; it must be a finite number"),
        (dict(move_weight="big"), r"move_weight = 'big'; expected a number"),
        (dict(move_weight=[]), r"move_weight = \[\]; give a number"),
        (dict(u_min=0.5), r"u_min = 0.5; it must be <= 0"),
        (dict(u_max=[1.0, -0.1]), r"u_max = \[1.0, -0.1\]; it must be >= 0"),
        (dict(u_max=-math.inf), r"u_max = -inf"),
        (dict(du_max=0.0), r"du_max = 0.0; it must be > 0 \(use inf for no rate bound\)"),
        (dict(eps_abs=0.0), r"eps_abs = 0.0; it must be a finite number > 0"),
        (dict(eps_rel=math.inf), r"eps_rel = inf"),
        (dict(max_iter=0), r"max_iter = 0"),
        (dict(solver=""), r"solver = ''; give a qpsolvers backend name"),
        (dict(shortcut="yes"), r"shortcut = 'yes'; it must be true or false"),
    ],
    ids=lambda v: "-".join(v) if isinstance(v, dict) else None,
)
def test_settings_reject_bad_values(kwargs, match):
    with pytest.raises(MPCSettingsError, match=match):
        MPCSettings(**kwargs)


def test_settings_error_hierarchy_and_frozen():
    assert issubclass(MPCSettingsError, MPCError) and issubclass(MPCSettingsError, ValueError)
    s = MPCSettings(u_max=np.array([1.0, 2.0]), move_weight=[1, 2])
    assert s.u_max == (1.0, 2.0) and s.move_weight == (1.0, 2.0)
    with pytest.raises(AttributeError):
        s.u_max = 3.0  # type: ignore[misc]
    assert hash(s) == hash(MPCSettings(u_max=(1.0, 2.0), move_weight=(1.0, 2.0)))


def test_every_user_error_is_a_value_error_and_a_solver_failure_is_not():
    # The README promises: every user mistake is a ValueError.  Catch each real raise as MPCError and
    # as ValueError, and check a solver failure stays outside that family.
    assert issubclass(MPCError, ValueError)
    with pytest.raises(ValueError, match="control_horizon = 9 exceeds"):
        MPCSettings(prediction_horizon=5, control_horizon=9)
    with pytest.raises(MPCError, match=r"y_measured: has shape \(3,\)"):
        MPC(siso(), MPCSettings(prediction_horizon=10, control_horizon=2)).step([0.0, 0.0, 0.0], [1.0])
    assert issubclass(SolverError, RuntimeError)
    assert not issubclass(SolverError, ValueError) and not issubclass(SolverError, MPCError)


def test_osqp_setup_failure_is_a_solver_error(monkeypatch):
    import osqp

    def broken_setup(self, *args, **kwargs):
        raise ValueError("workspace allocation error")

    monkeypatch.setattr(osqp.OSQP, "setup", broken_setup)
    with pytest.raises(SolverError, match=r"solver = 'osqp': set-up failed \(workspace allocation error\)"):
        MPC(wood_berry())


def test_settings_accept_numpy_scalars():
    s = MPCSettings(
        prediction_horizon=np.int64(20),
        control_horizon=np.int32(3),
        eps_abs=np.float32(1e-6),
        u_min=np.float32(-0.5),
        du_max=np.array([0.1, 0.2]),
    )
    assert (s.prediction_horizon, s.control_horizon, s.u_min, s.du_max) == (20, 3, -0.5, (0.1, 0.2))
    assert type(s.prediction_horizon) is int and type(s.u_min) is float


def test_from_dict_accepts_lists_and_rejects_unknown_keys():
    s = MPCSettings.from_dict({"prediction_horizon": 20, "du_max": [0.1, math.inf], "shortcut": False})
    assert (s.prediction_horizon, s.du_max, s.shortcut) == (20, (0.1, math.inf), False)
    with pytest.raises(
        MPCSettingsError, match=r"unknown key 'horizon'; allowed keys are prediction_horizon,"
    ):
        MPCSettings.from_dict({"horizon": 20})
    with pytest.raises(MPCSettingsError, match=r"expected a table of settings, got list"):
        MPCSettings.from_dict([("prediction_horizon", 20)])


def test_mpc_checks_settings_against_model():
    m = wood_berry()
    with pytest.raises(
        MPCSettingsError, match=r"u_max = \[1.0, 1.0, 1.0\] has 3 entries; the model has 2 inputs"
    ):
        MPC(m, MPCSettings(u_max=[1.0, 1.0, 1.0]))
    with pytest.raises(
        MPCSettingsError, match=r"output_weight = \[1.0\] has 1 entries; the model has 2 outputs"
    ):
        MPC(m, MPCSettings(output_weight=[1.0]))
    with pytest.raises(
        MPCSettingsError, match=r"prediction_horizon = 3 does not reach past the 3-sample delay"
    ):
        MPC(m, MPCSettings(prediction_horizon=3, control_horizon=2))
    with pytest.raises(MPCSettingsError, match=r"solver = 'nosuch' is not an installed qpsolvers backend"):
        MPC(m, MPCSettings(solver="nosuch"))
    with pytest.raises(MPCSettingsError, match=r"model: expected a sim.FOPTDModel, got list"):
        MPC([[1.0]])
    with pytest.raises(MPCSettingsError, match=r"settings: expected MPCSettings, got dict"):
        MPC(m, {"prediction_horizon": 10})


@pytest.mark.parametrize(
    ("y", "r", "match"),
    [
        ([0.0, 0.0, 0.0], [0.0, 0.0], r"y_measured: has shape \(3,\), expected \(2,\)"),
        ([0.0, 0.0], 1.0, r"r: has shape \(\), expected \(2,\)"),
        ([0.0, math.nan], [0.0, 0.0], r"y_measured = \[0.0, nan\]; every entry must be finite"),
        (np.array([0.0, 0.0]), np.array([math.inf, 0.0]), r"r = \[inf, 0.0\]; every entry must be finite"),
        (["a", "b"], [0.0, 0.0], r"y_measured: expected 2 numbers"),
    ],
    ids=["y-shape", "r-scalar", "y-nan", "r-inf", "y-text"],
)
def test_step_rejects_bad_signals(y, r, match):
    c = MPC(wood_berry())
    with pytest.raises(SignalError, match=match):
        c.step(y, r)
    assert issubclass(SignalError, ValueError)


# ---------------------------------------------------------- unconstrained law
def _drive(controller, model, rng, n):
    """Step ``controller`` with random measurements/setpoints; yield (history, y, r, u)."""
    hist = np.zeros((0, model.n_inputs))
    for _ in range(n):
        y = rng.normal(size=model.n_outputs)
        r = rng.normal(size=model.n_outputs)
        u = controller.step(y, r)
        yield hist, y, r, u
        hist = np.vstack([hist, u])


@pytest.mark.parametrize(
    "model", [wood_berry(), two_by_two(), siso(2.0, 5.0, 3.0)], ids=["wb", "2x2", "siso"]
)
def test_unconstrained_move_is_the_closed_form_dmc_law(model):
    s = MPCSettings(prediction_horizon=25, control_horizon=4, output_weight=1.5, move_weight=0.7, **FREE)
    c = MPC(model, s)
    for hist, y, r, u in _drive(c, model, np.random.default_rng(1), 30):
        du = dmc_moves(model, s, hist, y, r)[: model.n_inputs]
        u_prev = hist[-1] if hist.shape[0] else 0.0
        np.testing.assert_allclose(u, u_prev + du, rtol=0, atol=1e-8)
    assert c.stats()["solver_calls"] == 0


@FAST
@given(
    model=foptd_models(max_outputs=3, max_inputs=3, max_delay=6),
    seed=st.integers(0, 2**32 - 1),
    M=st.integers(1, 6),
    mw=st.floats(0.05, 20.0),
)
def test_unconstrained_law_random_models(model, seed, M, mw):
    ny, nu = model.shape
    rng = np.random.default_rng(seed)
    ow = rng.uniform(0.2, 3.0, ny).tolist()
    s = MPCSettings(prediction_horizon=20, control_horizon=M, output_weight=ow, move_weight=mw, **FREE)
    c = MPC(model, s)
    for hist, y, r, u in _drive(c, model, rng, 8):
        du = dmc_moves(model, s, hist, y, r)[:nu]
        u_prev = hist[-1] if hist.shape[0] else 0.0
        scale = max(1.0, float(np.max(np.abs(du))))
        np.testing.assert_allclose(u, u_prev + du, rtol=0, atol=1e-8 * scale)


def test_step_does_not_mutate_inputs_and_reset_repeats():
    c = MPC(wood_berry())
    y, r = np.array([0.1, -0.2]), np.array([1.0, 0.5])
    first = [c.step(y, r).copy() for _ in range(5)]
    np.testing.assert_array_equal(y, [0.1, -0.2])
    np.testing.assert_array_equal(r, [1.0, 0.5])
    c.reset()
    assert c.stats()["steps"] == 0
    again = [c.step(y, r).copy() for _ in range(5)]
    np.testing.assert_array_equal(np.array(first), np.array(again))


# ------------------------------------------------------------- offset-free
def _settle(plant, model, settings_=None, n=600):
    F = np.zeros((n, 1))
    F[100:] = 0.1  # a constant unmeasured feed disturbance from sample 100
    r = np.tile([0.5, -0.3], (n, 1))
    return sim.closed_loop(
        plant, MPC(model, settings_), r, disturbance_model=wood_berry_disturbance(), disturbance=F
    )


def test_offset_free_plant_equals_model():
    res = _settle(wood_berry(), wood_berry())
    e = res.y - res.r
    assert np.max(np.abs(e[-50:])) < 1e-6
    assert np.max(np.abs(e[100:150])) > 1e-2  # the disturbance did push the outputs away


@pytest.mark.parametrize(
    "plant",
    [
        wood_berry().perturbed(gain=0.5),
        wood_berry().perturbed(gain=[[0.5, 0.0], [0.0, 0.0]]),
        wood_berry().perturbed(
            gain=[[0.2, 0.05], [0.5, 0.02]],
            time_constant=[[0.05, 0.5], [0.05, 0.05]],
            delay=[[0.0, 1 / 3], [0.0, 0.0]],
        ),
    ],
    ids=["all-gains+50%", "p11+50%", "paper-table8"],
)
def test_offset_free_under_mismatch(plant):
    res = _settle(plant, wood_berry(), n=900)
    assert np.max(np.abs(res.y[-50:] - res.r[-50:])) < 1e-6
    assert res.controller_info["fallbacks"] == 0


def test_default_tuning_on_standard_excitation():
    """The documented defaults: brisk tracking, bounds rarely bind (standard excitation of the project)."""
    rng = np.random.default_rng(7)
    r = sim.random_steps(3000, [1.0, 1.0], (30, 90), rng)
    F = sim.random_steps(3000, 0.1, (50, 200), rng, channels=1)
    res = sim.closed_loop(
        wood_berry(),
        MPC(wood_berry()),
        r,
        disturbance_model=wood_berry_disturbance(),
        disturbance=F,
        noise_std=0.032,
        rng=rng,
    )
    info = res.controller_info
    assert set(info) >= {"steps", "solver_calls", "fallbacks", "shortcut_steps"}
    assert info["steps"] == 3000 and info["fallbacks"] == 0
    assert info["solver_calls"] + info["shortcut_steps"] == 3000
    assert info["solver_calls"] < 0.05 * 3000
    # Tracks: after each setpoint change has had 25 samples, the error is a fraction of the step.
    change = np.flatnonzero(np.any(np.diff(r, axis=0) != 0, axis=1)) + 1
    settled = np.ones(3000, bool)
    for k in change:
        settled[k : k + 25] = False
    assert np.sqrt(np.mean((res.y_true - r)[settled] ** 2)) < 0.1
