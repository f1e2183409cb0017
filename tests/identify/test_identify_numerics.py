"""identify's numerics against independent oracles: the Markov recursion and its Jacobian, the closed-form
TC/DC kernel inverses, the marginal likelihood and its gradient, and the standard errors.

Split from ``test_identify.py`` (recovery and user errors) to keep modules small.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from records import FIR_LAGS as LAGS
from records import fir_record
from scipy.optimize import approx_fprime

from mpm_testbed.identify import kernel, subspace, varx
from mpm_testbed.identify._tc import Marginal, dc_kernel, dc_precision, tc_kernel, tc_precision
from mpm_testbed.identify._triangular import inv_upper
from mpm_testbed.identify.predictor import markov, markov_jacobian


# ------------------------------------------------------------------ oracles of the numerics
def simulate_varx(A, B, u):
    """Oracle: run y_t = Σ A_k y_{t-k} + Σ B_k u_{t-k} forward."""
    n = u.shape[0]
    y = np.zeros((n, A.shape[1]))
    for t in range(n):
        for k in range(1, A.shape[0] + 1):
            if t - k >= 0:
                y[t] += A[k - 1] @ y[t - k] + B[k - 1] @ u[t - k]
    return y


@settings(max_examples=15, deadline=None)
@given(st.integers(1, 4), st.integers(1, 3), st.integers(1, 3), st.integers(0, 10_000))
def test_predictor_markov_is_the_impulse_response(n, ny, nu, seed):
    rng = np.random.default_rng(seed)
    A = 0.3 * rng.standard_normal((n, ny, ny)) / n
    B = rng.standard_normal((n, ny, nu))
    lags = 12
    h = markov(A, B, lags)
    for j in range(nu):
        imp = np.zeros((lags + 1, nu))
        imp[0, j] = 1.0
        y = simulate_varx(A, B, imp)
        np.testing.assert_allclose(h[:, :, j], y[1:], atol=1e-10)


def test_markov_jacobian_matches_finite_differences():
    rng = np.random.default_rng(5)
    n, ny, nu, lags = 3, 2, 2, 7
    w = ny + nu
    theta = 0.3 * rng.standard_normal((n * w, ny))

    def h_of(t):
        blocks = t.reshape(n, w, ny).transpose(0, 2, 1)
        return markov(blocks[:, :, :ny], blocks[:, :, ny:], lags)

    blocks = theta.reshape(n, w, ny).transpose(0, 2, 1)
    J = markov_jacobian(blocks[:, :, :ny], blocks[:, :, ny:], h_of(theta))
    for p in range(n * w):
        for a in range(ny):
            d = np.zeros_like(theta)
            d[p, a] = 1e-6
            fd = (h_of(theta + d) - h_of(theta - d)) / 2e-6
            np.testing.assert_allclose(J[:, :, :, a, p], fd, atol=1e-7)


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 260), st.sampled_from([1, 2, 7, 96]), st.integers(0, 10_000))
def test_blocked_upper_inverse_is_the_inverse(n, leaf, seed):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n + 5, n))
    U = np.linalg.cholesky(X.T @ X + np.eye(n)).T  # upper, zeros below, well conditioned
    V, info = inv_upper(np.asfortranarray(U), leaf)
    assert info == 0
    assert np.allclose(np.tril(V, -1), 0.0)  # a clean factor gives a clean inverse
    np.testing.assert_allclose(V @ U, np.eye(n), atol=1e-10 * np.linalg.cond(U))
    np.testing.assert_allclose(V, np.linalg.inv(U), rtol=0, atol=1e-10 * np.abs(V).max() * np.linalg.cond(U))


@pytest.mark.parametrize("zero_at", [0, 5, 6, 12])
def test_blocked_upper_inverse_reports_the_first_zero_pivot(zero_at):
    U = np.triu(np.ones((13, 13))) + np.eye(13)
    U[zero_at, zero_at] = 0.0
    U[12, 12] = 0.0  # a later zero must not be the one reported (first zero is zero_at)
    assert inv_upper(np.asfortranarray(U), leaf=2)[1] == zero_at + 1


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 12), st.floats(0.5, 0.995), st.floats(0.01, 100.0))
def test_tc_precision_is_the_inverse(m, lam, c):
    K = tc_kernel(m, c, lam)
    Q = tc_precision(m, c, lam)
    np.testing.assert_allclose(Q @ K, np.eye(m), atol=1e-8 * np.abs(Q).max() * np.abs(K).max())
    assert np.allclose(np.diag(Q, 2), 0.0) if m > 2 else True


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 12), st.floats(0.5, 0.995), st.floats(-0.99, 0.999), st.floats(0.01, 100.0))
def test_dc_precision_is_the_inverse(m, lam, rho, c):
    K = dc_kernel(m, c, lam, rho)
    Q = dc_precision(m, c, lam, rho)
    # DC with ρ = √λ is TC (independent closed form)
    np.testing.assert_allclose(dc_kernel(m, c, lam, np.sqrt(lam)), tc_kernel(m, c, lam), rtol=1e-12)
    cond = np.linalg.cond(K)
    np.testing.assert_allclose(Q @ K, np.eye(m), atol=1e-9 * cond)
    assert np.allclose(np.diag(Q, 2), 0.0) if m > 2 else True


# per kernel: the seed, the hyperparameters x = [log c, λ, (ρ,) log σ²] and each block's dense kernel
_ML_CASES = {
    "tc": (2, [np.log(0.5), np.log(2.0), 0.8, 0.7, np.log(0.05)], [(0.5, 0.8), (2.0, 0.7)]),
    "dc": (
        3,
        [np.log(0.5), np.log(2.0), 0.8, 0.7, 0.95, -0.3, np.log(0.05)],
        [(0.5, 0.8, 0.95), (2.0, 0.7, -0.3)],
    ),
}


@pytest.mark.parametrize("kernel", list(_ML_CASES))
def test_marginal_likelihood_against_dense_formula_and_gradient(kernel):
    seed, x, blocks = _ML_CASES[kernel]
    rng = np.random.default_rng(seed)
    N, sizes = 60, [5, 4]
    n = sum(sizes)
    Phi = rng.standard_normal((N, n))
    y = Phi @ rng.standard_normal(n) * 0.3 + 0.2 * rng.standard_normal(N)
    Q, R = np.linalg.qr(Phi)
    z = Q.T @ y
    obj = Marginal(R.T @ R, R.T @ z, float(z @ z), float(y @ y - z @ z), N, sizes, kernel)
    x = np.array(x)
    val, grad = obj.value_grad(x)
    # oracle: the dense Gaussian log-density of y ~ N(0, Φ K Φ' + σ² I)
    dense_kernel = {"tc": tc_kernel, "dc": dc_kernel}[kernel]
    K = np.zeros((n, n))
    K[:5, :5] = dense_kernel(5, *blocks[0])
    K[5:, 5:] = dense_kernel(4, *blocks[1])
    S = Phi @ K @ Phi.T + 0.05 * np.eye(N)
    dense = np.linalg.slogdet(S)[1] + y @ np.linalg.solve(S, y)
    assert val * N == pytest.approx(dense, rel=1e-9)
    fd = approx_fprime(x, lambda v: obj.value_grad(v)[0], 1e-7)
    np.testing.assert_allclose(grad, fd, rtol=1e-4, atol=1e-6)


def test_stderr_shapes_and_positivity():
    rng = np.random.default_rng(101)  # not fir_record's seed: the noise must be independent of u
    u, _, y, _ = fir_record(seed=1)
    y = y + 0.1 * rng.standard_normal(y.shape)
    for fn in (varx, kernel):
        est = fn(u, u, y, lags=LAGS)
        assert est.stderr.shape == est.h.shape and np.all(est.stderr > 0)
        assert est.residual_std == pytest.approx([0.1, 0.1], rel=0.2)
    assert subspace(u, u, y, lags=LAGS).stderr is None


def test_varx_stderr_matches_least_squares_formula_for_an_fir():
    # order fixed, y on u only through B: with A estimated too, the h_1 standard error of a
    # given order equals the textbook LS one computed directly from the regressor matrix
    rng = np.random.default_rng(104)
    u, _, y, _ = fir_record(seed=4)
    y = y + 0.05 * rng.standard_normal(y.shape)
    est = varx(u, u, y, lags=LAGS, order=LAGS)
    X = np.hstack([np.hstack([y[LAGS - k : -k], u[LAGS - k : -k]]) for k in range(1, LAGS + 1)])
    res = y[LAGS:] - X @ np.linalg.lstsq(X, y[LAGS:], rcond=None)[0]
    s2 = (res**2).sum(0) / (X.shape[0] - X.shape[1])
    cov = np.linalg.inv(X.T @ X)  # oracle only: the package never forms this inverse
    for i in range(2):
        for j in range(2):
            assert est.stderr[0, i, j] == pytest.approx(np.sqrt(s2[i] * cov[2 + j, 2 + j]), rel=1e-8)
