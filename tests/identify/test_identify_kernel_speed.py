"""The fast ``kernel`` (structure "fir") data reduction against the plain dense one.

``identify.kernel`` never forms the whitened regressor: it builds ``Xw'Xw`` and
``Xw'yw`` from lag cross-products (FFT correlation plus a diagonal recursion),
picks the VARX order from a Gram matrix, and evaluates the marginal likelihood
with σ² profiled out.  The oracle here is a small reference kept in this file:
the explicit regressor matrices, QR-factored, fed to the same optimiser from the
same start - the estimate must agree to ~1e-8.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plants import PI, two_by_two, wood_berry
from records import assert_close, closed_loop_record
from scipy.linalg import block_diag, cholesky, qr, solve_triangular
from scipy.optimize import approx_fprime
from scipy.signal import lfilter

from mpm_testbed import identify, sim
from mpm_testbed.identify import _blocks as blocks
from mpm_testbed.identify import _gram as gram
from mpm_testbed.identify import _tc as tc
from mpm_testbed.identify import predictor
from mpm_testbed.identify._tc import Marginal, fit_hyper
from mpm_testbed.identify.hankel import past
from mpm_testbed.identify.varx import fit_orders

kmod = sys.modules["mpm_testbed.identify.kernel"]  # the module (the package re-exports the function)
s1mod = sys.modules["mpm_testbed.identify._kernel_stage1"]


def _record(plant, ctrl, n, seed, dwell):
    res = closed_loop_record(plant, ctrl, n, seed, dwell=dwell, disturbance_std=0.3)
    return res.r, res.u, res.y


def _three_by_three() -> sim.FOPTDModel:
    """Three outputs: the block search's last visit integrates out outputs on both sides of it."""
    gain = [[1.0, 0.3, 0.0], [0.2, 0.8, 0.25], [0.0, 0.3, 1.2]]
    tau = [[5.0, 7.0, 1.0], [6.0, 4.0, 8.0], [1.0, 5.0, 6.0]]
    delay = [[1.0, 2.0, 0.0], [3.0, 1.0, 2.0], [0.0, 2.0, 1.0]]
    return sim.FOPTDModel(gain, tau, delay)


RECORDS = {
    "two_by_two PI": lambda: (_record(two_by_two(False), PI((0.4, 0.3), (4.0, 3.0)), 900, 3, (10, 40)), 20),
    "three_by_three PI": lambda: (
        _record(_three_by_three(), PI((0.4, 0.4, 0.3), (4.0, 3.0, 5.0)), 1200, 4, (10, 40)),
        16,
    ),
    "wood_berry PI": lambda: (
        _record(wood_berry(), PI((0.375, -0.075), (8.29, 23.6)), 1500, 5, (30, 90)),
        30,
    ),
}


