"""An independent DMC oracle for the MPC tests (imported by ``test_mpc*.py``), and its own checks.

Built only from ``FOPTDModel.step_response`` and ``FOPTDModel.simulate``
(scipy ``lfilter``), never from :mod:`mpc`: the dynamic matrix with explicit
loops, the free response by simulating the input history with the last input
held, and the DMC output bias.
"""

from __future__ import annotations

import control
import numpy as np
import qpsolvers
import scipy.sparse as sp


def dynamic_matrix(model, P: int, M: int) -> np.ndarray:
    """``Su`` with block ``(j, l)`` = step response after ``j - l + 1`` samples (0 if ``j < l``)."""
    ny, nu = model.shape
    s = model.step_response(P)
    su = np.zeros((P * ny, M * nu))
    for j in range(P):
        for l in range(min(j + 1, M)):
            su[j * ny : (j + 1) * ny, l * nu : (l + 1) * nu] = s[j - l]
    return su


def tracking_error(model, P: int, u_hist: np.ndarray, y: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``e = r - (free response + bias)`` stacked over ``j = 1..P``.

    ``u_hist`` is ``u[0..k-1]``, shape ``(k, inputs)`` (``k`` may be 0).
    """
    nu = model.n_inputs
    k = u_hist.shape[0]
    last = u_hist[-1] if k else np.zeros(nu)
    uu = np.vstack([u_hist, np.tile(last, (P + 1, 1))])
    ysim = model.simulate(uu)
    bias = y - ysim[k]
    free = ysim[k + 1 : k + P + 1] + bias
    return (np.asarray(r)[None, :] - free).ravel()


def weights(model, P: int, M: int, output_weight, move_weight):
    ny, nu = model.shape
    q = np.tile(np.broadcast_to(np.asarray(output_weight, float), (ny,)), P)
    w = np.tile(np.broadcast_to(np.asarray(move_weight, float), (nu,)), M)
    return np.diag(q), np.diag(w)


def dmc_moves(model, settings, u_hist, y, r) -> np.ndarray:
    """Closed-form unconstrained DMC moves ``(Su'Q Su + R)^-1 Su'Q e``, shape ``(M * inputs,)``."""
    P, M = settings.prediction_horizon, settings.control_horizon
    su = dynamic_matrix(model, P, M)
    Q, R = weights(model, P, M, settings.output_weight, settings.move_weight)
    e = tracking_error(model, P, u_hist, y, r)
    return np.linalg.solve(su.T @ Q @ su + R, su.T @ Q @ e)


def qp_moves(model, settings, u_hist, y, r, solver: str = "daqp") -> np.ndarray:
    """The constrained QP's moves from a second solver through qpsolvers."""
    nu = model.n_inputs
    P, M = settings.prediction_horizon, settings.control_horizon
    su = dynamic_matrix(model, P, M)
    Q, R = weights(model, P, M, settings.output_weight, settings.move_weight)
    e = tracking_error(model, P, u_hist, y, r)
    u_prev = u_hist[-1] if u_hist.shape[0] else np.zeros(nu)
    bc = lambda v: np.tile(np.broadcast_to(np.asarray(v, float), (nu,)), M)  # noqa: E731
    du, lo, hi = bc(settings.du_max), bc(settings.u_min), bc(settings.u_max)
    cum = np.kron(np.tril(np.ones((M, M))), np.eye(nu))
    G = np.vstack([cum, -cum])
    h = np.concatenate([hi - np.tile(u_prev, M), -(lo - np.tile(u_prev, M))])
    ok = np.isfinite(h)
    H, G = su.T @ Q @ su + R, G[ok]
    if solver not in qpsolvers.dense_solvers:
        H, G = sp.csc_matrix(H), sp.csc_matrix(G)
    x = qpsolvers.solve_qp(H, -su.T @ Q @ e, G, h[ok], lb=-du, ub=du, solver=solver)
    assert x is not None, "oracle QP did not solve"
    return x


# ------------------------------------------------------- checks of the oracle
def test_oracle_free_response_matches_python_control():
    """The oracle's prediction pieces agree with python-control's simulation of the same model."""
    from plants import wood_berry

    m = wood_berry()
    rng = np.random.default_rng(0)
    P, k = 15, 12
    u_hist = rng.normal(size=(k, 2))
    y = rng.normal(size=2)
    e = tracking_error(m, P, u_hist, y, np.zeros(2))
    uu = np.vstack([u_hist, np.tile(u_hist[-1], (P + 1, 1))])
    ctl = control.forced_response(m.to_control(), T=np.arange(k + P + 1), U=uu.T).outputs.T
    free = ctl[k + 1 : k + P + 1] + (y - ctl[k])
    np.testing.assert_allclose(e, -free.ravel(), atol=1e-10)


def test_oracle_dynamic_matrix_is_the_step_response_toeplitz():
    from plants import siso

    su = dynamic_matrix(siso(2.0, 4.0, 1.0), 5, 3)
    a = np.exp(-1 / 4)
    s = [0.0] + [2.0 * (1 - a**m) for m in range(1, 5)]  # step response after j samples, delay 1
    expected = np.array([[s[max(j - l, 0)] if j >= l else 0.0 for l in range(3)] for j in range(5)])
    np.testing.assert_allclose(su, expected, atol=1e-14)
