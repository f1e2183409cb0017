"""Per-output stage 2 of the kernel ("fir") estimate: one MISO posterior per output.

The coupled stage 2 (:mod:`identify._blocks`) estimates all outputs' Markov
parameters from the stage-1 VARX equations ``(I - Â(q)) y = (I - Â(q)) G(q) u + e``,
whitened by the full innovation covariance ``Σ``.  Output ``i``'s equation involves
every output's ``G_a`` through ``Â_ia(q)``, ``a != i``, so the posterior couples
``ny · nu · lags`` parameters.  Here equation ``i`` keeps only ``G_i``:

    (1 - Â_ii(q)) y_i - Σ_{a != i} Â_ia(q) v̂_a = Σ_b G_ib(q) (1 - Â_ii(q)) u_b + e_i,

with ``v̂_a = y_a - Ĝ_a u`` the other outputs' noise from the stage-1 Markov estimate
(the cross terms' ``G_a u`` are plugged in, not estimated), scaled by ``Σ_ii^{-1/2}``.
Its regressors are lagged copies of ``nu`` signals filtered by one polynomial, so
its Gram follows from :func:`identify._gram.lag_gram` at ``nu`` signals, and the
posterior of output ``i`` is independent of the others: ``ny`` problems of ``nu · lags``
parameters instead of one of ``ny · nu · lags``.  The regressors are strictly in
the past of ``e_i`` (closed-loop consistent as the coupled form); the plug-in
adds only ``Â_ia (Ĝ_a - G_a) u``, which vanishes with the noise coupling.  When
``Â`` and ``Σ`` are diagonal (a noise model per output) the coupled posterior
factorises into exactly these problems.

Hyperparameters (one prior per channel, as the coupled form) maximise each
output's marginal likelihood by Gauss-Seidel sweeps over its channels: channel
``b`` is tuned on the exact marginal likelihood with the output's other channels
integrated out at their current hyperparameters, and so is its delay search.  The
Schur complement of the others comes from the maintained inverse ``M = P^{-1}``
(``P_oo^{-1} = M_oo - M_ob M_bb^{-1} M_bo``), and a tuned channel updates ``M`` by two
rank-``lags`` products - no factorisation of ``P`` per evaluation.  Besides the
delay search's earlier starts, a channel whose prior starts past lag 0 is also
tuned with its prior starting at lag 0, and the start of larger marginal
likelihood kept (``ZERO_START``): a weak channel's first significant stage-1
coefficient can lie far past its dead time, and a prior that starts too late
cannot fit the response before it.

Notes
-----
Cost per output: two factorisations of its ``P`` (``m = nu · lags`` parameters) and
``~6 m² lags`` per channel visit, i.e. ``O(ny · SWEEPS · m³)`` in all - versus the
coupled form's factorisations of ``(ny · m)``-sized problems per output visited.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.linalg.blas import dsymm, dsymv, dsyrk
from scipy.linalg.lapack import dpotrf
from scipy.signal import lfilter

from ._blocks import earlier_starts, take
from ._gram import gram_parts, is_long, lag_gram, past_blocks, qr_parts, qr_parts_blocked
from ._tc import Marginal, fit_hyper
from ._triangular import inv_upper
from .checks import check_rank
from .priors import precision_parts

__all__ = ["OutputProblem", "plugin_noise", "output_problem", "tune_output", "SWEEPS"]

# Gauss-Seidel sweeps over an output's channels.  The start (from the stage-1
# estimate) is close: the second sweep moves -2 log L by little (see the tests).
SWEEPS = 1
ZERO_START = True


@dataclass(frozen=True, eq=False)
class OutputProblem:
    """Output ``i``'s whitened MISO regression in the channel-major layout of lags ``lo..N-1``.

    Attributes
    ----------
    G : (m, m) ndarray
        Regressor Gram, channel ``b``'s lags ``lo[b]..N-1`` at columns ``offs[b]..``.
    g : (m,) ndarray
        Regressor times target.
    zz, perp : float
        The target's squared norm inside and outside the regressors' range.
    n_eq : int
        Equations (rows).
    n_fir : int
    offs, lo : (inputs,) ndarray of int
    cond : float
        Condition estimate of the regressor matrix.
    """

    G: np.ndarray
    g: np.ndarray
    zz: float
    perp: float
    n_eq: int
    n_fir: int
    offs: np.ndarray
    lo: np.ndarray
    cond: float

    def full(self, b: int) -> slice:
        """Columns of channel ``b`` (all its lags ``lo[b]..N-1``)."""
        return slice(int(self.offs[b]), int(self.offs[b] + self.n_fir - self.lo[b]))

    def active(self, b: int, start: int) -> slice:
        """Columns of channel ``b``'s lags ``start..N-1``."""
        return slice(int(self.offs[b] + start - self.lo[b]), int(self.offs[b] + self.n_fir - self.lo[b]))


