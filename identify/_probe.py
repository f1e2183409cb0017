"""What a regularised estimate would show of a change: its expected response to probes.

A posterior mean ``θ̂ = P^{-1} g`` with ``P = G + K^{-1}`` (the regressors' Gram plus the
prior's precision, scaled by the noise) answers a change ``Δθ`` of the true parameters, on the
same regressors, with ``E[Δθ̂] = P^{-1} G Δθ``.  Where a prior dominates a channel (a weak
channel under a strong or held prior) that is much less than ``Δθ``: the estimate scatters
little from record to record *and* moves little when the channel changes, so a noise floor
measured on nominal records alone would call a change detectable that the estimate cannot
show.  :func:`output_response` gives, per channel of one output, the response of its own
estimate to a probe change of its own true response (the output's other channels unchanged),
which :mod:`diagnose` needs to scale its detectability figures.

``P^{-1} G Δθ`` is formed by two triangular solves with the posterior's Cholesky factor, not
as ``(I - P^{-1} K^{-1}) Δθ``: the DC prior's precision spans 30 orders of magnitude over a
slow channel's lags, and that difference loses every digit (0.2 absolute on a 4x4 record),
where the factor's solves are as accurate as the equilibrated problem (condition ~1e4).
"""

from __future__ import annotations

from statistics import NormalDist

import numpy as np
from scipy.linalg.lapack import dtrtrs

from .errors import IdentifyError

__all__ = ["POWER_Z", "read_probes", "output_response"]

# the normal quantile of 95 % power: an earlier start is taken to move where its expected evidence is
# this many standard deviations past the margin
POWER_Z = NormalDist().inv_cdf(0.95)


def read_probes(probes, lags: int, ny: int, nu: int) -> np.ndarray | None:
    """``probes`` as a finite ``(probes, lags, outputs, inputs)`` array, or an IdentifyError naming it."""
    if probes is None:
        return None
    p = np.asarray(probes, dtype=float)
    if p.ndim != 4 or p.shape[1:] != (lags, ny, nu) or p.shape[0] < 1:
        raise IdentifyError(
            f"kernel: probes has shape {p.shape}; give (probes, {lags}, {ny}, {nu}) changes of the"
            " Markov parameters, one set per probe"
        )
    if not np.all(np.isfinite(p)):
        raise IdentifyError("kernel: probes holds NaN or infinite values; give finite changes")
    return p


def output_response(
    U: np.ndarray, G: np.ndarray, active: np.ndarray, pr, skip, probes: np.ndarray, s2: float, margin
) -> np.ndarray:
    """Per probe and channel of one output, ``E[Δĥ]`` of that channel for its own probe change.

    ``U`` is the upper Cholesky factor of ``P = G + K^{-1}`` over the channels' active lags
    ``skip[b]..n_fir-1`` laid out in order, ``G`` the Gram over those lags and ``active`` their
    columns in ``pr.G``; ``pr`` the output's problem (its Gram over every channel's lags
    ``lo[b]..n_fir-1``, :class:`identify._decoupled.OutputProblem`), ``probes``
    ``(probes, lags, inputs)``, ``s2`` the output's noise variance and ``margin`` (inputs,) the
    ``-2 log L`` an earlier prior start must gain for the estimate to move it there (a held
    channel's release margin, 0 for one tuned on the record).

    A probe that puts response before a channel's prior start (a shorter delay) is shown only once
    the start moves: that direction is taken as shown whole where its expected evidence for the
    earlier lags (the Wald statistic ``δ' S δ / σ²`` of their coefficients given the active ones,
    ``S`` the Schur complement of ``P`` there) passes the margin with 95 % power, and as the
    held estimate shows it (nothing before the start) where it does not.  Lags past ``n_fir`` are
    beyond the estimate.  Returns ``(probes, lags, inputs)``.
    """
    k, lags, nu = probes.shape
    skip = np.asarray(skip, dtype=int)
    n_fir = pr.n_fir
    sizes = n_fir - skip
    offs = np.concatenate([[0], np.cumsum(sizes)])
    rhs = np.zeros((G.shape[0], k * nu))
    early = np.zeros((G.shape[0], k * nu))  # G_ae δ of each probe's lags before the start
    early_energy = np.zeros(k * nu)  # δ' G_ee δ
    for b in range(nu):
        s = int(skip[b])
        n = max(min(lags, n_fir) - s, 0)
        cols = slice(b * k, (b + 1) * k)
        if n:
            rhs[:, cols] = G[:, int(offs[b]) : int(offs[b]) + n] @ probes[:, s : s + n, b].T
        lo = int(pr.lo[b])
        if s > lo:
            e = int(pr.offs[b]) + np.arange(lo, min(s, lags)) - lo
            delta = probes[:, lo : min(s, lags), b].T  # (early lags, probes)
            early[:, cols] = pr.G[np.ix_(active, e)] @ delta
            early_energy[cols] = np.einsum("ik,ij,jk->k", delta, pr.G[np.ix_(e, e)], delta)
    # the probe's lags before the start are no parameters, but their response is in the data and
    # the active coefficients take up what correlates with it: x = P^{-1} (G_aa Δθ_a + G_ae δ)
    w = dtrtrs(U, np.hstack([rhs + early, early]), lower=0, trans=1)[0]  # U' w = right sides
    x = dtrtrs(U, w[:, : k * nu], lower=0)[0]
    wald = (early_energy - np.einsum("ij,ij->j", w[:, k * nu :], w[:, k * nu :])) / s2
    out = np.zeros((k, lags, nu))
    for b in range(nu):
        s = int(skip[b])
        n = max(min(lags, n_fir) - s, 0)
        if n:
            out[:, s : s + n, b] = x[int(offs[b]) : int(offs[b]) + n, b * k : (b + 1) * k].T
        released = np.sqrt(np.maximum(wald[b * k : (b + 1) * k], 0.0)) >= np.sqrt(margin[b]) + POWER_Z
        out[released, :, b] = probes[released, :, b]
    return out
