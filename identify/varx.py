"""Predictor-based VARX (the PBSID / SSARX family) for closed-loop data.

A high-order VARX of ``y`` on past ``y`` and past ``u`` estimates the plant's
one-step predictor.  Its regressors are all strictly in the past of the
innovation ``e_t``, so least squares stays consistent under feedback and
coloured disturbances (the predictor whitens them as the order grows);
the plant's Markov parameters follow from :func:`identify.predictor.markov`.

References
----------
Chiuso, A. (2007). The role of vector autoregressive modeling in predictor-based
subspace identification. Automatica 43(6), 1034-1048.
Ljung, L. and McKelvey, T. (1996). Subspace identification from closed loop data.
Signal Processing 52(2), 209-215.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import qr, solve_triangular

from . import predictor
from ._common import Run, whole
from .checks import check_rank
from .errors import IdentifyError, InsufficientExcitation
from .hankel import past
from .result import MarkovEstimate

__all__ = ["varx", "fit_orders"]

# Largest VARX order searched by default; the criterion usually stops far below.
DEFAULT_MAX_ORDER = 40
# A residual below this share of the output energy is rounding error (noise-free data).
EXACT_FIT = 1e-20
# Rows per regressor the order search insists on (keeps the covariance estimate sane).
ROWS_PER_PARAM = 3

_OPTIONS = {"order": None, "max_order": DEFAULT_MAX_ORDER, "criterion": "bic", "stderr": True}


def select_order(
    Z: np.ndarray, perp: np.ndarray, n_rows: int, w: int, max_order: int, criterion: str, scale=None
):
    """``(order, crit)`` from one factorisation of the lag-major order-``max_order`` regressor.

    ``Z`` = ``Q' Y`` (params, ny), ``perp`` the residual cross-product beyond all
    regressors, ``w`` channels per lag.  With ``scale`` (the output energy) the first
    order whose residual is ``<= EXACT_FIT * scale`` wins (noise-free data); otherwise
    the criterion's minimum (see :func:`fit_orders`).
    """
    ny = Z.shape[1]
    crit = np.full(max_order, np.inf)
    exact = None
    for k in range(1, max_order + 1):
        rest = Z[k * w :]
        S = (perp + rest.T @ rest) / n_rows
        if scale is not None and exact is None and np.trace(S) * n_rows <= EXACT_FIT * scale:
            exact = k  # noise-free data: the first order that fits to rounding error
        sign, logdet = np.linalg.slogdet(S)
        logdet = logdet if sign > 0 else -np.inf
        npar = k * w * ny
        pen = npar * np.log(n_rows) if criterion == "bic" else 2.0 * npar
        crit[k - 1] = n_rows * logdet + pen
    order = exact if exact is not None else int(np.argmin(crit)) + 1
    return order, crit


def fit_orders(y: np.ndarray, u: np.ndarray, max_order: int, criterion: str, method: str = "varx"):
    """Least-squares VARX fits of every order ``1..max_order`` from one QR.

    All orders use the same rows ``t = max_order .. samples-1`` and lag-major
    regressors, so order ``k``'s regressor is the first ``k (ny + nu)`` columns
    and its residual is read off the same factorisation.

    Returns
    -------
    order : int
        The first order whose residual is rounding error (``<= 1e-20`` of the
        output energy: noise-free data), otherwise the order minimising the
        criterion (``"bic"``: ``N log det Σ + p log N``, ``"aic"``: ``N log det Σ + 2 p``;
        ``p`` = number of parameters).
    crit : (max_order,) ndarray
    R : (params, params) ndarray, Z : (params, ny) ndarray, perp : (ny, ny) ndarray
        ``R`` factor, ``Q' Y`` and the residual cross-product beyond all regressors.
    n_rows : int
    """
    ny, nu = y.shape[1], u.shape[1]
    w = ny + nu
    n = y.shape[0]
    n_rows = n - max_order
    Phi = past(np.hstack([y, u]), max_order, max_order, n)
    Y = y[max_order:]
    Q, R = qr(Phi, mode="economic", check_finite=False)
    Z = Q.T @ Y
    E = Y - Q @ Z
    perp = E.T @ E
    order, crit = select_order(Z, perp, n_rows, w, max_order, criterion, scale=float(np.trace(Y.T @ Y)))
    return order, crit, R, Z, perp, n_rows


def varx(r, u, y, *, lags: int = 80, measured=None, u_limits=None, **options) -> MarkovEstimate:
    """Markov parameters from a high-order VARX predictor.

    Parameters
    ----------
    r : (samples, setpoints) array_like
        Setpoints (used by the excitation check; the VARX itself needs only
        ``u`` and ``y``, which are informative because ``r`` moves).
    u : (samples, inputs) array_like
    y : (samples, outputs) array_like
    lags : int
        Number N of Markov parameters returned.
    measured : (samples, k) array_like, optional
        Measured disturbances, identified as extra input channels.
    u_limits : (u_min, u_max), optional
        Per-input bounds for the saturation share.
    **options
        ``order`` (int: fixed VARX order), ``max_order`` (int, default 40: the
        search range is ``1..max_order``, capped so that there are at least 3
        rows per parameter), ``criterion`` (``"bic"`` default, or ``"aic"``),
        ``stderr`` (bool, default True), and the common options
        ``output_names``, ``input_names``, ``measured_names``,
        ``min_setpoint_changes``, ``saturation_warn_share``.

    Returns
    -------
    MarkovEstimate
        ``stderr`` is the delta-method standard error: ``cov(θ) = Σ ⊗ (Φ'Φ)^{-1}``
        propagated through the recursion of :func:`identify.predictor.markov`.
        ``info`` holds ``order`` and the criterion values.

    Raises
    ------
    IdentifyError, InsufficientExcitation
    """
    run = Run("varx", r, u, y, lags, measured, u_limits, options, _OPTIONS)
    o = run.opts
    rec = run.rec
    if o["criterion"] not in ("bic", "aic"):
        raise IdentifyError(f"varx: criterion = {o['criterion']!r}; use 'bic' or 'aic'")
    order = whole("varx", "order", o["order"], allow_none=True)
    w = rec.ny + rec.nu
    if order is None:
        max_order = whole("varx", "max_order", o["max_order"])
        cap = (rec.n // (1 + ROWS_PER_PARAM * w)) - 1
        max_order = min(max_order, cap)
        if max_order < 1:
            raise InsufficientExcitation(
                f"varx: {rec.n} samples are too few for a VARX with {w} regressor channels;"
                f" at least {2 * (1 + ROWS_PER_PARAM * w)} needed"
            )
    else:
        max_order = order
        if rec.n - order <= order * w:
            raise InsufficientExcitation(
                f"varx: order = {order} needs more than {order * w + order} samples, got {rec.n}"
            )
    chosen, crit, R, Z, perp, n_rows = fit_orders(rec.y, rec.u, max_order, o["criterion"])
    if order is not None:
        chosen = order
    p = chosen * w
    Rk = R[:p, :p]
    cond = check_rank("varx", Rk, f"order-{chosen} VARX regressor matrix")
    theta = solve_triangular(Rk, Z[:p], check_finite=False)
    rest = Z[p:]
    dof = max(n_rows - p, 1)
    sigma = (perp + rest.T @ rest) / dof
    A, B = predictor.split(theta, rec.ny, rec.nu)
    h = predictor.markov(A, B, run.lags)
    se = None
    if o["stderr"]:
        J = predictor.markov_jacobian(A, B, h)
        se = predictor.stderr_shared(J, Rk, sigma)
    return run.result(
        h,
        se,
        {"order": chosen, "criterion": o["criterion"] if order is None else "given", "max_order": max_order},
        residual_std=np.sqrt(np.diag(sigma)),
        info={"order": chosen, "criterion_values": crit, "condition": cond},
    )
