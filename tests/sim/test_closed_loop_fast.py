"""The fused fast path of ``sim.closed_loop`` (controllers with a ``LinearLaw``) against the plain loop.

The plain loop is reached by wrapping the same controller in ``Hidden``, which
exposes only ``step`` and ``stats``.  Oracles: the plain loop (same record up
to re-association, same samples through the QP), an explicit Markov
convolution for a toy integral controller written here, and ``MPC.step``
itself for the law ``MPC.linear_law`` promises.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plants import siso, wood_berry, wood_berry_disturbance

from mpm_testbed import sim
from mpm_testbed.mpc import MPC, MPCSettings
from mpm_testbed.sim import FOPTDModel, LinearLaw, SignalError, closed_loop

COUNTERS = ("steps", "solver_calls", "fallbacks", "shortcut_steps", "statuses", "solver")


class Hidden:
    """The wrapped controller without its fast-path protocol: ``closed_loop`` takes the plain loop."""

    def __init__(self, controller):
        self._c = controller

    def step(self, y_measured, r):
        return self._c.step(y_measured, r)

    def stats(self):
        return self._c.stats()


def non_square() -> FOPTDModel:
    """2 outputs x 3 inputs, distinct delays, one absent channel."""
    return FOPTDModel(
        gain=[[1.2, -0.7, 0.4], [0.5, 0.0, 1.6]],
        time_constant=[[5.0, 8.0, 3.0], [4.0, 6.0, 9.0]],
        delay=[[1.0, 3.0, 0.0], [2.0, 1.0, 4.0]],
        sample_time=1.0,
    )


def run(model, settings, *, n, seed, amp=1.0, disturbance=True, noise=0.032, hidden=False):
    rng = np.random.default_rng(seed)
    r = sim.random_steps(n, [amp] * model.n_outputs, (20, 60), rng)
    kw = {}
    if disturbance:
        dm = wood_berry_disturbance() if model.n_outputs == 2 else FOPTDModel([[0.8]], [[6.0]], [[2.0]])
        kw = dict(disturbance_model=dm, disturbance=sim.random_steps(n, 0.1, (50, 200), rng, channels=1))
    ctrl = MPC(model, settings)
    return closed_loop(model, Hidden(ctrl) if hidden else ctrl, r, noise_std=noise, rng=rng, **kw)


def assert_same(fast, plain, atol):
    for key in COUNTERS:
        assert fast.controller_info[key] == plain.controller_info[key], key
    np.testing.assert_allclose(fast.u, plain.u, rtol=0, atol=atol)
    np.testing.assert_allclose(fast.y, plain.y, rtol=0, atol=atol)
    np.testing.assert_allclose(fast.y_true, plain.y_true, rtol=0, atol=atol)
    np.testing.assert_array_equal(fast.r, plain.r)
    np.testing.assert_array_equal(fast.noise, plain.noise)


# daqp (exact active set, through qpsolvers) where the QP runs often: OSQP's own 1e-9 tolerance turns
# re-association-sized state differences into ~1e-6 differences of its iterates, so only an exact
# solver makes the records agree to 1e-9 on constrained samples.
EXACT = dict(solver="daqp")
SCENARIOS = {
    "wb-default": (wood_berry, {}, dict(n=1500), 1e-9),
    "wb-quiet": (wood_berry, {}, dict(n=800, disturbance=False, noise=0.0), 1e-9),
    "wb-rate": (wood_berry, dict(du_max=0.05, **EXACT), dict(n=600), 1e-9),
    "wb-level": (wood_berry, dict(u_min=-0.2, u_max=0.15, **EXACT), dict(n=600), 1e-9),
    "wb-rate-osqp": (wood_berry, dict(du_max=0.05), dict(n=600), 1e-4),
    "wb-unbounded": (wood_berry, dict(u_min=-np.inf, u_max=np.inf, du_max=np.inf), dict(n=800), 1e-9),
    "wb-one-sided": (
        wood_berry,
        dict(u_min=-np.inf, u_max=0.2, du_max=[np.inf, 0.1], **EXACT),
        dict(n=500),
        1e-9,
    ),
    "siso": (lambda: siso(2.0, 6.0, 2.0), dict(du_max=0.1, prediction_horizon=15, **EXACT), {"n": 600}, 1e-9),
    "2x3": (non_square, dict(du_max=0.08, u_min=-0.4, u_max=0.4, **EXACT), dict(n=600), 1e-9),
}


@pytest.mark.parametrize("name", list(SCENARIOS), ids=list(SCENARIOS))
def test_fast_path_equals_plain_loop(name):
    factory, kw, run_kw, atol = SCENARIOS[name]
    model, s = factory(), MPCSettings(**kw)
    fast = run(model, s, seed=7, **run_kw)
    plain = run(model, s, seed=7, hidden=True, **run_kw)
    assert_same(fast, plain, atol)
    info = fast.controller_info
    assert info["steps"] == run_kw["n"] == info["shortcut_steps"] + info["solver_calls"]
    if "du_max" in kw or "u_max" in kw:
        assert info["solver_calls"] > 10 or name == "wb-unbounded"  # the constrained path really ran
    if name == "wb-unbounded":
        assert info["solver_calls"] == 0


def test_fast_path_is_deterministic_and_leaves_the_controller_synced():
    model, s = wood_berry(), MPCSettings(du_max=0.1)
    a, b = run(model, s, n=700, seed=3), run(model, s, n=700, seed=3)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.y, b.y)
    # A controller continued after a fast run behaves as one continued after a plain run.
    rng = np.random.default_rng(11)
    r = sim.random_steps(400, [1.0, 1.0], (20, 60), rng)
    fast_c, plain_c = MPC(model, s), MPC(model, s)
    closed_loop(model, fast_c, r)
    closed_loop(model, Hidden(plain_c), r)
    np.testing.assert_allclose(fast_c.linear_state(), plain_c.linear_state(), rtol=0, atol=1e-9)
    y, rr = np.array([0.3, -0.2]), np.array([1.0, 0.5])
    np.testing.assert_allclose(fast_c.step(y, rr), plain_c.step(y, rr), rtol=0, atol=1e-9)
    assert fast_c.stats()["steps"] == plain_c.stats()["steps"] == 401


def test_shortcut_off_takes_the_plain_loop():
    model = wood_berry()
    mpc = MPC(model, MPCSettings(shortcut=False, solver="daqp"))
    assert mpc.linear_law() is None
    res = closed_loop(model, mpc, np.ones((40, 2)))
    assert res.controller_info["solver_calls"] == 40 and res.controller_info["shortcut_steps"] == 0


def test_mpc_linear_law_is_what_step_does():
    """On random states, wherever the law's slacks are <= 0, ``step`` returns the law's input and state."""
    model = wood_berry()
    mpc = MPC(model, MPCSettings(du_max=0.3, u_min=-0.5, u_max=0.5))
    law = mpc.linear_law()
    nc, ny, nu = law.n_state, 2, 2
    assert law.matrix.shape[1] == nc + 2 * ny + 1
    rng = np.random.default_rng(2)
    agreed = solved = 0
    for _ in range(300):
        y, r = rng.normal(scale=0.3, size=ny), rng.normal(scale=0.3, size=ny)
        c = mpc.linear_state()
        w = law.matrix @ np.r_[c, y, r, 1.0]
        before = mpc.stats()["solver_calls"]
        u = mpc.step(y, r)
        if np.max(w[nc + nu :]) <= 0:
            np.testing.assert_allclose(u, w[nc : nc + nu], rtol=0, atol=1e-12)
            np.testing.assert_allclose(mpc.linear_state(), w[:nc], rtol=0, atol=1e-12)
            assert mpc.stats()["solver_calls"] == before
            agreed += 1
        else:
            solved += mpc.stats()["solver_calls"] - before
    assert agreed > 50 and solved > 50  # both branches exercised


def test_linear_sync_counts_shortcut_steps():
    mpc = MPC(wood_berry())
    state = np.arange(mpc.linear_state().size, dtype=float)
    mpc.linear_sync(state, 5)
    np.testing.assert_array_equal(mpc.linear_state(), state)
    info = mpc.stats()
    assert info["steps"] == info["shortcut_steps"] == 5 and info["solver_calls"] == 0


# ---------------------------------------------------------------- a toy controller with the protocol
class ClippedIntegral:
    """``u_k = clip(u_{k-1} + ki (r_k - y_k), -umax, umax)`` on a square plant, with a LinearLaw."""

    def __init__(self, ki, umax, offer=True):
        self.ki, self.umax = np.asarray(ki, dtype=float), float(umax)
        self.c = np.zeros(self.ki.size)
        self.steps = self.clipped = self.synced = 0
        if not offer:
            self.linear_law = lambda: None

    def step(self, y, r):
        u = self.c + self.ki * (r - y)
        self.steps += 1
        if np.any(np.abs(u) > self.umax):
            self.clipped += 1
            u = np.clip(u, -self.umax, self.umax)
        self.c = u.copy()
        return u

    def stats(self):
        return {"steps": self.steps, "clipped": self.clipped}

    def linear_law(self):
        n = self.ki.size
        eye, k = np.eye(n), np.diag(self.ki)
        move = np.hstack([eye, -k, k, np.zeros((n, 1))])  # [c, y, r, 1] -> u
        hi, lo = move.copy(), -move
        hi[:, -1] -= self.umax
        lo[:, -1] -= self.umax
        slack = [hi, lo] if np.isfinite(self.umax) else []
        return LinearLaw(np.vstack([move, move, *slack]), n)

    def linear_state(self):
        return self.c.copy()

    def linear_sync(self, state, steps):
        self.c = np.array(state)
        self.steps += steps
        self.synced += steps


def markov_oracle(model, ki, umax, r, y_off):
    """The clipped integral loop by Markov convolution (independent of sim.plant and the fast loop)."""
    n = r.shape[0]
    h = model.markov(n)
    u, y = np.zeros((n, model.n_inputs)), np.zeros((n, model.n_outputs))
    prev, clipped = np.zeros(model.n_inputs), 0
    for k in range(n):
        y[k] = y_off[k] + sum((h[m - 1] @ u[k - m] for m in range(1, k + 1)), np.zeros(model.n_outputs))
        v = prev + ki * (r[k] - y[k])
        clipped += bool(np.any(np.abs(v) > umax))
        u[k] = prev = np.clip(v, -umax, umax)
    return u, y, clipped


@pytest.mark.parametrize("umax", [np.inf, 0.6, 0.25], ids=["free", "sometimes", "often"])
def test_toy_protocol_controller_matches_markov_oracle(umax):
    model = wood_berry()
    rng = np.random.default_rng(5)
    r = sim.random_steps(250, [1.0, 1.0], (20, 50), rng)
    f = sim.random_steps(250, 0.1, (30, 80), rng, channels=1)
    kw = dict(disturbance_model=wood_berry_disturbance(), disturbance=f, noise_std=0.02, rng=9)
    ki = np.array([0.02, -0.01])
    fast_c = ClippedIntegral(ki, umax)
    fast = closed_loop(model, fast_c, r, **kw)
    plain = closed_loop(model, ClippedIntegral(ki, umax, offer=False), r, **kw)
    u, y, clipped = markov_oracle(model, ki, umax, r, fast.y_disturbance + fast.noise)
    for res in (fast, plain):
        np.testing.assert_allclose(res.u, u, rtol=0, atol=1e-10)
        np.testing.assert_allclose(res.y, y, rtol=0, atol=1e-10)
        assert res.controller_info == {"steps": 250, "clipped": clipped}
    assert fast_c.synced > 150  # most samples really went through the fused recursion
    if umax == 0.25:
        assert clipped > 20


def test_diverging_loop_is_reported_without_warnings():
    """Positive feedback overflows; the fast path hands the first non-finite sample over, warning-free."""
    model = siso(1.0, 2.0, 0.0)
    ctrl = ClippedIntegral([-50.0], np.inf)
    with pytest.raises(SignalError, match=r"controller: returned a non-finite input at sample \d+"):
        closed_loop(model, ctrl, np.ones((600, 1)))
    assert ctrl.steps == 600


# ---------------------------------------------------------------- protocol errors
class Broken(ClippedIntegral):
    def __init__(self, law=None, state=None, drop=None):
        super().__init__([0.01, 0.01], 1.0)
        self._law, self._state = law, state
        if drop:
            setattr(self, drop, None)

    def linear_law(self):
        return super().linear_law() if self._law is None else self._law

    def linear_state(self):
        return super().linear_state() if self._state is None else self._state


@pytest.mark.parametrize(
    "ctrl, message",
    [
        (Broken(law="nope"), r"linear_law\(\) returned str; expected a sim LinearLaw or None"),
        (Broken(drop="linear_sync"), r"has linear_law\(\) but no linear_sync\(\) method"),
        (Broken(law=LinearLaw(np.zeros((6, 5)), 2)), r"linear_law\(\) matrix has shape \(6, 5\); expected"),
        (Broken(state=np.zeros(3)), r"linear_state\(\) has shape \(3,\); expected \(2,\)"),
    ],
    ids=["type", "no-sync", "shape", "state"],
)
def test_protocol_errors(ctrl, message):
    with pytest.raises(SignalError, match=message):
        closed_loop(wood_berry(), ctrl, np.ones((10, 2)))


@pytest.mark.parametrize(
    "args, message",
    [
        ((np.full((3, 4), np.nan), 1), r"LinearLaw.matrix: has NaN or inf entries"),
        ((np.zeros(4), 1), r"LinearLaw.matrix: expected a 2-D array, got shape \(4,\)"),
        ((np.zeros((3, 4)), 1.5), r"LinearLaw.n_state = 1.5; expected an int >= 0"),
        ((np.zeros((3, 4)), 5), r"LinearLaw.n_state = 5; expected 0 <= n_state <= 3"),
    ],
    ids=["nan", "1d", "float", "too-big"],
)
def test_linear_law_validation(args, message):
    with pytest.raises(SignalError, match=message):
        LinearLaw(*args)


def test_bad_output_on_a_handover_is_reported_like_the_plain_loop():
    class Short(ClippedIntegral):
        def step(self, y, r):
            return super().step(y, r)[:1]  # wrong shape, only seen on constrained samples

    with pytest.raises(SignalError, match=r"controller: returned shape \(1,\) at sample 0; expected \(2,\)"):
        closed_loop(wood_berry(), Short([0.01, 0.01], 0.1), np.full((30, 2), 50.0))


# ---------------------------------------------------------------- hypothesis
@settings(max_examples=12, deadline=None)
@given(amp=st.floats(0.05, 6.0), seed=st.integers(0, 2**32 - 1), du=st.floats(0.03, 0.6))
def test_random_setpoint_amplitudes(amp, seed, du):
    model, s = wood_berry(), MPCSettings(du_max=du, prediction_horizon=20, control_horizon=3, **EXACT)
    fast = run(model, s, n=300, seed=seed, amp=amp)
    plain = run(model, s, n=300, seed=seed, amp=amp, hidden=True)
    assert_same(fast, plain, 1e-9)
