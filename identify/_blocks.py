"""Block-coordinate search of the kernel ("fir") marginal likelihood, one output block at a time.

Stage 2 of :func:`identify.kernel` (``route="coupled"``) has one prior per channel
``p_ij``; a joint hyperparameter search would cost one Cholesky of the full ``P``
(all channels) per evaluation.  Here the channels of one output
``i`` (the block ``g``) are tuned on the *exact* marginal likelihood of the
whole problem with the other channels ``o`` integrated out at their current
hyperparameters: for regressors ``[Φ_g, Φ_o]`` and ``P_o = Φ_o'Φ_o + K_o(γ)^{-1}
= U'U``, the block ``g`` sees the Gram ``Φ_g'Φ_g - C'C`` and right side
``Φ_g'y - C'z`` with ``C = U^{-T} Φ_o'Φ_g``, ``z = U^{-T} Φ_o'y``
(:meth:`identify._tc.Marginal.whiten`), a problem of half the size.  Each
output in turn, followed by the delay search of its channels (earlier
prior starts compared by marginal likelihood, refitted when one moves), and a
second visit of all but the last output (:func:`_visits`).  The full coupled
posterior follows from the last visit's two factors (:func:`_posterior`), without
factoring the full ``P``.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np
from scipy.linalg.blas import dtrmm
from scipy.linalg.lapack import dtrtrs

from ._tc import Marginal, fit_hyper
from ._triangular import inv_upper

__all__ = ["BlockProblem", "best_start", "block_search", "earlier_starts", "runs", "take", "cols"]


def _visits(ny: int) -> list[int]:
    """Outputs in the order tuned: each once, then all but the last once more.

    The first pass tunes the early outputs against the later ones' start
    hyperparameters; the revisit makes up for that.  The last output is not
    revisited: it was tuned against every other output's final values already.
    """
    return [*range(ny), *range(ny - 1)]


def runs(offs, lo, n_fir, sk, chans) -> list[slice]:
    """Per channel in ``chans``, the contiguous run of kept columns (lags ``sk..n_fir-1``).

    ``offs[ch]`` is where channel ``ch``'s columns start in a layout that keeps its
    lags ``lo[ch]..n_fir-1``.
    """
    return [slice(offs[ch] + sk[ch] - lo[ch], offs[ch] + n_fir - lo[ch]) for ch in chans]


def take(M: np.ndarray, rr, cc) -> np.ndarray:
    """``M`` restricted to the row runs ``rr`` and column runs ``cc`` (block copies, not fancy indexing)."""
    ra = np.concatenate([[0], np.cumsum([r.stop - r.start for r in rr])])
    ca = np.concatenate([[0], np.cumsum([c.stop - c.start for c in cc])])
    out = np.empty((ra[-1], ca[-1]))
    for i, r in enumerate(rr):
        for j, c in enumerate(cc):
            out[ra[i] : ra[i + 1], ca[j] : ca[j + 1]] = M[r, c]
    return out


def cols(rr) -> np.ndarray:
    """The column indices of the runs ``rr``, concatenated."""
    return np.concatenate([np.arange(r.start, r.stop) for r in rr])


def best_start(value_at, best: float, skip: np.ndarray, ch: int, starts):
    """Among ``starts`` of channel ``ch`` (tried in that order), the one of least objective below ``best``.

    ``value_at(starts)`` is the objective with the priors starting at ``starts`` (at fixed
    hyperparameters).  Every candidate is evaluated (a profile, not a walk that stops at the
    first rise).  Returns ``(starts, objective, moved)``: ``skip`` itself and ``best`` when none
    is lower.
    """
    chosen, moved = skip, False
    for start in starts:
        trial = skip.copy()
        trial[ch] = start
        val = value_at(trial)
        if val < best:
            best, chosen, moved = val, trial, True
    return chosen, best, moved


def earlier_starts(value_at, best: float, skip: np.ndarray, lo: np.ndarray, chans):
    """The delay search: per channel in ``chans``, the earlier prior start of least objective.

    ``value_at(starts)`` is ``-2 log L / N`` with the priors starting at ``starts``
    (at fixed hyperparameters), ``best`` its value at ``skip``; channel ``ch`` may
    start as early as ``lo[ch]``.  Every start in ``lo[ch] .. skip[ch] - 1`` is
    evaluated (:func:`best_start`: a weak channel's first significant stage-1
    coefficient can lie several lags past its dead time, with noise-sized coefficients
    between that a one-step walk cannot cross).  Returns the new starts and whether any moved.
    """
    moved = False
    for ch in chans:
        skip, best, m = best_start(value_at, best, skip, ch, range(skip[ch] - 1, lo[ch] - 1, -1))
        moved = moved or m
    return skip, moved


def _shape_rows(idx, nb, ns):
    """Positions of the channels ``idx`` in ``[log γ (nb), shape 1 (nb), (shape 2 (nb))]``."""
    return (np.arange(1 + ns)[:, None] * nb + np.asarray(idx)).ravel()


@dataclass(frozen=True, eq=False)
class BlockProblem:
    """The coupled stage-2 regression that :func:`block_search` tunes.

    Attributes
    ----------
    Gk : (n, n) ndarray
        Whitened Gram ``Xw'Xw`` over the lags ``lo..n_fir-1`` of every channel
        (channel-major, channel ``ch`` at ``offs[ch]``).
    bk : (n,) ndarray
        ``Xw'yw``.
    zz, perp : float
        ``yw``'s squared norm in and outside ``range(Xw)``.
    n_eq : int
        Number of whitened equations.
    n_fir : int
        Lags per channel.
    offs : (channels,) ndarray
    nu : int
        Inputs (a block is ``nu`` consecutive channels).
    kern : {"tc", "dc"}
    """

    Gk: np.ndarray
    bk: np.ndarray
    zz: float
    perp: float
    n_eq: int
    n_fir: int
    offs: np.ndarray
    nu: int
    kern: str


def block_search(prob: BlockProblem, skip, lo, x0, max_iter: int, want_pinv: bool = True):
    """Hyperparameters and prior starts by block-coordinate search over the outputs.

    Parameters
    ----------
    prob : BlockProblem
    skip, lo : (channels,) ndarray of int
        Start of each prior, and the earliest start the delay search may try.
    x0 : (channels * (1 + shapes) + 1,) ndarray
        Start ``[log c, shape, log σ²]``.
    max_iter : int
    want_pinv : bool
        Compute ``post.pinv`` (None otherwise: no standard errors wanted).

    Returns
    -------
    res : SimpleNamespace
        ``x`` - ``[log c, shape, log σ²]``, ``fun`` - the full problem's ``-2 log L / N``
        there, ``nit``, ``success``.
    skip : (channels,) ndarray of int
    post : SimpleNamespace
        The full posterior at ``res.x`` and ``skip``, in the channel-major layout
        (channel ``ch``'s lags ``skip[ch]..n_fir-1``): ``theta`` - its mean, ``pinv`` -
        the diagonal of ``P^{-1}`` (the covariance is ``σ² P^{-1}``; None without
        ``want_pinv``), ``s2`` - ``σ²``.
    """
    Gk, bk, zz, perp, n_eq = prob.Gk, prob.bk, prob.zz, prob.perp, prob.n_eq
    n_fir, offs, nu, kern = prob.n_fir, prob.offs, prob.nu, prob.kern
    nb = skip.size
    ny = nb // nu
    ns = 1 + (kern == "dc")
    xr = np.concatenate([x0[:nb] - x0[-1], x0[nb : nb * (1 + ns)]])
    nit, ok, s2 = 0, True, float(np.exp(x0[-1]))
    skip = skip.copy()
    last = None
    for a in _visits(ny):
        g = np.arange(a * nu, (a + 1) * nu)
        o = np.array([ch for ch in range(nb) if ch // nu != a])
        ro, rg = runs(offs, lo, n_fir, skip, o), runs(offs, lo, n_fir, lo, g)
        other = Marginal(take(Gk, ro, ro), bk[cols(ro)], zz, perp, n_eq, n_fir - skip[o], kern)
        C, z, U_o, logdet_o = other.whiten(xr[_shape_rows(o, nb, ns)], take(Gk, ro, rg))
        Mg, bg = take(Gk, rg, rg) - C.T @ C, bk[cols(rg)] - C.T @ z
        og = np.zeros(nb, dtype=int)
        og[g] = np.concatenate([[0], np.cumsum(n_fir - lo[g])[:-1]])

        def reduced(sk, Mg=Mg, bg=bg, og=og, g=g, zg=zz - z @ z):
            rr = runs(og, lo, n_fir, sk, g)
            return Marginal(take(Mg, rr, rr), bg[cols(rr)], zg, perp, n_eq, n_fir - sk[g], kern)

        def tune(sk, x, reduced=reduced):
            nonlocal nit, ok, last
            obj = reduced(sk)
            r, _ = fit_hyper(obj, None, float(np.exp(x[-1])), max_iter, x0=x, profile=True)
            nit, ok, last = nit + r.nit, ok and r.success, (obj, r)
            return r

        idx = _shape_rows(g, nb, ns)
        r = tune(skip, np.concatenate([xr[idx[:nu]] + np.log(s2), xr[idx[nu:]], [np.log(s2)]]))
        skip, moved = earlier_starts(lambda sk, r=r: reduced(sk).value(r.x), float(r.fun), skip, lo, g)
        if moved:
            r = tune(skip, r.x)
        s2 = float(np.exp(r.x[-1]))
        xr[idx] = np.concatenate([r.x[:nu] - r.x[-1], r.x[nu:-1]])
    assert last is not None  # every visit tunes
    obj, r = last
    # C holds g's columns from its earliest starts lo; the reduced problem keeps those from skip
    theta, pinv = _posterior(obj, r.x, U_o, C[:, cols(runs(og, lo, n_fir, skip, g))], z, want_pinv)
    # back to the channel-major layout: the last visit's block g, then the others o
    at = np.concatenate([[0], np.cumsum(n_fir - skip)])
    pos = np.concatenate([np.arange(at[ch], at[ch + 1]) for ch in (*g, *o)])
    full_t = np.empty(at[-1])
    full_t[pos] = theta
    full_p = None
    if pinv is not None:
        full_p = np.empty(at[-1])
        full_p[pos] = pinv
    x = np.concatenate([xr[:nb] + np.log(s2), xr[nb:], [np.log(s2)]])
    res = SimpleNamespace(x=x, fun=float(r.fun) + logdet_o / n_eq, nit=nit, success=ok)
    return res, skip, SimpleNamespace(theta=full_t, pinv=full_p, s2=s2)


def _posterior(red: Marginal, x, U_o: np.ndarray, C: np.ndarray, z: np.ndarray, want_pinv: bool = True):
    """Mean and ``diag(P^{-1})`` of the joint posterior over ``[g, o]`` from the reduced problem of ``g``.

    ``red`` is ``g``'s problem with ``o`` integrated out (its ``P_r = U_r'U_r`` is the
    Schur complement ``P_gg - P_go P_oo^{-1} P_og``), ``P_oo = U_o'U_o``, ``C = U_o^{-T}
    P_og``, ``z = U_o^{-T} b_o``.  Then ``θ_o = U_o^{-1} (z - C θ_g)``,
    ``diag(P^{-1})_g = diag(P_r^{-1})`` and ``diag(P^{-1})_o = diag(P_oo^{-1}) +
    rows² of U_o^{-1} C U_r^{-1}`` - two half-size inverses instead of a full factor
    (skipped, and ``None`` returned, without ``want_pinv``).
    """
    _, _, _, L_r, theta_g, _ = red.parts(x)
    theta_o = dtrtrs(U_o, z - C @ theta_g, lower=0)[0]
    theta = np.concatenate([theta_g, theta_o])
    if not want_pinv:
        return theta, None
    Ur_inv = inv_upper(L_r.T)[0]
    Uo_inv = inv_upper(U_o)[0]
    W = dtrmm(1.0, Ur_inv, dtrmm(1.0, Uo_inv, C), side=1)  # U_o^{-1} C U_r^{-1}, both triangular
    pinv_g = np.einsum("ij,ij->i", Ur_inv, Ur_inv)
    pinv_o = np.einsum("ij,ij->i", Uo_inv, Uo_inv) + np.einsum("ij,ij->i", W, W)
    return theta, np.concatenate([pinv_g, pinv_o])
