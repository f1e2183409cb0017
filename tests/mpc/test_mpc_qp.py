"""The constrained MPC: bounds, a second QP solver, the exact shortcut, fallbacks.

Oracles: the QP rebuilt independently in ``mpc_oracle`` and solved by daqp
(an active-set solver, exact to rounding) through qpsolvers; the bounds
themselves for the invariants.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plants import foptd_models, two_by_two, wood_berry, wood_berry_disturbance
from test_mpc_oracle import dmc_moves, qp_moves

from mpm_testbed import sim
from mpm_testbed.mpc import MPC, MPCSettings, MPCSettingsError

FAST = settings(max_examples=15, deadline=None)
TIGHT = dict(u_min=[-0.3, -0.2], u_max=[0.25, 0.3], du_max=[0.08, 0.05])


def _random_states(controller, model, rng, n, scale=1.0):
    """Drive ``controller`` open loop with random y, r; yield (history, y, r) before each step and u after."""
    hist = np.zeros((0, model.n_inputs))
    for _ in range(n):
        y = scale * rng.normal(size=model.n_outputs)
        r = scale * rng.normal(size=model.n_outputs)
        yield hist, y, r
        hist = np.vstack([hist, controller.last_u])


class Recorder:
    """Wraps an MPC so the generator above can read the move it just made."""

    def __init__(self, mpc):
        self.mpc = mpc
        self.last_u = None

    def step(self, y, r):
        self.last_u = np.array(self.mpc.step(y, r))
        return self.last_u


@pytest.mark.parametrize("model", [wood_berry(), two_by_two(with_zero=False)], ids=["wb", "2x2"])
def test_osqp_matches_daqp_on_random_states(model):
    s = MPCSettings(prediction_horizon=20, control_horizon=4, shortcut=False, **TIGHT)
    rec = Recorder(MPC(model, s))
    active = 0
    for hist, y, r in _random_states(rec, model, np.random.default_rng(3), 40):
        u = rec.step(y, r)
        x = qp_moves(model, s, hist, y, r, solver="daqp")
        u_prev = hist[-1] if hist.shape[0] else np.zeros(model.n_inputs)
        np.testing.assert_allclose(u, u_prev + x[: model.n_inputs], rtol=0, atol=1e-5)
        free = dmc_moves(model, s, hist, y, r)
        active += not np.allclose(free, x, atol=1e-6)
    assert active > 20  # the bounds really were active on most of these states
    st_ = rec.mpc.stats()
    assert st_["solver_calls"] == 40 and st_["fallbacks"] == 0 and st_["shortcut_steps"] == 0


def test_qpsolvers_backend_matches_oracle():
    model = wood_berry()
    s = MPCSettings(prediction_horizon=20, control_horizon=3, solver="daqp", **TIGHT)
    rec = Recorder(MPC(model, s))
    for hist, y, r in _random_states(rec, model, np.random.default_rng(4), 15):
        u = rec.step(y, r)
        x = qp_moves(model, s, hist, y, r, solver="clarabel")
        u_prev = hist[-1] if hist.shape[0] else np.zeros(2)
        np.testing.assert_allclose(u, u_prev + x[:2], rtol=0, atol=1e-6)
    assert rec.mpc.stats()["solver"] == "daqp"


def test_shortcut_is_exact():
    """Shortcut steps equal the QP optimum of an exact solver; the solver runs only when a bound binds."""
    model = wood_berry()
    base = dict(prediction_horizon=20, control_horizon=4, solver="daqp", u_min=-0.6, u_max=0.6, du_max=0.15)
    fast = Recorder(MPC(model, MPCSettings(shortcut=True, **base)))
    slow = MPC(model, MPCSettings(shortcut=False, **base))
    taken_before = 0
    for hist, y, r in _random_states(fast, model, np.random.default_rng(5), 60, scale=0.2):
        u_fast = fast.step(y, r)
        u_slow = slow.step(y, r)
        np.testing.assert_allclose(u_fast, u_slow, rtol=0, atol=1e-9)
        taken = fast.mpc.stats()["shortcut_steps"]
        if taken > taken_before:  # this step skipped the solver: the free optimum must satisfy every bound
            du = dmc_moves(model, fast.mpc.settings, hist, y, r).reshape(4, 2)
            u_prev = hist[-1] if hist.shape[0] else np.zeros(2)
            path = u_prev + np.cumsum(du, axis=0)
            assert np.all(np.abs(du) <= 0.15) and np.all(np.abs(path) <= 0.6)
        taken_before = taken
    info = fast.mpc.stats()
    assert 10 < info["shortcut_steps"] < 50 and info["solver_calls"] == 60 - info["shortcut_steps"]


@FAST
@given(
    lo=st.lists(st.floats(-1.0, -0.02), min_size=2, max_size=2),
    hi=st.lists(st.floats(0.02, 1.0), min_size=2, max_size=2),
    du=st.lists(st.floats(0.01, 0.5), min_size=2, max_size=2),
    amp=st.floats(0.2, 4.0),
    seed=st.integers(0, 2**32 - 1),
    M=st.integers(1, 6),
)
def test_closed_loop_never_leaves_bounds(lo, hi, du, amp, seed, M):
    rng = np.random.default_rng(seed)
    n = 120
    r = sim.random_steps(n, [amp, amp], (5, 30), rng)
    F = sim.random_steps(n, 0.3, (10, 40), rng, channels=1)
    s = MPCSettings(prediction_horizon=25, control_horizon=M, u_min=lo, u_max=hi, du_max=du)
    res = sim.closed_loop(
        wood_berry().perturbed(gain=0.3),
        MPC(wood_berry(), s),
        r,
        disturbance_model=wood_berry_disturbance(),
        disturbance=F,
        noise_std=0.032,
        rng=rng,
    )
    tol = 1e-9
    assert np.all(res.u >= np.array(lo) - tol) and np.all(res.u <= np.array(hi) + tol)
    moves = np.diff(np.vstack([np.zeros(2), res.u]), axis=0)
    assert np.all(np.abs(moves) <= np.array(du) + tol)
    info = res.controller_info
    assert info["solver_calls"] + info["shortcut_steps"] == n


def test_one_sided_and_unbounded_channels():
    s = MPCSettings(
        prediction_horizon=20,
        control_horizon=3,
        u_min=[-math.inf, -0.1],
        u_max=[0.2, math.inf],
        du_max=[math.inf, 0.05],
    )
    rng = np.random.default_rng(8)
    r = sim.random_steps(300, [1.0, 1.0], (20, 40), rng)
    res = sim.closed_loop(wood_berry(), MPC(wood_berry(), s), r)
    assert res.u[:, 0].max() <= 0.2 + 1e-9 and res.u[:, 1].min() >= -0.1 - 1e-9
    assert np.abs(np.diff(np.vstack([[0.0, 0.0], res.u])[:, 1])).max() <= 0.05 + 1e-9
    assert res.u[:, 0].min() < -0.2 and res.u[:, 1].max() > 0.1  # the open sides are used
    assert res.controller_info["solver_calls"] > 0


def test_failed_solves_fall_back_safely_and_are_counted():
    s = MPCSettings(prediction_horizon=20, control_horizon=4, max_iter=1, shortcut=False, **TIGHT)
    rng = np.random.default_rng(9)
    r = sim.random_steps(200, [2.0, 2.0], (10, 30), rng)
    res = sim.closed_loop(wood_berry(), MPC(wood_berry(), s), r, noise_std=0.032, rng=rng)
    info = res.controller_info
    assert info["fallbacks"] > 100 and info["solver_calls"] == 200
    assert sum(info["statuses"].values()) == info["fallbacks"]
    assert "maximum iterations reached" in info["statuses"]
    assert np.all(res.u >= np.array(TIGHT["u_min"]) - 1e-12) and np.all(
        res.u <= np.array(TIGHT["u_max"]) + 1e-12
    )
    moves = np.abs(np.diff(np.vstack([np.zeros(2), res.u]), axis=0))
    assert np.all(moves <= np.array(TIGHT["du_max"]) + 1e-12)


def test_osqp_and_daqp_closed_loops_agree():
    rng = np.random.default_rng(10)
    r = sim.random_steps(400, [1.5, 1.5], (20, 60), rng)
    runs = []
    for solver in ("osqp", "daqp"):
        s = MPCSettings(prediction_horizon=25, control_horizon=4, solver=solver, **TIGHT)
        runs.append(sim.closed_loop(wood_berry(), MPC(wood_berry(), s), r))
    np.testing.assert_allclose(runs[0].u, runs[1].u, rtol=0, atol=1e-5)
    assert runs[0].controller_info["solver_calls"] > 50


@settings(max_examples=10, deadline=None)
@given(
    model=foptd_models(max_outputs=2, max_inputs=3, max_delay=5, allow_zero=False),
    seed=st.integers(0, 2**32 - 1),
)
def test_random_models_respect_bounds(model, seed):
    ny, nu = model.shape
    rng = np.random.default_rng(seed)
    lo, hi, du = -rng.uniform(0.05, 1, nu), rng.uniform(0.05, 1, nu), rng.uniform(0.02, 0.3, nu)
    s = MPCSettings(prediction_horizon=15, control_horizon=3, u_min=lo, u_max=hi, du_max=du)
    r = sim.random_steps(60, [2.0] * ny, (5, 20), rng)
    res = sim.closed_loop(model, MPC(model, s), r, noise_std=0.05, rng=rng)
    assert np.all(res.u >= lo - 1e-9) and np.all(res.u <= hi + 1e-9)
    assert np.all(np.abs(np.diff(np.vstack([np.zeros(nu), res.u]), axis=0)) <= du + 1e-9)


def test_qpsolvers_prefix_forces_the_slow_path():
    s = MPCSettings(prediction_horizon=20, control_horizon=3, solver="qpsolvers:osqp", **TIGHT)
    fast = MPC(wood_berry(), MPCSettings(prediction_horizon=20, control_horizon=3, **TIGHT))
    slow = MPC(wood_berry(), s)
    rng = np.random.default_rng(11)
    for _ in range(20):
        y, r = rng.normal(size=2), rng.normal(size=2)
        np.testing.assert_allclose(slow.step(y, r), fast.step(y, r), rtol=0, atol=1e-5)
    assert slow.stats()["solver"] == "qpsolvers:osqp" and fast.stats()["solver"] == "osqp"
    assert slow.stats()["solver_calls"] == fast.stats()["solver_calls"] > 0
    with pytest.raises(MPCSettingsError, match=r"solver = 'qpsolvers:nosuch' is not an installed qpsolvers"):
        MPC(wood_berry(), MPCSettings(solver="qpsolvers:nosuch"))
