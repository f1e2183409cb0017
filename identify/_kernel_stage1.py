"""Stage 1 of the kernel ("fir") estimate: the least-squares VARX prewhitening and the priors' starts.

A VARX of BIC order (:func:`bic_order`, from the lag Gram) is fitted on the rows stage 2 uses; its
output polynomial ``Â`` and innovation covariance ``Σ`` whiten stage 2's equations, its Markov
parameters ``h1`` and their delta-method standard errors place each channel's prior start (the
first coefficient beyond ``SIGNIFICANT`` standard errors, :func:`stage1`) and give the
hyperparameter search its start (:func:`hyper_start`).  See :mod:`identify.kernel`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cholesky, qr, solve_triangular

from . import predictor
from ._gram import block_rows, gram_parts, is_long, lag_gram, past_blocks, qr_parts, qr_parts_blocked
from .checks import check_rank
from .errors import InsufficientExcitation
from .hankel import past
from .varx import fit_orders, select_order

__all__ = [
    "SE1_LAGS",
    "SIGNIFICANT",
    "Stage1",
    "bic_order",
    "hyper_start",
    "markov_stderr",
    "stage1",
]

# A stage-1 Markov coefficient is "significant" beyond this many standard errors.
SIGNIFICANT = 4.0
# Hyperparameter start (see hyper_start): λ range for the stage-1 decay, and ρ.
START_LAMBDA = (0.6, 0.99)
START_RHO = 0.999
# Stage-1 standard errors are first computed for this many lags (see _stage1_stderr).
SE1_LAGS = 30
# Stage-1 Jacobians larger than this many entries are built one input column at a time.
SE1_MAX_ENTRIES = 4_000_000


def bic_order(y: np.ndarray, u: np.ndarray, cap: int) -> int:
    """The BIC order of :func:`identify.varx.fit_orders` from the lag Gram instead of a QR.

    Falls back to ``fit_orders`` itself where the Gram route is inexact (that
    includes every record whose residual is rounding error, so its exact-fit rule
    never applies here).
    """
    w = y.shape[1] + u.shape[1]
    Y = y[cap:]
    blocked = is_long(y.shape[0])
    x = np.hstack([y, u])
    gram = gram_parts(*lag_gram(x, cap, cap, Y, blocked), Y.T @ Y)
    if gram is None:
        if not blocked:
            return fit_orders(y, u, cap, "bic")[0]
        _, Z, perp = qr_parts_blocked(past_blocks(x, cap, cap, y.shape[0], Y), cap * w)
        return select_order(Z, perp, Y.shape[0], w, cap, "bic", scale=float(np.sum(Y * Y)))[0]
    _, Z, perp = gram
    return select_order(Z, perp, Y.shape[0], w, cap, "bic")[0]


def hyper_start(h1: np.ndarray, skip: np.ndarray, nu: int, s2: float, kern: str) -> np.ndarray:
    """Hyperparameter start from the stage-1 Markov estimate ``h1 (lags, outputs, inputs)``.

    Per channel the decay ``a`` of ``h1`` past its dead time gives ``λ = a²`` (the
    DC optimum for a first-order tail), ``c`` matches ``Σ h_k² = c Σ λ^k``, and ``ρ``
    starts at its upper bound, where ML puts it for such tails.
    """
    c, lam = [], []
    for ch, sk in enumerate(skip):
        hk = h1[sk:, ch // nu, ch % nu]
        a = float(hk[1:] @ hk[:-1]) / max(float(hk[:-1] @ hk[:-1]), 1e-300)
        lam.append(float(np.clip(max(a, 0.0) ** 2, *START_LAMBDA)))
        c.append(max(float(hk @ hk) / float(np.sum(lam[-1] ** np.arange(1, hk.size + 1))), 1e-300))
    x0 = [np.log(c), lam] + ([np.full(len(c), START_RHO)] if kern == "dc" else [])
    return np.concatenate([*x0, [np.log(s2)]])


@dataclass(frozen=True, eq=False)
class Stage1:
    """The least-squares VARX prewhitening stage of the "fir" structure and what stage 2 needs of it.

    Attributes
    ----------
    order : int
        VARX order ``n``.
    t0, rows : int
        First equation row (``n_fir + order``) and the number of rows.
    A : (order, outputs, outputs) ndarray
        The VARX's output polynomial ``Â``.
    Sigma : (outputs, outputs) ndarray
        Innovation covariance.
    yF : (rows, outputs) ndarray
        ``(I - Â(q)) y`` on the equation rows.
    h1, se1 : (n_fir, outputs, inputs) ndarray
        The VARX's Markov parameters and their standard errors (``inf`` beyond the
        lags examined).
    skip, lo : (channels,) ndarray of int
        Channel-major start of each prior (the first significant lag less ``lead``)
        and the earliest start the delay search may try.
    """

    order: int
    t0: int
    rows: int
    A: np.ndarray
    Sigma: np.ndarray
    yF: np.ndarray
    h1: np.ndarray
    se1: np.ndarray
    skip: np.ndarray
    lo: np.ndarray


def stage1(rec, order, max_order, n_fir, shift, lead, search, se_lags=None) -> Stage1:
    """Stage 1: the least-squares VARX on the rows stage 2 uses, its Markov estimate and the prior starts.

    ``se_lags``: examine only this many lags for each channel's first significant
    coefficient (default: as many as it takes, up to ``n_fir``).
    """
    N, ny, nu = n_fir, rec.ny, rec.nu
    w = ny + nu
    if order is None:
        cap = min(max_order, rec.n // (1 + 3 * w) - 1)
        if cap < 1:
            raise InsufficientExcitation(f"kernel: {rec.n} samples are too few for a VARX prewhitening stage")
        order = bic_order(rec.y, rec.u, cap)
    n = order
    t0 = N + n
    rows = rec.n - t0
    if ny * rows <= ny * nu * N:
        raise InsufficientExcitation(
            f"kernel: {rec.n} samples are too few for lags = {N} with a prewhitening order {n};"
            f" at least {t0 + nu * N + 1} needed"
        )
    Y = rec.y[t0:]
    x = np.hstack([rec.y, rec.u])
    blocked = is_long(rec.n)
    # the lagged regressor itself only for short records (long ones: blocks, see _gram.LONG_RECORD)
    Phi = None if blocked else past(x, n, t0, rec.n)
    parts1 = gram_parts(*lag_gram(x, n, t0, Y, blocked), Y.T @ Y)
    if parts1 is None and blocked:
        R1, Z1, EE1 = qr_parts_blocked(past_blocks(x, n, t0, rec.n, Y), n * w)
    elif parts1 is None:
        assert Phi is not None  # built above for every record that is not blocked
        R1, Z1, _ = qr_parts(Phi, Y)
    else:
        R1, Z1, EE1 = parts1
    check_rank("kernel", R1, f"order-{n} VARX regressor matrix")
    theta1 = solve_triangular(R1, Z1, check_finite=False)
    if parts1 is None and not blocked:
        assert Phi is not None
        E1 = Y - Phi @ theta1
        EE1 = E1.T @ E1
    Sigma = EE1 / max(rows - n * w, 1)
    A, B1 = predictor.split(theta1, ny, nu)
    # filtered outputs yF_i = y_i - Σ_j A_j[i,:] y_{t-j}
    Acat = np.concatenate([A[j].T for j in range(n)])
    if blocked:
        yF = _filtered_blocked(x, n, t0, Y, ny, Acat)
    else:
        assert Phi is not None
        yF = Y - Phi.reshape(rows, n, w)[:, :, :ny].reshape(rows, n * ny) @ Acat
    h1 = predictor.markov(A, B1, N)
    se1 = _stage1_stderr(A, B1, h1, R1, Sigma, se_lags)
    skip, lo = _starts(h1, se1, shift, lead, search)
    return Stage1(n, t0, rows, A, Sigma, yF, h1, se1, skip, lo)


def _filtered_blocked(x, n, t0, Y, ny, Acat) -> np.ndarray:
    """``Y - [y_{t-1} .. y_{t-n}] Acat`` on the rows ``t0 ..``, one block of lagged outputs at a time."""
    rows = Y.shape[0]
    yF = np.empty_like(Y)
    step = block_rows(n * ny)
    for a in range(0, rows, step):
        b = min(a + step, rows)
        yF[a:b] = Y[a:b] - past(x[:, :ny], n, t0 + a, t0 + b) @ Acat
    return yF


def _stage1_stderr(A, B1, h1, R1, Sigma, se_lags=None) -> np.ndarray:
    """Stage-1 standard errors, only as far as the prior starts need them.

    Only the lags up to each channel's first significant one are ever used (the
    start test, and the skipped lags' reported errors), so they are computed for
    ``SE1_LAGS`` lags first, for all lags only when some channel has none there
    (and ``se_lags`` is None).
    """
    N = h1.shape[0]
    se1 = np.full_like(h1, np.inf)
    passes = (min(SE1_LAGS, N), N) if se_lags is None else (min(se_lags, N),)
    for upto in passes:
        se1[:upto] = markov_stderr(A, B1, h1[:upto], R1, Sigma)
        if np.all(np.any(np.abs(h1[:upto]) > SIGNIFICANT * se1[:upto], axis=0)) or upto == passes[-1]:
            break
    return se1


def markov_stderr(A, B1, h, R1, Sigma) -> np.ndarray:
    """Delta-method standard errors of the VARX Markov parameters ``h (lags, outputs, inputs)``.

    The Jacobian has ``lags x outputs x inputs x outputs x params`` entries; beyond
    ``SE1_MAX_ENTRIES`` it is built one input column at a time (column ``j`` of ``h``
    depends on ``Â`` and column ``j`` of ``B̂`` only, ``p = order x (outputs + 1)``
    parameters per equation).  With ``cov(θ[:, a], θ[:, b]) = Σ_ab (R'R)^{-1}`` the
    variance of ``h_k[i, j]`` is ``||V' J_kij L_Σ||²_F``, where ``J_kij (p, outputs)``
    holds its derivatives by equation, ``V V'`` is the ``(p, p)`` block of ``(R'R)^{-1}``
    on those parameters and ``L_Σ L_Σ' = Σ``: products with ``p``- and ``outputs``-sized
    factors instead of solves with ``R`` for every derivative.
    """
    lags, ny, nu = h.shape
    n = A.shape[0]
    w = ny + nu
    if lags * ny * nu * ny * n * w <= SE1_MAX_ENTRIES:
        return predictor.stderr_shared(predictor.markov_jacobian(A, B1, h), R1, Sigma)
    Rinv = solve_triangular(R1, np.eye(n * w), check_finite=False)  # (R'R)^{-1} = Rinv Rinv'
    try:
        Ls = cholesky(Sigma, lower=True, check_finite=False)
    except np.linalg.LinAlgError:  # a singular innovation covariance: its square root by eigenvalues
        ev, Q = np.linalg.eigh(Sigma)
        Ls = Q * np.sqrt(np.maximum(ev, 0.0))
    se = np.empty_like(h)
    for j in range(nu):
        # (lags, ny, ny, p): column j's parameter layout [y lags, u_j] per lag ...
        Jj = predictor.markov_jacobian(A, B1[:, :, j : j + 1], h[:, :, j : j + 1])[:, :, 0]
        # ... within the full layout [y lags, u] per lag
        idx = (np.arange(n)[:, None] * w + np.r_[np.arange(ny), ny + j][None, :]).ravel()
        # V V' = Ri Ri' from the triangular factor of Ri' (no squared condition number)
        V = qr(Rinv[idx].T, mode="r", check_finite=False)[0][: idx.size].T
        p = idx.size
        JV = (Jj.reshape(-1, p) @ V).reshape(lags * ny, ny, p)  # rows (k, i, a): J_kij' V
        T = (JV.transpose(0, 2, 1).reshape(-1, ny) @ Ls).reshape(lags * ny, -1)  # (V' J_kij L_Σ) flattened
        se[:, :, j] = np.sqrt(np.einsum("xq,xq->x", T, T)).reshape(lags, ny)
    return se


def _starts(h1, se1, shift, lead, search):
    """``(skip, lo)``: channel-major prior starts and the earliest starts the delay search may try.

    Leading lags that stage 1 finds insignificant get no parameter: a TC/DC prior
    decays from its first lag and fights a dead time.  Starting it ``lead`` lags
    before the first significant one costs accuracy: the prior then has to fit a
    jump from 0 to the peak, which drives ML to a too-fast decay λ.  A weak first
    coefficient can miss the threshold (on a weak channel the first one beyond it can
    lie several lags past the dead time), so the earlier starts of each channel, all
    of them down to lag 0 (``search`` None) or ``search`` of them, are compared by
    marginal likelihood (at the fitted hyperparameters; refitted when a start moves).
    """
    _, ny, nu = h1.shape
    skip = np.zeros(ny * nu, dtype=int)
    if shift:
        for ch in range(ny * nu):
            sig = np.flatnonzero(np.abs(h1[:, ch // nu, ch % nu]) > SIGNIFICANT * se1[:, ch // nu, ch % nu])
            skip[ch] = max(0, int(sig[0]) - lead) if sig.size else 0
    lo = (np.zeros_like(skip) if search is None else np.maximum(skip - search, 0)) if shift else skip
    return skip, lo
