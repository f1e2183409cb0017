"""Closed-loop subspace estimate of the Markov parameters, as in the paper (Eqs. 8-14).

With ``W_p = [Y_p; U_p; R_p]`` the past and ``R_f`` the future setpoints,
regress (Eq. 13)

    Y_f = L_y W_p + L_yr R_f + noise,      U_f = L_u W_p + L_ur R_f + noise,

by one least-squares solve of the joint data matrix, then (Eq. 14)
``L_u = L_yr (L_ur)^+`` is the block-lower-triangular Toeplitz matrix of the
plant's Markov parameters (the pseudo-inverse when there are more setpoints
than inputs).  Measured disturbances are both extra inputs and extra
instruments.  Because ``y_t`` depends on ``u`` only up to ``t-1`` (no
feedthrough), block ``(i, j)`` of ``L_u`` is ``h_{i-j}``, and the future
horizon is ``f = lags + 1``.

References
----------
Huang, B. and Kadali, R. (2008). Dynamic Modeling, Predictive Control and
Performance Monitoring: A Data-driven Subspace Approach. Springer, ch. 3-4.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lstsq, qr

from ._common import Run, whole
from .checks import check_rank
from .errors import IdentifyError, InsufficientExcitation
from .hankel import future, past
from .result import MarkovEstimate
from .varx import fit_orders

__all__ = ["subspace", "read_toeplitz"]

# The past horizon p is the VARX order chosen by BIC on the same record (searched
# up to this value): the past must be long enough to stand in for the state,
# which is exactly what the predictor order measures (Chiuso 2007).
DEFAULT_MAX_PAST = 20
# Reading h out of L_u: averaging the f - k blocks of the k-th block sub-diagonal
# ("diagonal", default) uses every estimated block; the first block column uses
# one.  Wood-Berry benchmark (MPC, 20 seeds, mean / max η0 for p11 p12 p21 p22):
# diagonal 0.142 0.107 0.277 0.120 / 0.173 0.171 0.368 0.216, column 0.148 0.107
# 0.308 0.121 / 0.256 0.143 0.631 0.176 - equal on average where the channel is
# well excited, but the column readout has much worse outliers (p21 max 0.63).
READOUTS = ("diagonal", "column")

_OPTIONS = {"past": None, "max_past": DEFAULT_MAX_PAST, "readout": "diagonal"}


def read_toeplitz(Lu: np.ndarray, f: int, ny: int, nu: int, lags: int, readout: str) -> tuple:
    """Markov parameters out of an estimated block-lower-triangular ``L_u``.

    Parameters
    ----------
    Lu : (f*ny, f*nu) ndarray
    readout : {"diagonal", "column"}
        ``"diagonal"`` averages the ``f - k`` blocks on the k-th block
        sub-diagonal; ``"column"`` takes the first block column.

    Returns
    -------
    h : (lags, ny, nu) ndarray
    spread : (lags, ny, nu) ndarray or None
        For ``"diagonal"``: standard deviation of the blocks averaged, divided
        by sqrt(count) (an optimistic noise scale: the blocks are correlated).
    """
    blocks = Lu.reshape(f, ny, f, nu).transpose(0, 2, 1, 3)  # (row block, col block, ny, nu)
    h = np.empty((lags, ny, nu))
    spread = np.empty((lags, ny, nu))
    for k in range(1, lags + 1):
        if readout == "column":
            h[k - 1] = blocks[k, 0]
        else:
            diag = blocks[np.arange(k, f), np.arange(0, f - k)]
            h[k - 1] = diag.mean(axis=0)
            spread[k - 1] = diag.std(axis=0, ddof=1) / np.sqrt(diag.shape[0]) if diag.shape[0] > 1 else np.nan
    return h, (spread if readout == "diagonal" else None)


def _closed_loop_maps(rec, p: int, f: int, start: int, stop: int):
    """``(L_yr, L_ur, Q, Y_f0)``: Eq. (13)'s closed-loop maps given the past, and what the residual needs.

    ``L_yr (f ny, f nz)``, ``L_ur (f nu, f nz)``; ``Q`` spans the future setpoints
    with the past projected out, ``Y_f0`` is the first future output block (same
    projection).
    """
    ny, nz = rec.ny, rec.z.shape[1]
    Wp = past(np.hstack([rec.y, rec.u, rec.z]), p, start, stop)
    # [R_f, Y_f, U_f] in one array, so one projection serves both regressions of Eq. (13)
    M = np.hstack([future(x, f, start, stop) for x in (rec.z, rec.y, rec.u)])
    # W_p is collinear by construction under an LTI controller (u_p is a function of
    # y_p and r_p), which leaves L_yr, L_ur untouched: keep an independent subset of
    # W_p's columns (pivoted QR), project it out of [R_f, Y_f, U_f] (Frisch-Waugh),
    # and check only that R_f keeps rank of its own.
    Qw, Rw, _ = qr(Wp, mode="economic", pivoting=True, check_finite=False)
    dw = np.abs(np.diag(Rw))
    Qw = Qw[:, dw > 1e-10 * dw[0]]
    M -= Qw @ (Qw.T @ M)
    nzf = f * nz
    Q, Rr = qr(M[:, :nzf], mode="economic", check_finite=False)
    check_rank("subspace", Rr, "future-setpoint block R_f (given the past W_p)")
    coef = lstsq(Rr, Q.T @ M[:, nzf:], check_finite=False, lapack_driver="gelsy")[0]
    return coef[:, : f * ny].T, coef[:, f * ny :].T, Q, M[:, nzf : nzf + ny]


def subspace(r, u, y, *, lags: int = 80, measured=None, u_limits=None, **options) -> MarkovEstimate:
    """The paper's closed-loop subspace estimate (Eqs. 8-14).

    Parameters
    ----------
    r : (samples, setpoints) array_like
        Setpoints: the instruments (at least as many as inputs).
    u : (samples, inputs) array_like
    y : (samples, outputs) array_like
    lags : int
        Number N of Markov parameters; the future horizon is ``f = N + 1``.
    measured : (samples, k) array_like, optional
        Measured disturbances, identified as extra input channels.
    u_limits : (u_min, u_max), optional
        Per-input bounds for the saturation share.
    **options
        ``past`` (int: past horizon p; default: the BIC VARX order, searched
        over ``1..max_past``), ``max_past`` (int, default 20), ``readout``
        (``"diagonal"`` default, or ``"column"``; see :func:`read_toeplitz`),
        and the common options.

    Returns
    -------
    MarkovEstimate
        ``stderr`` is None: the blocks of ``L_u`` are strongly correlated, so
        no honest per-coefficient error follows from one fit.  ``info`` holds
        ``past`` and ``diagonal_spread`` (an optimistic noise scale).

    Raises
    ------
    IdentifyError, InsufficientExcitation
    """
    run = Run("subspace", r, u, y, lags, measured, u_limits, options, _OPTIONS)
    o, rec = run.opts, run.rec
    if o["readout"] not in READOUTS:
        raise IdentifyError(f"subspace: readout = {o['readout']!r}; use 'diagonal' or 'column'")
    ny, nu, nz = rec.ny, rec.nu, rec.z.shape[1]
    f = run.lags + 1
    p = whole("subspace", "past", o["past"], allow_none=True)
    rule = "given"
    if p is None:
        max_past = whole("subspace", "max_past", o["max_past"])
        max_past = min(max_past, max(1, rec.n // (4 * (ny + nu)) - 1))
        p, *_ = fit_orders(rec.y, rec.u, max_past, "bic")
        rule = "bic"
    start, stop = p, rec.n - f + 1
    n_reg = p * (ny + nu + nz) + f * nz
    if stop - start <= n_reg:
        raise InsufficientExcitation(
            f"subspace: {rec.n} samples are too few for past = {p}, future = {f}"
            f" ({n_reg} regressors); at least {n_reg + p + f} samples needed"
        )
    Lyr, Lur, Q, yf0 = _closed_loop_maps(rec, p, f, start, stop)
    # Eq. (14): L_u = L_yr L_ur^+, i.e. L_ur' L_u' = L_yr' in the least-squares sense.
    sv = np.linalg.svd(Lur, compute_uv=False)
    if sv[-1] <= 1e-8 * sv[0]:
        raise InsufficientExcitation(
            f"subspace: L_ur is rank deficient (singular values {sv[0]:.3g} .. {sv[-1]:.3g});"
            " the setpoints do not move every input independently"
        )
    Lu = lstsq(Lur.T, Lyr.T, check_finite=False, lapack_driver="gelsy")[0].T
    h, spread = read_toeplitz(Lu, f, ny, nu, run.lags, o["readout"])
    resid = yf0 - Q @ (Q.T @ yf0)
    return run.result(
        h,
        None,
        {"past": p, "past_rule": rule, "future": f, "readout": o["readout"]},
        residual_std=resid.std(axis=0),
        info={"past": p, "future": f, "diagonal_spread": spread, "lur_singular_values": sv[[0, -1]]},
    )