def plugin_noise(y: np.ndarray, u: np.ndarray, h1: np.ndarray) -> np.ndarray:
    """``v̂ = y - Ĝ u (samples, outputs)``: each output's noise under the stage-1 Markov estimate ``h1``."""
    n, ny = y.shape
    fit = np.zeros((n, ny))
    for a in range(ny):
        for b in range(u.shape[1]):
            fit[:, a] += lfilter(np.concatenate([[0.0], h1[:, a, b]]), [1.0], u[:, b])
    return y - fit


def output_problem(y, u, A, Sigma, vhat, i, t0, n_fir, lo) -> OutputProblem:
    """Build output ``i``'s problem (see the module doc) from the stage-1 ``A (n, ny, ny)``, ``Σ`` and ``v̂``.

    Parameters
    ----------
    y : (samples, outputs) ndarray
    u : (samples, inputs) ndarray
    A : (order, outputs, outputs) ndarray
    Sigma : (outputs, outputs) ndarray
    vhat : (samples, outputs) ndarray
        The other outputs' plug-in noise (:func:`plugin_noise`).
    i : int
    t0 : int
        First equation row.
    n_fir : int
    lo : (inputs,) ndarray of int
        Earliest lag kept per channel.
    """
    n, ny = y.shape
    nu = u.shape[1]
    poly = np.concatenate([[1.0], -A[:, i, i]])
    v = lfilter(poly, [1.0], u, axis=0)  # (1 - Â_ii(q)) u
    target = lfilter(poly, [1.0], y[:, i])
    for a in range(ny):
        if a != i and np.any(A[:, i, a]):
            target -= lfilter(np.concatenate([[0.0], A[:, i, a]]), [1.0], vhat[:, a])
    scale = 1.0 / np.sqrt(Sigma[i, i])
    v, target = v * scale, target[t0:] * scale
    blocked = is_long(n)
    Gl, bl = lag_gram(v, n_fir, t0, target[:, None], blocked)
    offs = np.concatenate([[0], np.cumsum(n_fir - lo)[:-1]]).astype(int)
    Gl4 = Gl.reshape(n_fir, nu, n_fir, nu)
    m = int(np.sum(n_fir - lo))
    G = np.empty((m, m))
    for a in range(nu):
        for b in range(nu):
            G[offs[a] : offs[a] + n_fir - lo[a], offs[b] : offs[b] + n_fir - lo[b]] = Gl4[
                lo[a] :, a, lo[b] :, b
            ]
    g = np.concatenate([bl.reshape(n_fir, nu)[lo[a] :, a] for a in range(nu)])
    parts = gram_parts(G, g[:, None], np.array([[target @ target]]))
    if parts is None and blocked:  # the same QR, one block of rows of the regressor at a time
        # column offs[b] + k - lo[b] is v[t - k - 1, b]: lag-major column k nu + b of past(v, n_fir, ...)
        keep = np.concatenate([np.arange(lo[b], n_fir) * nu + b for b in range(nu)])
        blocks = ((P[:, keep], Yb) for P, Yb in past_blocks(v, n_fir, t0, n, target[:, None]))
        R, Z, EE = qr_parts_blocked(blocks, m)
        G, g, perp = R.T @ R, R.T @ Z[:, 0], float(EE[0, 0])
    elif parts is None:  # inexact Gram route (noise-free data): QR of the explicit regressor
        X = np.empty((n - t0, m))
        for b in range(nu):
            for k in range(lo[b], n_fir):
                X[:, offs[b] + k - lo[b]] = v[t0 - k - 1 : n - k - 1, b]
        R, Z, perp_v = qr_parts(X, target[:, None])
        G, g, perp = R.T @ R, R.T @ Z[:, 0], float(perp_v[0])
    else:
        R, Z, perp = parts[0], parts[1], float(parts[2][0, 0])
    cond = check_rank("kernel", R, f"whitened lag-{n_fir} regressor matrix of output {i + 1}")
    return OutputProblem(G, g, float(Z[:, 0] @ Z[:, 0]), perp, n - t0, n_fir, offs, lo, cond)


