"""A dither on the plant inputs (``sim.closed_loop(dither=..., u_limits=...)``), on both loops.

Oracles: the plain loop for the fused one (same record up to re-association, with an exact QP
solver), a fresh controller replayed on the recorded outputs (it must return the inputs it chose,
so the plant input is their sum with the dither, clipped), and the plant's own ``simulate`` for a
controller that does nothing (the plant then sees the clipped dither alone).
"""

from __future__ import annotations

import numpy as np
import pytest
from plants import siso, wood_berry, wood_berry_disturbance

from mpm_testbed import sim
from mpm_testbed.mpc import MPC, MPCSettings
from mpm_testbed.sim import FOPTDModel, SignalError, closed_loop

EXACT = dict(solver="daqp")  # see test_closed_loop_fast: OSQP's tolerance would blur the comparison


class Hidden:
    """The controller without its fast-path protocol (the plain loop), logging what it returned."""

    def __init__(self, controller):
        self._c = controller
        self.returned: list[np.ndarray] = []

    def step(self, y_measured, r):
        u = self._c.step(y_measured, r)
        self.returned.append(np.array(u, dtype=float))
        return u

    def stats(self):
        return self._c.stats()


class Zero:
    """Always returns 0: the plant input is the (clipped) dither alone."""

    def __init__(self, nu):
        self.nu = nu

    def step(self, y_measured, r):
        return np.zeros(self.nu)


def two_by_three() -> FOPTDModel:
    return FOPTDModel(
        gain=[[1.2, -0.7, 0.4], [0.5, 0.0, 1.6]],
        time_constant=[[5.0, 8.0, 3.0], [4.0, 6.0, 9.0]],
        delay=[[1.0, 3.0, 0.0], [2.0, 1.0, 4.0]],
        sample_time=1.0,
    )


def _loop(model, settings, *, n, seed, amp, hidden=False, limits=True, clock=2):
    rng = np.random.default_rng(seed)
    r = sim.random_steps(n, [1.0] * model.n_outputs, (20, 60), rng)
    e = sim.prbs(n, amp, clock, rng, channels=model.n_inputs)
    kw = {}
    if model.n_outputs == 2 and model.n_inputs == 2:
        kw = dict(
            disturbance_model=wood_berry_disturbance(),
            disturbance=sim.random_steps(n, 0.1, (50, 200), rng, channels=1),
        )
    ctrl = MPC(model, settings)
    lim = (settings.u_min, settings.u_max) if limits else None
    c = Hidden(ctrl) if hidden else ctrl
    rec = closed_loop(model, c, r, noise_std=0.03, rng=rng, dither=e, u_limits=lim, **kw)
    return rec, e, c


CASES = {
    # dither large enough against the bounds that clipping happens on many samples
    "wb-clipped": (wood_berry, dict(u_min=-0.6, u_max=0.6, **EXACT), 0.3),
    "wb-one-sided": (wood_berry, dict(u_min=-np.inf, u_max=0.5, du_max=[np.inf, 0.1], **EXACT), 0.3),
    "2x3-clipped": (two_by_three, dict(du_max=0.08, u_min=-0.4, u_max=0.4, **EXACT), 0.2),
    "siso-unbounded": (lambda: siso(2.0, 6.0, 2.0), dict(u_min=-np.inf, u_max=np.inf, du_max=np.inf), 0.5),
}


