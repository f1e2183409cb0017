"""The per-output stage 2 of the kernel estimator (``route="per_output"``, :mod:`identify._decoupled`).

Oracles: the output's regression built densely with numpy (explicit regressor, plug-in
noise by explicit convolution); the coupled stage 2 at a per-output noise model (diagonal
``Â`` and ``Σ``), where the coupled posterior factorises exactly into the per-output ones;
the dense posterior and a joint L-BFGS search of the same marginal likelihood.
"""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np
import pytest
from plants import PI, three_by_three
from scipy.signal import lfilter

from mpm_testbed import identify, sim
from mpm_testbed.identify import _decoupled
from mpm_testbed.identify._common import Run
from mpm_testbed.identify._tc import Marginal, fit_hyper
from mpm_testbed.identify.priors import dc_kernel

kmod = sys.modules["mpm_testbed.identify.kernel"]
s1mod = sys.modules["mpm_testbed.identify._kernel_stage1"]  # stage 1 of the kernel estimate
LAGS = 16


def _three_by_three_record(seed: int = 4, disturbance: bool = True):
    """A 3x3 loop under PI with a common disturbance (non-diagonal noise model)."""
    plant = three_by_three()
    rng = np.random.default_rng(seed)
    r = sim.random_steps(1200, [1.0] * 3, (10, 40), rng)
    kw = {}
    if disturbance:
        dist = sim.FOPTDModel([[1.0], [0.8], [0.6]], [[8.0], [6.0], [7.0]], [[0.0], [1.0], [2.0]])
        kw = {"disturbance_model": dist, "disturbance": sim.white(1200, 0.3, rng, channels=1)}
    res = sim.closed_loop(plant, PI((0.4, 0.4, 0.3), (4.0, 3.0, 5.0)), r, noise_std=0.05, rng=rng, **kw)
    return plant, res.r, res.u, res.y


def _stage1(r, u, y):
    run = Run("kernel", r, u, y, LAGS, None, None, {}, kmod._OPTIONS)
    n_fir = int(np.ceil(kmod.FIR_LAG_FACTOR * LAGS))
    return run.rec, s1mod.stage1(run.rec, None, kmod.DEFAULT_MAX_ORDER, n_fir, True, 0, 1), n_fir


def _problem(rec, s1, n_fir, i):
    """Output ``i``'s per-output problem from stage 1, the other outputs' noise plugged in."""
    ch = slice(i * rec.nu, (i + 1) * rec.nu)
    vhat = _decoupled.plugin_noise(rec.y, rec.u, s1.h1)
    return _decoupled.output_problem(rec.y, rec.u, s1.A, s1.Sigma, vhat, i, s1.t0, n_fir, s1.lo[ch])


def _dense_output(y, u, A, Sigma, h1, i, t0, n_fir, lo):
    """Output ``i``'s regression written out: every regressor column, plug-in by np.convolve."""
    n, ny = y.shape
    nu = u.shape[1]
    poly = np.r_[1.0, -A[:, i, i]]
    filt = np.column_stack([np.convolve(u[:, b], poly)[:n] for b in range(nu)])
    target = np.convolve(y[:, i], poly)[:n]
    for a in range(ny):
        if a == i:
            continue
        fit = sum(np.convolve(u[:, b], np.r_[0.0, h1[:, a, b]])[:n] for b in range(nu))
        target = target - np.convolve(y[:, a] - fit, np.r_[0.0, A[:, i, a]])[:n]
    s = 1.0 / np.sqrt(Sigma[i, i])
    cols = [s * filt[t0 - k : n - k, b] for b in range(nu) for k in range(lo[b] + 1, n_fir + 1)]
    return np.column_stack(cols), s * target[t0:]