@dataclass(eq=False)
class _State:
    """The search state of one output: starts, hyperparameters and ``M = P^{-1}`` (full layout)."""

    skip: np.ndarray  # (inputs,) prior starts
    gam: np.ndarray  # (inputs,) log(c / σ²)
    shape: np.ndarray  # (shapes, inputs) λ (, ρ)
    s2: float
    M: np.ndarray  # (m, m), zero on inactive columns
    nit: int = 0
    ok: bool = True


def _fresh(pr: OutputProblem, st: _State, kern: str) -> None:
    """Factor ``P`` at the state's hyperparameters and set ``M = P^{-1}``."""
    nu = st.skip.size
    runs = [pr.active(b, st.skip[b]) for b in range(nu)]
    P = take(pr.G, runs, runs)
    at = 0
    for b in range(nu):
        size = pr.n_fir - int(st.skip[b])
        diag, off, *_ = precision_parts(kern, size, st.shape[:, b])
        c = np.exp(st.gam[b])
        idx = np.arange(at, at + size)
        P[idx, idx] += diag / c
        P[idx[1:], idx[:-1]] += off / c
        P[idx[:-1], idx[1:]] += off / c
        at += size
    U, info = dpotrf(P, lower=0, clean=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"P is not positive definite (dpotrf info {info})")
    Minv = dsyrk(1.0, inv_upper(U)[0])  # V V' = P^{-1}, upper triangle
    M = np.zeros_like(pr.G, order="F")
    pos = np.concatenate([[0], np.cumsum([r.stop - r.start for r in runs])])
    for j, rc in enumerate(runs):  # column runs; the upper triangle needs rows up to the diagonal block
        for k, rr in enumerate(runs[: j + 1]):
            M[rr, rc] = Minv[pos[k] : pos[k + 1], pos[j] : pos[j + 1]]
    st.M = M