@pytest.mark.parametrize("name", list(CASES), ids=list(CASES))
def test_fused_loop_with_dither_equals_plain_loop(name):
    factory, kw, amp = CASES[name]
    model, s = factory(), MPCSettings(**kw)
    fast, e, _ = _loop(model, s, n=600, seed=4, amp=amp)
    plain, e2, _ = _loop(model, s, n=600, seed=4, amp=amp, hidden=True)
    np.testing.assert_array_equal(e, e2)
    for key in ("steps", "solver_calls", "shortcut_steps"):
        assert fast.controller_info[key] == plain.controller_info[key], key
    np.testing.assert_allclose(fast.u, plain.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.y, plain.y, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(fast.dither, e)
    lo, hi = np.broadcast_to(s.u_min, (model.n_inputs,)), np.broadcast_to(s.u_max, (model.n_inputs,))
    assert np.all(fast.u >= lo) and np.all(fast.u <= hi)
    if np.isfinite(hi).any():
        assert np.sum(np.isclose(fast.u, hi) & np.isfinite(hi)) > 5  # the clip really ran


@pytest.mark.parametrize("hidden", [False, True], ids=["fused", "plain"])
def test_the_controller_does_not_see_the_dither_and_the_plant_gets_the_clipped_sum(hidden):
    model, s = wood_berry(), MPCSettings(u_min=-0.6, u_max=0.6, **EXACT)
    rec, e, _ = _loop(model, s, n=500, seed=9, amp=0.3, hidden=hidden)
    # a fresh controller shown the recorded outputs returns the inputs the loop's controller chose
    replay = MPC(model, s)
    chosen = np.array([replay.step(rec.y[k], rec.r[k]) for k in range(rec.n_samples)])
    want = np.clip(chosen + e, -0.6, 0.6)
    np.testing.assert_allclose(rec.u, want, rtol=0, atol=1e-9)
    assert np.abs(rec.u - chosen).max() > 0.2  # the dither moved the inputs
    assert np.any(np.abs(chosen + e) > 0.6 + 1e-6)  # and some sums were clipped


def test_a_silent_controller_passes_the_clipped_dither_to_the_plant():
    model = two_by_three()
    n = 300
    e = sim.prbs(n, [0.5, 0.2, 0.8], 3, np.random.default_rng(2), channels=3)
    lo, hi = [-0.3, -1.0, -np.inf], [0.4, 1.0, 0.5]
    rec = closed_loop(model, Zero(3), np.zeros((n, 2)), dither=e, u_limits=(lo, hi))
    applied = np.clip(e, lo, hi)
    np.testing.assert_array_equal(rec.u, applied)
    np.testing.assert_allclose(rec.y, model.simulate(applied), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(rec.dither, e)  # the dither as designed, not as clipped


def test_no_dither_records_none_and_the_dither_is_a_copy():
    model = siso(2.0, 6.0, 2.0)
    r = np.ones((50, 1))
    assert closed_loop(model, MPC(model), r).dither is None
    e = np.full((50, 1), 0.1)
    rec = closed_loop(model, MPC(model), r, dither=e)
    e[:] = 5.0
    assert np.all(rec.dither == 0.1)


BAD = [
    ("shape", dict(dither=np.zeros((10, 2))), r"^dither: has 2 channels, expected 1"),
    ("samples", dict(dither=np.zeros((9, 1))), r"^dither: has 9 samples, expected 10"),
    ("nan", dict(dither=np.full((10, 1), np.nan)), r"^dither: non-finite value at sample 0"),
    ("limits-pair", dict(dither=np.zeros((10, 1)), u_limits=1.0), r"^u_limits: expected a pair"),
    ("limits-nan", dict(u_limits=(np.nan, 1.0)), r"^u_limits u_min: has NaN; use -inf/inf"),
    ("limits-order", dict(u_limits=(1.0, -1.0)), r"^u_limits: u_min = \[1.0\] exceeds u_max = \[-1.0\]"),
    ("limits-width", dict(u_limits=([0, 0], 1.0)), r"^u_limits u_min: expected a number or 1 numbers"),
]


@pytest.mark.parametrize(("kw", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_dither_arguments_are_one_line(kw, message):
    model = siso(2.0, 6.0, 2.0)
    with pytest.raises(SignalError, match=message) as err:
        closed_loop(model, MPC(model), np.ones((10, 1)), **kw)
    assert "\n" not in str(err.value)