def reference_fir(r, u, y, lags):
    """The estimate as it was computed before the Gram route: every matrix explicit, QR everywhere."""
    ny, nu = y.shape[1], u.shape[1]
    w, nb, n_s = ny + nu, ny * nu, y.shape[0]
    N = int(np.ceil(kmod.FIR_LAG_FACTOR * lags))
    order = fit_orders(y, u, min(kmod.DEFAULT_MAX_ORDER, n_s // (1 + 3 * w) - 1), "bic")[0]
    t0 = N + order
    rows = n_s - t0
    Phi = past(np.hstack([y, u]), order, t0, n_s)
    Q1, R1 = qr(Phi, mode="economic")
    theta1 = solve_triangular(R1, Q1.T @ y[t0:])
    E1 = y[t0:] - Phi @ theta1
    Sigma = E1.T @ E1 / (rows - order * w)
    A, B1 = predictor.split(theta1, ny, nu)
    W = np.linalg.inv(cholesky(Sigma, lower=True))
    yF = y[t0:] - sum(y[t0 - j : n_s - j] @ A[j - 1].T for j in range(1, order + 1))
    Psi = np.zeros((ny, rows, ny, nu, N))
    for i in range(ny):
        for a in range(ny):
            v = lfilter(np.r_[float(i == a), -A[:, i, a]], [1.0], u, axis=0)
            for k in range(1, N + 1):
                Psi[i, :, a, :, k - 1] = v[t0 - k : n_s - k]
    h1 = predictor.markov(A, B1, N)
    se1 = predictor.stderr_shared(predictor.markov_jacobian(A, B1, h1), R1, Sigma)
    skip = np.zeros(nb, dtype=int)
    for ch in range(nb):
        sig = np.flatnonzero(np.abs(h1[:, ch // nu, ch % nu]) > s1mod.SIGNIFICANT * se1[:, ch // nu, ch % nu])
        skip[ch] = int(sig[0]) if sig.size else 0
    lo = np.zeros_like(skip)  # delay_search None (default): every earlier start, the regressor from lag 0
    keep_lo = np.concatenate([ch * N + np.arange(lo[ch], N) for ch in range(nb)])
    Xw = np.einsum("ij,jtp->itp", W, Psi.reshape(ny, rows, nb * N)[:, :, keep_lo])
    yw = (yF @ W.T).T.reshape(-1)
    Q, R = qr(Xw.reshape(ny * rows, keep_lo.size), mode="economic")
    z = Q.T @ yw
    perp = float(np.sum((yw - Q @ z) ** 2))

    def problem(sk):
        cols = np.concatenate([ch * N + np.arange(sk[ch], N) for ch in range(nb)])
        Rs = R[:, np.searchsorted(keep_lo, cols)]
        return Marginal(Rs.T @ Rs, Rs.T @ z, float(z @ z), perp, ny * rows, N - sk, "dc"), cols

    def posterior(sk, x):
        """``h, stderr`` (lags, outputs, inputs) at hyperparameters ``x``, prior starting at ``sk``."""
        obj, cols = problem(sk)
        _, s2, _, L, th, _ = obj.parts(x)
        Linv = solve_triangular(L, np.eye(cols.size), lower=True)
        full, se = np.zeros(nb * N), se1.transpose(1, 2, 0).reshape(-1).copy()
        full[cols], se[cols] = th, np.sqrt(s2 * np.sum(Linv**2, axis=0))
        return [v.reshape(ny, nu, N).transpose(2, 0, 1)[:lags] for v in (full, se)]

    return {
        "order": order,
        "skip": skip,
        "sigma": Sigma,
        "problem": problem,
        "posterior": posterior,
        "condition": float(np.max(np.abs(np.diag(R))) / np.min(np.abs(np.diag(R)))),
    }


def _spy_on_full_problems(monkeypatch) -> list:
    """Record the full stage-2 Marginal problem (all channels, at the stage-1 prior starts) of each estimate.

    With several outputs the estimator never builds it: the search and the posterior run
    on reduced, one-output problems (:mod:`identify._blocks`).  The spy builds it from the
    inputs handed to the search, as the single-output path does.
    """
    seen, search = [], blocks.block_search

    def spy(p, skip, lo, *rest):
        rr = blocks.runs(p.offs, lo, p.n_fir, skip, range(skip.size))
        seen.append(
            Marginal(
                blocks.take(p.Gk, rr, rr), p.bk[blocks.cols(rr)], p.zz, p.perp, p.n_eq, p.n_fir - skip, p.kern
            )
        )
        return search(p, skip, lo, *rest)

    monkeypatch.setattr(kmod, "block_search", spy)  # kernel binds the name at import
    return seen


@pytest.mark.parametrize("name", list(RECORDS), ids=list(RECORDS))
def test_fast_fir_reduction_and_posterior_match_the_dense_reference(name, monkeypatch):
    """Same marginal-likelihood inputs, and the same h and stderr at the hyperparameters found.

    The search itself (shared code) is not compared end to end: L-BFGS-B stops at a
    loose tolerance in a flat direction of c, where 1e-12 input differences can move
    its stopping point by more than 1e-8.
    """
    (r, u, y), lags = RECORDS[name]()
    ref = reference_fir(r, u, y, lags)
    seen = _spy_on_full_problems(monkeypatch)
    est = identify.kernel(r, u, y, lags=lags)
    assert est.info["prewhitening_order"] == ref["order"]
    assert seen[0].sizes == list(int(np.ceil(kmod.FIR_LAG_FACTOR * lags)) - ref["skip"])
    skip = est.info["skipped_lags"].ravel()
    fast, (slow, _) = seen[0], ref["problem"](ref["skip"])
    assert (fast.sizes, fast.N) == (slow.sizes, slow.N)
    assert_close(fast.RtR, slow.RtR, 1e-10)
    assert_close(fast.Pty, slow.Pty, 1e-10)
    assert fast.yty == pytest.approx(slow.yty, rel=1e-10)
    assert fast.zres == pytest.approx(slow.zres, rel=1e-8)
    hp = est.info["hyperparameters"]
    x = np.concatenate(
        [np.log(np.ravel(hp["c"])), np.ravel(hp["lambda"]), np.ravel(hp["rho"]), [np.log(hp["sigma2"])]]
    )
    h, se = ref["posterior"](skip, x)  # the dense posterior at the estimate's prior starts
    assert_close(est.h, h, 1e-8)
    assert_close(est.stderr, se, 1e-8)
    np.testing.assert_allclose(est.residual_std, np.sqrt(np.diag(ref["sigma"]) * hp["sigma2"]), rtol=1e-10)
    assert est.info["condition"] == pytest.approx(ref["condition"], rel=1e-8)


def test_without_stderr_the_block_search_gives_the_same_h():
    """stderr=False skips the posterior's inverses only: h is the same to the bit."""
    (r, u, y), lags = RECORDS["three_by_three PI"]()
    full, bare = identify.kernel(r, u, y, lags=lags), identify.kernel(r, u, y, lags=lags, stderr=False)
    assert bare.stderr is None and full.stderr is not None
    np.testing.assert_array_equal(bare.h, full.h)


def test_gram_route_and_qr_fallback_agree(monkeypatch):
    # GRAM_TOL < 0 sends the order search, stage 1 and stage 2 down the QR route
    (r, u, y), lags = RECORDS["two_by_two PI"]()
    seen = _spy_on_full_problems(monkeypatch)
    fast = identify.kernel(r, u, y, lags=lags)
    calls = len(seen)
    monkeypatch.setattr(gram, "GRAM_TOL", -1.0)
    slow = identify.kernel(r, u, y, lags=lags)
    assert fast.info["prewhitening_order"] == slow.info["prewhitening_order"]
    assert len(seen) == 2 * calls
    for a, b in zip(seen[:calls], seen[calls:], strict=True):
        assert a.sizes == b.sizes
        assert_close(a.RtR, b.RtR, 1e-10)
        assert_close(a.Pty, b.Pty, 1e-10)
        assert a.zres == pytest.approx(b.zres, rel=1e-8)
    # end to end only to the search's own tolerance (see the test above): rounding-level
    # input differences move L-BFGS-B's loose stopping point (measured ~2e-6 here)
    assert_close(fast.h, slow.h, 1e-4)
    assert_close(fast.stderr, slow.stderr, 1e-4)


@settings(max_examples=60, deadline=None)
@given(
    q=st.integers(0, 3),
    n_extra=st.integers(1, 60),
    m=st.integers(1, 4),
    lags=st.integers(1, 12),
    slack=st.integers(0, 5),
    p=st.integers(1, 3),
    seed=st.integers(0, 2**32 - 1),
)
def test_lag_gram_recursion_equals_the_explicit_cross_products(q, n_extra, m, lags, slack, p, seed):
    """One signal set (q = 0: the 2-D call) or a stack of q: the Gram of the regressors stacked
    one below the other, against the explicit matrices."""
    rng = np.random.default_rng(seed)
    start = lags + slack
    n = start + n_extra
    s = rng.standard_normal((max(q, 1), n, m)) * rng.uniform(0.1, 10.0, m)
    y = rng.standard_normal((max(q, 1), n - start, p))
    H = np.vstack([past(si, lags, start, n) for si in s])
    Y = y.reshape(-1, p)
    G, Hy = gram.lag_gram(s[0], lags, start, y[0]) if q == 0 else gram.lag_gram(s, lags, start, y)
    np.testing.assert_allclose(G, H.T @ H, rtol=0, atol=1e-12 * np.max(np.abs(H.T @ H)))
    np.testing.assert_allclose(
        Hy, H.T @ Y, rtol=0, atol=1e-12 * np.max(np.abs(H)) * np.max(np.abs(Y)) * len(Y)
    )


def _marginal(seed=0, n_rows=300, sizes=(6, 5)):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n_rows, sum(sizes)))
    y = X @ (0.8 ** np.arange(sum(sizes))) + 0.3 * rng.standard_normal(n_rows)
    Q, R = np.linalg.qr(X)
    z = Q.T @ y
    return Marginal(R.T @ R, R.T @ z, float(z @ z), float(y @ y - z @ z), n_rows, sizes, "dc")


def test_profiled_marginal_is_the_full_one_at_the_optimal_noise_scale():
    obj = _marginal()
    xr = np.array([np.log(2.0), np.log(0.5), 0.8, 0.7, 0.9, 0.3])
    val, g, x = obj.profiled(xr)
    full_val, full_g = obj.value_grad(x)
    assert val == pytest.approx(full_val, rel=1e-12)
    np.testing.assert_allclose(g, full_g[:-1], rtol=1e-10)
    # σ² optimal along fixed c/σ²: the log σ² + Σ log c direction is stationary
    assert abs(full_g[-1] + full_g[: obj.nb].sum()) < 1e-9
    # and the full objective at other σ² (same c/σ²) is higher
    for d in (-0.3, 0.3):
        other = x.copy()
        other[: obj.nb] += d
        other[-1] += d
        assert obj.value_grad(other)[0] > val
    fd = approx_fprime(xr, lambda v: obj.profiled(v, grad=False)[0], 1e-7)
    np.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-6)
    assert obj.value(x) == pytest.approx(full_val, rel=1e-12)
    assert obj.profiled(xr, grad=False)[0] == pytest.approx(val, rel=1e-12)


def test_profiled_search_reaches_the_full_search_optimum(monkeypatch):
    obj = _marginal(seed=3)
    x0 = np.array([0.0, 0.0, 0.8, 0.8, 0.9, 0.9, np.log(0.1)])
    full, _ = fit_hyper(obj, None, 0.1, 500, x0=x0)
    loose, _ = fit_hyper(obj, None, 0.1, 500, x0=x0, profile=True)
    # the default stop (progress < 1e-2 in -2 log L per iteration) ends within a
    # statistically irrelevant distance (< 0.5 in -2 log L) of the optimum
    assert loose.fun * obj.N < full.fun * obj.N + 0.5
    monkeypatch.setattr(tc, "FTOL_PROFILED", 1e-10)
    tight, _ = fit_hyper(obj, None, 0.1, 500, x0=x0, profile=True)
    assert tight.x.shape == full.x.shape
    assert tight.fun * obj.N < full.fun * obj.N + 1e-3
    np.testing.assert_allclose(tight.x[2:], full.x[2:], atol=1e-3)  # λ, ρ, log σ² (log c is flat)


def test_whiten_integrates_blocks_out_exactly():
    """Reduced problem + log det of the integrated-out covariance = the full -2 log L (dense oracle)."""
    rng = np.random.default_rng(7)
    n_rows, sizes = 80, (6, 5, 4, 3)
    X = rng.standard_normal((n_rows, sum(sizes)))
    y = X @ (0.8 ** np.arange(sum(sizes))) + 0.3 * rng.standard_normal(n_rows)
    Q, R = np.linalg.qr(X)
    z = Q.T @ y
    G, b, zz, perp = R.T @ R, R.T @ z, float(z @ z), float(y @ y - z @ z)
    logc, lam, rho, s2 = np.log([2.0, 0.5, 1.5, 0.7]), [0.8, 0.7, 0.9, 0.6], [0.9, 0.3, 0.5, 0.8], 0.2
    g, o = slice(0, 11), slice(11, 18)
    other = Marginal(G[o, o], b[o], zz, perp, n_rows, sizes[2:], "dc")
    C, w, _, logdet = other.whiten(np.r_[logc[2:] - np.log(s2), lam[2:], rho[2:]], G[o, g])
    red = Marginal(G[g, g] - C.T @ C, b[g] - C.T @ w, zz - w @ w, perp, n_rows, sizes[:2], "dc")
    val = red.value(np.r_[logc[:2], lam[:2], rho[:2], np.log(s2)]) * n_rows
    Ks = [tc.dc_kernel(m, np.exp(logc[i]), lam[i], rho[i]) for i, m in enumerate(sizes)]
    K = block_diag(*Ks)
    Sigma = s2 * np.eye(n_rows) + X @ K @ X.T
    full = np.linalg.slogdet(Sigma)[1] + y @ np.linalg.solve(Sigma, y)
    S_o = np.eye(n_rows) + X[:, o] @ K[o, o] @ X[:, o].T / s2  # the whitening of the integrated-out block
    assert val == pytest.approx(full - np.linalg.slogdet(S_o)[1], rel=1e-10)
    # log det(I + Φ_o K_o Φ_o'/σ²) = log det K_o(γ) + log det P_oo: the constant whiten reports
    assert logdet == pytest.approx(np.linalg.slogdet(S_o)[1], rel=1e-10)


def test_block_search_ends_near_the_joint_optimum():
    """The per-output search leaves little to gain for a joint search of the full problem."""
    (r, u, y), lags = RECORDS["wood_berry PI"]()
    est = identify.kernel(r, u, y, lags=lags)
    hp = est.info["hyperparameters"]
    x = np.concatenate(
        [np.log(np.ravel(hp["c"])), np.ravel(hp["lambda"]), np.ravel(hp["rho"]), [np.log(hp["sigma2"])]]
    )
    ref = reference_fir(r, u, y, lags)
    obj = ref["problem"](est.info["skipped_lags"].ravel())[0]
    assert obj.value(x) == pytest.approx(hp["objective"], rel=1e-10)
    joint, _ = fit_hyper(obj, None, hp["sigma2"], 500, x0=x, profile=True)
    # -2 log L: the joint search improves on the block search by less than 1 (statistically nothing)
    assert obj.N * (hp["objective"] - joint.fun) < 1.0
