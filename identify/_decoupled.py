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
others' Schur complement comes from a divide-and-conquer elimination of the
augmented Gram ``[[G, g], [g', zz]]`` (:func:`_sweep`): the first half of the
channels is swept with the second half integrated out at its start values, then
the second half with the first integrated out at its tuned values, recursively -
the same problem per visit as a sequential sweep, each evaluation of a visit
factors only that channel's ``lags x lags`` matrix, and the eliminations' Cholesky
block rows assemble into the factor of the final ``P``.  Besides the
delay search's earlier starts, a channel whose prior starts past lag 0 is also
tuned with its prior starting at lag 0, and the start of larger marginal
likelihood kept (``ZERO_START``): a weak channel's first significant stage-1
coefficient can lie far past its dead time, and a prior that starts too late
cannot fit the response before it.

Notes
-----
Cost per output (``m = nu · lags`` parameters): one Cholesky factor of ``G`` (the
Gram route's exactness check), the sweep's eliminations (about ``0.8 m³`` flops, as
matrix products) and the inverse of the final factor for the posterior variances
(``m³ / 3``), i.e. ``O(ny · m³)`` in all - versus the coupled form's factorisations
of ``(ny · m)``-sized problems per output visited.  (Maintaining ``P^{-1}`` by rank
updates per visit instead costs about ``4 m³`` per sweep.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dpotrf, dtrtrs
from scipy.signal import lfilter

from ._blocks import best_start, earlier_starts, take
from ._gram import gram_parts, is_long, lag_gram, past_blocks, qr_parts, qr_parts_blocked
from ._probe import output_response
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
    """The search state of one output: prior starts and hyperparameters."""

    skip: np.ndarray  # (inputs,) prior starts
    gam: np.ndarray  # (inputs,) log(c / σ²)
    shape: np.ndarray  # (shapes, inputs) λ (, ρ)
    s2: float
    nit: int = 0
    ok: bool = True
    held: np.ndarray | None = None  # (inputs,) bool: channels kept at their hyperparameters, not tuned
    move_lr: float = 0.0  # -2 log L a held channel's earlier start must gain to be tuned (_visit_held)


def _add_priors(P: np.ndarray, sizes, chans, st: _State, kern: str) -> None:
    """Add ``K(γ)^{-1}`` of the channels ``chans`` (active sizes ``sizes``, laid out in order) to ``P``."""
    flat = P.reshape(-1)
    n, at = P.shape[0], 0
    for b, size in zip(chans, sizes, strict=True):
        diag, off, *_ = precision_parts(kern, size, st.shape[:, b])
        c = np.exp(st.gam[b])
        d0 = at * (n + 1)
        flat[d0 : d0 + size * (n + 1) : n + 1] += diag / c
        flat[d0 + 1 : d0 + 1 + (size - 1) * (n + 1) : n + 1] += off / c
        flat[d0 + n : d0 + n + (size - 1) * (n + 1) : n + 1] += off / c
        at += size


def _eliminate(D: np.ndarray, starts: dict, pr: OutputProblem, st: _State, kern: str, elim, keep):
    """Integrate the channels ``elim`` out of the augmented Gram ``D``: ``(Schur complement, U, W)``.

    ``D`` is ``[[G, g], [g', zz]]`` over some channels' full columns (channel ``b``'s lags
    ``lo[b]..N-1`` at ``starts[b]``) and the target last.  The channels ``elim`` enter at
    their active lags and current priors, ``P_ee = D_ee + K_e(γ)^{-1} = U'U``; the Schur
    complement ``D_kk - W'W``, ``W = U^{-T} D_ek``, is the same kind of matrix over the
    full columns of ``keep`` (in that order) and the target: Gram, right side and
    ``||y||²`` of the problem left when the parameters of ``elim`` are integrated out at
    fixed hyperparameters.  ``U`` and ``W`` are the first block row of the Cholesky
    factor of ``[[P_ee, D_ek], [D_ke, ...]]``.
    """
    n_fir, t = pr.n_fir, D.shape[0] - 1
    sizes = [n_fir - int(st.skip[b]) for b in elim]
    er = [slice(starts[b] + int(st.skip[b] - pr.lo[b]), starts[b] + n_fir - int(pr.lo[b])) for b in elim]
    kr = [slice(starts[b], starts[b] + n_fir - int(pr.lo[b])) for b in keep] + [slice(t, t + 1)]
    P = take(D, er, er)
    _add_priors(P, sizes, elim, st, kern)
    U, info = dpotrf(P.T, lower=0, clean=1, overwrite_a=1)  # P symmetric: its transpose is Fortran-ordered
    if info != 0:
        raise np.linalg.LinAlgError(f"P is not positive definite (dpotrf info {info})")
    W = dtrtrs(U, take(D, kr, er).T, lower=0, trans=1)[0]  # U^{-T} D_ek (D symmetric)
    S = take(D, kr, kr)
    S -= np.dot(W.T, W)  # numpy's dot takes W'W as one symmetric rank-k update, both triangles filled
    return S, U, W


def _visit(T: np.ndarray, pr: OutputProblem, st: _State, b: int, kern: str, max_iter: int, lo):
    """Tune channel ``b``'s hyperparameters and start on ``T``; return ``(U, z)`` of its posterior.

    ``T = [[S, r], [r', zz]]`` over channel ``b``'s full columns and the target, the
    others integrated out at their current hyperparameters (:func:`_eliminate`): the
    exact marginal likelihood as a function of channel ``b``'s.  ``U'U = S + K_b(γ)^{-1}``
    on the active lags at the tuned values, ``z = U^{-T} r``.
    """
    S, r, zz = T[:-1, :-1], T[:-1, -1], float(T[-1, -1])
    lo_b = int(pr.lo[b])

    def reduced(sk):
        k0 = int(sk[b]) - lo_b
        return Marginal(S[k0:, k0:], r[k0:], zz, pr.perp, pr.n_eq, [pr.n_fir - int(sk[b])], kern)

    if st.held is not None and st.held[b]:
        out = _visit_held(reduced, st, b, lo)
        if out is not None:
            return out
        # the record moved the channel's dead time: it is tuned here, from the held values

    def tune(sk, x):
        res, parts = fit_hyper(reduced(sk), None, float(np.exp(x[-1])), max_iter, x0=x, profile=True)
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
        # and from the zero start's hyperparameters, the profile of the starts between
        at0, *_ = best_start(lambda sk: reduced(sk).value(res0.x), float(res0.fun), at0, b, range(1, skip[b]))
        if at0[b] > 0:
            res0, parts0 = tune(at0, res0.x)
        if res0.fun < res.fun:
            res, parts, skip = res0, parts0, at0
    st.skip = skip
    st.s2 = float(np.exp(res.x[-1]))
    st.gam[b] = res.x[0] - res.x[-1]
    st.shape[:, b] = res.x[1:-1]
    L, theta = parts[3], parts[4]  # L L' = S + K_b^{-1} on the active lags, theta its posterior mean
    return np.asfortranarray(L.T), L.T @ theta


def _visit_held(reduced, st: _State, b: int, lo):
    """Channel ``b`` at its held hyperparameters, ``σ²`` profiled: ``(U, z)`` as :func:`_visit`, or
    None when this record puts its prior start earlier (every earlier start down to ``lo[b]``
    compared by marginal likelihood at the held ``c / σ²`` and shape) by more than ``st.move_lr``
    in ``-2 log L``.  A held shape belongs to the held start; a dead time that moved is a changed
    channel, which :func:`_visit` then tunes on the record (held there, its shape would misplace
    the response and push the misfit into the output's other channels).  The margin keeps a weak
    channel, whose best start noise alone moves, held: tuned on the odd record it would give the
    statistics the tails the hold removes."""
    xr = np.concatenate([[st.gam[b]], st.shape[:, b]])
    obj = reduced(st.skip)
    held, _, x = obj.profiled(xr, grad=False)  # keeps its factor for obj.parts(x)
    earlier = range(int(st.skip[b]) - 1, int(lo[b]) - 1, -1)  # the delay search of earlier_starts
    skip, best, moved = best_start(
        lambda sk: reduced(sk).profiled(xr, grad=False)[0], held, st.skip, b, earlier
    )
    if moved and obj.N * (held - best) > st.move_lr:
        st.skip = skip
        return None
    st.s2 = float(np.exp(x[-1]))
    L, theta = obj.parts(x)[3:5]
    return np.asfortranarray(L.T), L.T @ theta


def _sweep(
    D: np.ndarray, chans: list, pr: OutputProblem, st: _State, kern: str, max_iter: int, lo, factor=True
):
    """One Gauss-Seidel sweep over ``chans`` (in order) on their augmented Gram ``D``; the posterior factor.

    Divide and conquer: the first half is swept on ``D`` with the second half
    integrated out at its current (not yet tuned) hyperparameters, then the second
    half on ``D`` with the first half integrated out at its new ones - every channel
    sees exactly the problem the sequential sweep gives it, and a level of ``m``
    columns costs two eliminations of about ``0.3 m³`` each (with ``m`` halving per level,
    about ``0.8 m³`` in all).  Returns ``(U, z)``: ``U'U = P`` over the active lags of
    ``chans`` at their tuned hyperparameters (upper triangular), ``z = U^{-T} g``; the
    first half's block row is the second elimination's, the rest the second half's
    (``factor=False``: None, for a first half, whose factor is not the final one).
    """
    starts, at = {}, 0
    for b in chans:
        starts[b] = at
        at += pr.n_fir - int(pr.lo[b])
    if len(chans) == 1:
        out = _visit(D, pr, st, chans[0], kern, max_iter, lo)
        return out if factor else None
    first, second = chans[: len(chans) // 2], chans[len(chans) // 2 :]
    _sweep(_eliminate(D, starts, pr, st, kern, second, first)[0], first, pr, st, kern, max_iter, lo, False)
    Dr, U1, W = _eliminate(D, starts, pr, st, kern, first, second)
    out = _sweep(Dr, second, pr, st, kern, max_iter, lo, factor)
    if not factor:
        return None
    U2, z2 = out
    # W's columns: the full lags of each second-half channel, then the target; keep the active ones
    act, at = [], 0
    for b in second:
        act.append(np.arange(at + int(st.skip[b] - pr.lo[b]), at + pr.n_fir - int(pr.lo[b])))
        at += pr.n_fir - int(pr.lo[b])
    n1, n2 = U1.shape[0], U2.shape[0]
    U = np.zeros((n1 + n2, n1 + n2), order="F")
    U[:n1, :n1], U[:n1, n1:], U[n1:, n1:] = U1, W[:, np.concatenate(act)], U2
    return U, np.concatenate([W[:, -1], z2])


def tune_output(
    pr: OutputProblem, skip, lo, x0, kern: str, max_iter: int, want_se: bool, held=None, probes=None
):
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
    held : dict, optional
        ``gam`` (inputs,) ``log(c / σ²)``, ``shape`` (shapes, inputs), ``skip`` (inputs,) and
        ``mask`` (inputs,) bool, ``move_lr``: the channels of ``mask`` keep these
        hyperparameters (their visits search only their prior start from ``skip`` down, and are
        tuned where it moves by more than ``move_lr`` in ``-2 log L``, :func:`_visit_held`);
        the others are tuned from ``x0`` as without it.
    probes : (probes, lags, inputs) ndarray, optional
        Changes of this output's channels' true responses (:func:`identify._probe.output_response`).

    Returns
    -------
    dict
        ``x`` (``[log c, shape, log σ²]``), ``fun`` (``-2 log L / rows``), ``skip``, ``theta``
        (channel-major over the lags ``skip..N-1``), ``pinv`` (the diagonal of ``P^{-1}``, or
        None), ``s2``, ``nit``, ``success``, and with ``probes`` ``probe_response`` (each
        channel's expected change for its own probe, the shape of ``probes``).
    """
    nu = skip.size
    ns = 1 + (kern == "dc")
    s2 = float(np.exp(x0[-1]))
    st = _State(
        skip=np.array(skip, dtype=int),
        gam=np.asarray(x0[:nu], dtype=float) - np.log(s2),
        shape=np.asarray(x0[nu : nu * (1 + ns)], dtype=float).reshape(ns, nu).copy(),
        s2=s2,
    )
    if held is not None:
        mask = np.asarray(held["mask"], dtype=bool)
        st.held, st.move_lr = mask, float(held["move_lr"])
        st.skip[mask] = np.asarray(held["skip"], dtype=int)[mask]
        st.gam[mask] = np.asarray(held["gam"], dtype=float)[mask]
        st.shape[:, mask] = np.asarray(held["shape"], dtype=float)[:, mask]
    m = pr.G.shape[0]
    D = np.empty((m + 1, m + 1))
    D[:m, :m], D[:m, m], D[m, :m], D[m, m] = pr.G, pr.g, pr.g, pr.zz
    for _ in range(SWEEPS):
        U, z = _sweep(D, list(range(nu)), pr, st, kern, max_iter, lo)
    del D
    runs = [pr.active(b, st.skip[b]) for b in range(nu)]
    cols = np.concatenate([np.arange(r.start, r.stop) for r in runs])
    x = np.concatenate([st.gam + np.log(st.s2), st.shape.ravel(), [np.log(st.s2)]])
    G = take(pr.G, runs, runs)
    obj = Marginal(G, pr.g[cols], pr.zz, pr.perp, pr.n_eq, pr.n_fir - st.skip, kern)
    response = None
    if probes is not None:
        margin = np.where(st.held if st.held is not None else np.zeros(nu, dtype=bool), st.move_lr, 0.0)
        response = output_response(U, G, cols, pr, st.skip, probes, st.s2, margin)
    theta = dtrtrs(U, z, lower=0)[0]  # P θ = g with P = U'U, z = U^{-T} g
    pinv = None
    if want_se:
        Ui = inv_upper(U)[0]  # P^{-1} = Ui Ui'
        pinv = np.einsum("ij,ij->i", Ui, Ui)
    return {
        "x": x,
        "fun": obj.value_at(x, U, theta),
        "skip": st.skip,
        "theta": theta,
        "pinv": pinv,
        "s2": st.s2,
        "nit": st.nit,
        "success": st.ok,
        "probe_response": response,
    }
