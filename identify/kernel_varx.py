"""The ``structure="varx"`` route of :func:`identify.kernel`: TC/DC priors on the VARX predictor itself.

Per output, one kernel per regressor channel (order 20 by default); ``h`` by the
recursion of :func:`identify.predictor.markov`; standard errors from the
posterior covariance by linearisation.  See :mod:`identify.kernel` for the
default ``"fir"`` route and the comparison of both.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lstsq

from . import predictor
from ._common import Run
from ._gram import qr_parts
from ._tc import Marginal, fit_hyper
from .checks import check_rank
from .errors import InsufficientExcitation
from .hankel import past

__all__ = ["kernel_varx", "DEFAULT_ORDER"]

# Lags per regressor channel for structure="varx".  The predictor decays much
# faster than the plant; on the Wood-Berry benchmark (6 seeds) orders 20, 40 and
# 80 gave mean η0 (0.047, 0.062, 0.127, 0.072), (0.060, 0.066, 0.145, 0.080) and
# (0.060, 0.064, 0.144, 0.079): the prior does not fully tame extra lags.
DEFAULT_ORDER = 20


def kernel_varx(run: Run, order, max_iter: int, want_se: bool, kern: str):
    """``(h, stderr, settings, residual_std, info, converged)`` of the kernel-regularised VARX predictor."""
    rec = run.rec
    ny, nu = rec.ny, rec.nu
    m = DEFAULT_ORDER if order is None else order
    w = ny + nu
    n_par = m * w
    n_rows = rec.n - m
    if n_rows <= n_par:
        raise InsufficientExcitation(
            f"kernel: order = {m} needs more than {n_par + m} samples, got {rec.n}; lower the order"
        )
    Phi = past(np.hstack([rec.y, rec.u]), m, m, rec.n)
    # channel-major blocks, inputs first: R's leading block is then the QR of the input
    # lags alone, whose rank is what identifiability needs (the output lags may be
    # collinear with them - e.g. noise-free data - which the prior resolves).
    chans = np.r_[np.arange(ny, w), np.arange(ny)]
    perm = (np.arange(m)[None, :] * w + chans[:, None]).ravel()
    R, Z, zres = qr_parts(Phi[:, perm], rec.y[m:])
    cond = check_rank("kernel", R[: m * nu, : m * nu], f"order-{m} input-lag regressor matrix")
    RtR = R.T @ R
    theta_ls = lstsq(R, Z, check_finite=False, lapack_driver="gelsy")[0]
    theta_cm = np.zeros((n_par, ny))
    factors, hyper, ok = [], [], []
    for i in range(ny):
        obj = Marginal(RtR, R.T @ Z[:, i], float(Z[:, i] @ Z[:, i]), float(zres[i]), n_rows, [m] * w, kern)
        s2_ls = max(float(zres[i]) / max(n_rows - n_par, 1), 1e-12 * float(np.var(rec.y[:, i])))
        res, (c, s2, _, L, th, _) = fit_hyper(obj, theta_ls[:, i], s2_ls, max_iter)
        theta_cm[:, i] = th
        factors.append((L, s2))
        ok.append(res.success)
        hyper.append(
            {
                "c": c.tolist(),
                "blocks": [f"{s} lags" for s in rec.input_names + rec.output_names],
                "lambda": res.x[w : 2 * w].tolist(),
                **({"rho": res.x[2 * w : 3 * w].tolist()} if kern == "dc" else {}),
                "sigma2": float(s2),
                "objective": float(res.fun),
                "iterations": int(res.nit),
                "converged": bool(res.success),
            }
        )
    theta = np.empty_like(theta_cm)
    theta[perm] = theta_cm
    A, B = predictor.split(theta, ny, nu)
    h = predictor.markov(A, B, run.lags)
    se = None
    if want_se:
        J = predictor.markov_jacobian(A, B, h)
        se = predictor.stderr_per_output(J, factors, perm)
    settings = {"structure": "varx", "order": m, "kernel": kern.upper(), "max_iter": max_iter}
    resid = np.sqrt([hp["sigma2"] for hp in hyper])
    return h, se, settings, resid, {"hyperparameters": hyper, "condition": cond}, ok