def _visit(pr: OutputProblem, st: _State, b: int, kern: str, max_iter: int, lo: np.ndarray) -> None:
    """Tune channel ``b`` (hyperparameters and start) with the other channels integrated out; update ``M``."""
    M, G, g = st.M, pr.G, pr.g  # M: upper triangle only (symmetric BLAS)
    Bc, Ba = pr.full(b), pr.active(b, st.skip[b])
    Mb = np.vstack([M[: Ba.start, Ba], np.triu(M[Ba, Ba]), M[Ba, Ba.stop :].T])  # M[:, Ba]
    Mb[Ba] += np.triu(Mb[Ba], 1).T
    C = cholesky(Mb[Ba], lower=False, check_finite=False)  # M_bb = C'C
    W1 = solve_triangular(C, Mb.T, trans="T", check_finite=False).T  # M_ob C^{-1}
    Gb = G[:, Bc]
    Y = dsymm(1.0, M, Gb) - W1 @ (W1.T @ Gb)  # P_oo^{-1} G_ob
    Y[Bc] = 0.0
    S = G[Bc, Bc] - Gb.T @ Y
    w1g = W1.T @ g
    r = g[Bc] - Y.T @ g
    zz = pr.zz - (g @ dsymv(1.0, M, g) - w1g @ w1g)
    lo_b = int(pr.lo[b])

    def reduced(sk):
        k0 = int(sk[b]) - lo_b
        return Marginal(S[k0:, k0:], r[k0:], zz, pr.perp, pr.n_eq, [pr.n_fir - int(sk[b])], kern)

    def tune(sk, x):
        obj = reduced(sk)
        res, parts = fit_hyper(obj, None, float(np.exp(x[-1])), max_iter, x0=x, profile=True)
        st.nit, st.ok = st.nit + int(res.nit), st.ok and bool(res.success)
        return res, parts

    x0 = np.concatenate([[st.gam[b] + np.log(st.s2)], st.shape[:, b], [np.log(st.s2)]])
    res, parts = tune(st.skip, x0)
    skip, moved = earlier_starts(lambda sk: reduced(sk).value(res.x), float(res.fun), st.skip, lo, [b])
    if moved:
        res, parts = tune(skip, res.x)
    if ZERO_START and skip[b] > lo_b == 0:
        # a weak channel's first significant stage-1 coefficient can lie far past its
        # dead time: compare the prior starting at lag 0, tuned as well, by marginal likelihood
        at0 = skip.copy()
        at0[b] = 0
        res0, parts0 = tune(at0, res.x)
        if res0.fun < res.fun:
            res, parts, skip = res0, parts0, at0
    L = parts[3]  # L L' = P_red (lower)
    k0 = int(skip[b]) - lo_b
    Z = -Y[:, k0:]
    Z[np.arange(Bc.start + k0, Bc.stop), np.arange(Z.shape[1])] = 1.0
    W2 = solve_triangular(L, Z.T, lower=True, check_finite=False).T  # Z L^{-T}
    M = dsyrk(-1.0, W1, beta=1.0, c=M, overwrite_c=1)
    M[Bc] = 0.0
    M[:, Bc] = 0.0
    st.M = dsyrk(1.0, W2, beta=1.0, c=M, overwrite_c=1)
    st.skip = skip
    st.s2 = float(np.exp(res.x[-1]))
    st.gam[b] = res.x[0] - res.x[-1]
    st.shape[:, b] = res.x[1:-1]


def tune_output(pr: OutputProblem, skip, lo, x0, kern: str, max_iter: int, want_se: bool):
    """Hyperparameters, starts and posterior of one output by Gauss-Seidel sweeps over its channels.

    Parameters
    ----------
    pr : OutputProblem
    skip, lo : (inputs,) ndarray of int
        Start of each prior, and the earliest start the delay search may try.
    x0 : (inputs * (1 + shapes) + 1,) ndarray
        Start ``[log c, shape, log σ²]``.
    kern : {"tc", "dc"}
    max_iter : int
    want_se : bool

    Returns
    -------
    dict
        ``x`` (``[log c, shape, log σ²]``), ``fun`` (``-2 log L / rows``), ``skip``, ``theta``
        (channel-major over the lags ``skip..N-1``), ``pinv`` (the diagonal of ``P^{-1}``, or
        None), ``s2``, ``nit``, ``success``.
    """
    nu = skip.size
    ns = 1 + (kern == "dc")
    s2 = float(np.exp(x0[-1]))
    st = _State(
        skip=np.array(skip, dtype=int),
        gam=np.asarray(x0[:nu], dtype=float) - np.log(s2),
        shape=np.asarray(x0[nu : nu * (1 + ns)], dtype=float).reshape(ns, nu).copy(),
        s2=s2,
        M=np.zeros(0),
    )
    _fresh(pr, st, kern)
    for _ in range(SWEEPS):
        for b in range(nu):
            _visit(pr, st, b, kern, max_iter, lo)
    runs = [pr.active(b, st.skip[b]) for b in range(nu)]
    cols = np.concatenate([np.arange(r.start, r.stop) for r in runs])
    theta = dsymv(1.0, st.M, pr.g)[cols]  # M is zero outside the active columns
    x = np.concatenate([st.gam + np.log(st.s2), st.shape.ravel(), [np.log(st.s2)]])
    obj = Marginal(take(pr.G, runs, runs), pr.g[cols], pr.zz, pr.perp, pr.n_eq, pr.n_fir - st.skip, kern)
    return {
        "x": x,
        "fun": float(obj.value(x)),
        "skip": st.skip,
        "theta": theta,
        "pinv": np.diag(st.M)[cols].copy() if want_se else None,
        "s2": st.s2,
        "nit": st.nit,
        "success": st.ok,
    }