def test_output_problem_matches_the_dense_regression():
    _, r, u, y = _three_by_three_record()
    rec, s1, n_fir = _stage1(r, u, y)
    for i in range(rec.ny):
        lo = s1.lo[i * rec.nu : (i + 1) * rec.nu]
        vhat = _decoupled.plugin_noise(rec.y, rec.u, s1.h1)
        pr = _decoupled.output_problem(rec.y, rec.u, s1.A, s1.Sigma, vhat, i, s1.t0, n_fir, lo)
        X, t = _dense_output(rec.y, rec.u, s1.A, s1.Sigma, s1.h1, i, s1.t0, n_fir, lo)
        scale = float(np.max(np.abs(X.T @ X)))
        np.testing.assert_allclose(pr.G, X.T @ X, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(pr.g, X.T @ t, rtol=0, atol=1e-10 * float(np.max(np.abs(X.T @ t))))
        assert pr.zz + pr.perp == pytest.approx(float(t @ t), rel=1e-10)
        assert pr.n_eq == t.size


def _diagonal_noise_model(rec, s1):
    """Stage 1 with the cross-output noise terms removed: ``Â`` and ``Σ`` diagonal."""
    A = s1.A * np.eye(rec.ny)[None]
    Sigma = np.diag(np.diag(s1.Sigma))
    yF = np.column_stack(
        [lfilter(np.r_[1.0, -A[:, i, i]], [1.0], rec.y[:, i])[s1.t0 :] for i in range(rec.ny)]
    )
    return replace(s1, A=A, Sigma=Sigma, yF=yF)


def test_per_output_posterior_is_the_coupled_one_under_a_per_output_noise_model():
    """Diagonal ``Â``, ``Σ``: the coupled P is block diagonal by output, so both posteriors agree."""
    _, r, u, y = _three_by_three_record()
    rec, s1, n_fir = _stage1(r, u, y)
    s1 = _diagonal_noise_model(rec, s1)
    Gk, bk, zz, perp, n_eq, _, _ = kmod._coupled_problem(rec, s1, n_fir)
    nb, nu = rec.ny * rec.nu, rec.nu
    rng = np.random.default_rng(0)
    logc, lam, rho = rng.uniform(-4, -1, nb), rng.uniform(0.6, 0.9, nb), rng.uniform(0.5, 0.95, nb)
    sk = s1.lo  # every channel from its earliest start: the layout's columns, no selection
    coupled = Marginal(Gk, bk, zz, perp, n_eq, n_fir - sk, "dc")
    _, _, _, L, th_c, _ = coupled.parts(np.r_[logc, lam, rho, 0.0])
    pinv_c = np.sum(np.linalg.inv(L) ** 2, axis=0)
    at = 0
    for i in range(rec.ny):
        ch = slice(i * nu, (i + 1) * nu)
        pr = _problem(rec, s1, n_fir, i)
        obj = Marginal(pr.G, pr.g, pr.zz, pr.perp, pr.n_eq, n_fir - sk[ch], "dc")
        _, _, _, Li, th_i, _ = obj.parts(np.r_[logc[ch], lam[ch], rho[ch], 0.0])
        m = th_i.size
        np.testing.assert_allclose(th_i, th_c[at : at + m], rtol=0, atol=1e-8 * np.max(np.abs(th_c)))
        np.testing.assert_allclose(np.sum(np.linalg.inv(Li) ** 2, axis=0), pinv_c[at : at + m], rtol=1e-8)
        at += m
    assert at == th_c.size


@pytest.fixture(scope="module")
def searched():
    """One output's problem and the Gauss-Seidel search's result on it."""
    _, r, u, y = _three_by_three_record()
    rec, s1, n_fir = _stage1(r, u, y)
    i, nu = 1, rec.nu
    ch = slice(i * nu, (i + 1) * nu)
    pr = _problem(rec, s1, n_fir, i)
    s2 = pr.perp / (pr.n_eq - int(np.sum(n_fir - s1.skip[ch])))
    x0 = s1mod.hyper_start(s1.h1[:, i : i + 1], s1.skip[ch], nu, s2, "dc")
    out = _decoupled.tune_output(pr, s1.skip[ch], s1.lo[ch], x0, "dc", 200, True)
    return pr, out, n_fir


def _active_problem(pr, skip, n_fir):
    cols = np.concatenate(
        [np.arange(pr.active(b, skip[b]).start, pr.active(b, skip[b]).stop) for b in range(skip.size)]
    )
    return Marginal(pr.G[np.ix_(cols, cols)], pr.g[cols], pr.zz, pr.perp, pr.n_eq, n_fir - skip, "dc")


def test_search_posterior_is_the_dense_posterior_at_its_hyperparameters(searched):
    """The factor assembled from the sweep's eliminations gives the posterior of a fresh factorisation."""
    pr, out, n_fir = searched
    obj = _active_problem(pr, out["skip"], n_fir)
    _, s2, _, L, theta, _ = obj.parts(out["x"])
    np.testing.assert_allclose(out["theta"], theta, rtol=0, atol=1e-8 * np.max(np.abs(theta)))
    np.testing.assert_allclose(out["pinv"], np.sum(np.linalg.inv(L) ** 2, axis=0), rtol=1e-7)
    assert out["s2"] == pytest.approx(s2, rel=1e-10)
    assert out["fun"] == pytest.approx(obj.value(out["x"]), rel=1e-12)


def _five_input_output_problem():
    """Output 1 of a 1x5 loop: enough channels for three levels of the sweep's halving."""
    rng = np.random.default_rng(11)
    n, nu = 900, 5
    u = rng.standard_normal((n, nu))
    plant = sim.FOPTDModel(
        [[1.0, -0.6, 0.4, 0.8, -0.3]], [[5.0, 3.0, 8.0, 4.0, 6.0]], [[1.0, 0.0, 2.0, 1.0, 3.0]]
    )
    y = plant.simulate(u) + 0.1 * rng.standard_normal((n, 1))
    rec, s1, n_fir = _stage1(u, u, y)  # open loop: the inputs are the excitation
    pr = _problem(rec, s1, n_fir, 0)
    s2 = pr.perp / (pr.n_eq - int(np.sum(n_fir - s1.skip)))
    return pr, s1.skip, s1.lo, s1mod.hyper_start(s1.h1, s1.skip, nu, s2, "dc")


@pytest.mark.parametrize("which", ["three inputs", "five inputs"])
def test_every_visit_sees_the_others_integrated_out_at_their_current_values(which, monkeypatch):
    """Oracle: each visit's ``[[S, r], [r', zz]]`` from a dense solve over the other channels, their
    priors from the DC kernel matrix itself, at the hyperparameters and starts they hold at that visit."""
    if which == "three inputs":
        _, r, u, y = _three_by_three_record()
        rec, s1, n_fir = _stage1(r, u, y)
        ch = slice(rec.nu, 2 * rec.nu)
        pr = _problem(rec, s1, n_fir, 1)
        s2 = pr.perp / (pr.n_eq - int(np.sum(n_fir - s1.skip[ch])))
        skip, lo, x0 = s1.skip[ch], s1.lo[ch], s1mod.hyper_start(s1.h1[:, 1:2], s1.skip[ch], rec.nu, s2, "dc")
    else:
        pr, skip, lo, x0 = _five_input_output_problem()
    seen = []
    visit = _decoupled._visit

    def spy(T, pr_, st, b, *args):
        seen.append((b, T.copy(), st.skip.copy(), st.gam.copy(), st.shape.copy()))
        return visit(T, pr_, st, b, *args)

    monkeypatch.setattr(_decoupled, "_visit", spy)
    _decoupled.tune_output(pr, skip, lo, x0, "dc", 200, True)
    nu = skip.size
    assert [b for b, *_ in seen] == list(range(nu))  # one Gauss-Seidel sweep, in channel order
    for b, T, sk, gam, shape in seen:
        others = [o for o in range(nu) if o != b]
        cols_o = np.concatenate(
            [np.arange(pr.active(o, sk[o]).start, pr.active(o, sk[o]).stop) for o in others]
        )
        Kinv = [np.linalg.inv(dc_kernel(pr.n_fir - sk[o], np.exp(gam[o]), *shape[:, o])) for o in others]
        at, P = 0, pr.G[np.ix_(cols_o, cols_o)].copy()
        for Ki in Kinv:
            P[at : at + Ki.shape[0], at : at + Ki.shape[0]] += Ki
            at += Ki.shape[0]
        cb = np.arange(pr.full(b).start, pr.full(b).stop)
        X = np.linalg.solve(P, np.column_stack([pr.G[np.ix_(cols_o, cb)], pr.g[cols_o]]))
        S = pr.G[np.ix_(cb, cb)] - pr.G[np.ix_(cb, cols_o)] @ X[:, :-1]
        rb = pr.g[cb] - pr.G[np.ix_(cb, cols_o)] @ X[:, -1]
        zz = pr.zz - pr.g[cols_o] @ X[:, -1]
        scale = float(np.max(np.abs(pr.G)))
        np.testing.assert_allclose(T[:-1, :-1], S, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(T[:-1, -1], rb, rtol=0, atol=1e-9 * float(np.max(np.abs(pr.g))))
        assert T[-1, -1] == pytest.approx(zz, rel=1e-9)


def test_search_reaches_the_joint_optimum(searched, monkeypatch):
    """A joint L-BFGS search from the result, run to a tight tolerance, gains < 0.5 in -2 log L."""
    pr, out, n_fir = searched
    obj = _active_problem(pr, out["skip"], n_fir)
    monkeypatch.setattr(sys.modules["mpm_testbed.identify._tc"], "FTOL_PROFILED", 1e-8)
    res, _ = fit_hyper(obj, None, out["s2"], 2000, x0=out["x"], profile=True)
    gain = (out["fun"] - float(res.fun)) * pr.n_eq
    assert -1e-6 <= gain < 0.5


def test_per_output_route_is_as_accurate_as_the_coupled_route():
    """White, independent measurement noise: both routes see the same model; the per-output one is
    no less accurate against the true plant and agrees with the coupled one on the strong channels."""
    plant, r, u, y = _three_by_three_record(seed=7, disturbance=False)
    h0 = plant.markov(LAGS)
    ests = {route: identify.kernel(r, u, y, lags=LAGS, route=route) for route in ("coupled", "per_output")}
    eta = {k: np.abs(e.h - h0).sum() / np.abs(h0).sum() for k, e in ests.items()}
    assert eta["per_output"] <= 1.1 * eta["coupled"]
    d = np.arange(3)
    strong = [np.asarray(e.h)[:, d, d] for e in ests.values()]
    assert np.abs(strong[0] - strong[1]).sum() < 0.1 * np.abs(h0[:, d, d]).sum()
    assert ests["per_output"].info["route"] == "per_output"
    assert ests["per_output"].stderr.shape == ests["coupled"].stderr.shape


def test_auto_route_is_coupled_while_small_and_per_output_beyond():
    assert kmod._route("auto", 2, 2, 120) == "coupled"
    assert kmod._route("auto", 1, 40, 120) == "per_output"  # one output: the same problem, a cheaper search
    assert kmod._route("auto", 10, 10, 120) == "per_output"
    assert kmod._route("coupled", 10, 10, 120) == "coupled"


def test_unknown_route_is_refused():
    _, r, u, y = _three_by_three_record()
    with pytest.raises(
        identify.IdentifyError, match=r"kernel: route = 'fast'; use 'auto', 'coupled' or 'per_output'"
    ):
        identify.kernel(r, u, y, lags=LAGS, route="fast")


def test_columnwise_stage1_stderr_equals_the_joint_one(monkeypatch):
    """Large stage-1 Jacobians are built per input column: same standard errors as the joint one."""
    _, r, u, y = _three_by_three_record()
    rec, s1, _ = _stage1(r, u, y)
    order = s1.order
    parts = s1mod.qr_parts(s1mod.past(np.hstack([rec.y, rec.u]), order, s1.t0, rec.n), rec.y[s1.t0 :])
    theta = s1mod.solve_triangular(parts[0], parts[1])
    A, B1 = s1mod.predictor.split(theta, rec.ny, rec.nu)
    h1 = s1mod.predictor.markov(A, B1, 20)
    joint = s1mod.markov_stderr(A, B1, h1, parts[0], s1.Sigma)
    monkeypatch.setattr(s1mod, "SE1_MAX_ENTRIES", 0)
    cols = s1mod.markov_stderr(A, B1, h1, parts[0], s1.Sigma)
    np.testing.assert_allclose(cols, joint, rtol=1e-10)


def test_qr_fallback_gives_the_gram_route_problem(monkeypatch):
    """Where the Gram route is inexact the explicit regressor is QR-factored: the same problem."""
    _, r, u, y = _three_by_three_record()
    rec, s1, n_fir = _stage1(r, u, y)
    vhat = _decoupled.plugin_noise(rec.y, rec.u, s1.h1)
    lo = s1.lo[: rec.nu]
    fast = _decoupled.output_problem(rec.y, rec.u, s1.A, s1.Sigma, vhat, 0, s1.t0, n_fir, lo)
    monkeypatch.setattr(sys.modules["mpm_testbed.identify._gram"], "GRAM_TOL", -1.0)
    slow = _decoupled.output_problem(rec.y, rec.u, s1.A, s1.Sigma, vhat, 0, s1.t0, n_fir, lo)
    np.testing.assert_allclose(slow.G, fast.G, rtol=0, atol=1e-9 * np.max(np.abs(fast.G)))
    np.testing.assert_allclose(slow.g, fast.g, rtol=0, atol=1e-9 * np.max(np.abs(fast.g)))
    assert slow.zz == pytest.approx(fast.zz, rel=1e-9)
    assert slow.perp == pytest.approx(fast.perp, rel=1e-6)


def test_measured_disturbance_is_a_channel_of_the_per_output_route():
    rng = np.random.default_rng(3)
    h = rng.standard_normal((8, 2, 3)) * np.exp(-0.3 * np.arange(8))[:, None, None]
    x = rng.standard_normal((600, 3))
    y = np.zeros((600, 2))  # y_t = Σ_k h_k x_{t-k}, the record starting at rest
    for k in range(1, 9):
        y[k:] += x[:-k] @ h[k - 1].T
    est = identify.kernel(x[:, :2], x[:, :2], y, lags=8, measured=x[:, 2:], route="per_output")
    assert est.h.shape == (8, 2, 3)
    np.testing.assert_allclose(est.h, h, atol=1e-4)
