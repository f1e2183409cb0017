"""The delay change of a channel read from its whole response, not from its first crossing.

The paper's σ = λ - λ0 compares the first lags at which the estimate and the
model leave zero.  On a response whose first coefficients sit in the noise that
crossing starts late or early by whole samples, and nothing says how sure it is.
Here the delay is a continuous parameter of a least-squares fit of the whole
estimated response: for a channel whose model response is first order plus
dead time, the exact zero-order-hold impulse response of ``K e^{-θs}/(Ts+1)``
with a *fractional* θ,

    s(t) = K (1 - exp(-(t - θ)₊ / T)),     h_k = s(k) - s(k - 1)     (t in samples),

is fitted in (K, T, θ) to the estimate, starting from the model's own
parameters.  The response is continuous in θ, so the fitted θ has a continuous
sampling distribution: a baseline or a batch of nominal records gives its
spread, and a delay change becomes a test of ``θ̂ - θ̂_nominal`` against it
(:mod:`diagnose.null`).  Because gain and time constant are fitted alongside,
a gain or time-constant change does not read as a delay change.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import markov_array

__all__ = ["foptd_parameters", "delay_shift", "foptd_changes"]

# relative L2 misfit below which a model channel counts as exactly first order plus dead time
_EXACT = 1e-6
_ITER = 40
_T_MIN = 0.05  # samples: faster than this the response is one coefficient whatever T is


def foptd_parameters(h0: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(K, T, θ)`` per channel of model Markov parameters that are exactly FOPTD, NaN elsewhere.

    T and θ are in samples.  A channel qualifies when its response is zero up to
    lag θ and geometric after it (``h_{k+1} / h_k`` constant, in (0, 1)), to a
    relative misfit below 1e-6; a pure gain-and-delay channel (one nonzero
    coefficient) does not (its T is not defined).

    Parameters
    ----------
    h0 : (lags, outputs, inputs) array_like

    Returns
    -------
    K, T, theta : (outputs, inputs) ndarrays
    """
    h0a = markov_array("h0", h0)
    n, ny, nu = h0a.shape
    K = np.full((ny, nu), np.nan)
    T = np.full((ny, nu), np.nan)
    th = np.full((ny, nu), np.nan)
    for i, j in np.argwhere(np.abs(h0a).max(axis=0) > 0):
        x = h0a[:, i, j]
        first = int(np.argmax(x != 0))
        if first + 1 >= n or x[first + 1] == 0:
            continue
        a = x[first + 1] / x[first]
        if not 0 < a < 1:
            continue
        g = x[first] / (1 - a)
        t = -1.0 / np.log(a)
        fit = _response(np.array([g]), np.array([t]), np.array([float(first)]), n)[:, 0]
        if np.linalg.norm(fit - x) <= _EXACT * np.linalg.norm(x):
            K[i, j], T[i, j], th[i, j] = g, t, first
    return K, T, th


def _response(K: np.ndarray, T: np.ndarray, theta: np.ndarray, n: int) -> np.ndarray:
    """``(n, C)`` ZOH impulse responses of C FOPTD channels with fractional delays (samples)."""
    t = np.arange(n + 1, dtype=float)[:, None]
    x = np.maximum(t - theta, 0.0)
    s = K * (1.0 - np.exp(-x / T))
    return np.diff(s, axis=0)


def _jacobian(K: np.ndarray, T: np.ndarray, theta: np.ndarray, n: int) -> np.ndarray:
    """``(C, n, 3)`` derivatives of :func:`_response` by (K, ln T, θ)."""
    t = np.arange(n + 1, dtype=float)[:, None]
    x = t - theta
    pos = x > 0
    xp = np.where(pos, x, 0.0)
    e = np.exp(-xp / T)
    ds_dk = 1.0 - e
    ds_dlnt = np.where(pos, -K * (xp / T) * e, 0.0)
    ds_dth = np.where(pos, -K * e / T, 0.0)
    J = np.stack([np.diff(d, axis=0) for d in (ds_dk, ds_dlnt, ds_dth)], axis=-1)
    return np.moveaxis(J, 1, 0)


def _fit(y: np.ndarray, K: np.ndarray, T: np.ndarray, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """Levenberg-Marquardt in (K, ln T, θ) for C channels at once, θ kept in [lo, hi]; returns
    ``(K, T, θ, rss)``."""
    n = y.shape[0]
    p = np.stack([K, np.log(T), theta], axis=1)
    lam = np.full(K.size, 1e-3)

    def rss(q):
        r = y - _response(q[:, 0], np.exp(q[:, 1]), q[:, 2], n)
        return r, (r * r).sum(axis=0)

    r, cur = rss(p)
    for _ in range(_ITER):
        J = _jacobian(p[:, 0], np.exp(p[:, 1]), p[:, 2], n)
        JtJ = np.einsum("cni,cnj->cij", J, J)
        g = np.einsum("cni,nc->ci", J, r)
        damp = lam[:, None, None] * (
            np.diagonal(JtJ, axis1=1, axis2=2)[:, :, None] * np.eye(3) + 1e-12 * np.eye(3)
        )
        step = np.linalg.solve(JtJ + damp, g[:, :, None])[:, :, 0]
        q = p + step
        q[:, 1] = np.clip(q[:, 1], np.log(_T_MIN), np.log(10.0 * n))
        q[:, 2] = np.clip(q[:, 2], lo, hi)
        r_new, new = rss(q)
        better = new < cur
        p = np.where(better[:, None], q, p)
        r = np.where(better[None, :], r_new, r)
        cur = np.where(better, new, cur)
        lam = np.where(better, lam / 3.0, lam * 4.0)
        if np.all(lam > 1e8):
            break
    return p[:, 0], np.exp(p[:, 1]), p[:, 2], cur


def delay_shift(h: ArrayLike, h0: ArrayLike, *, max_shift: int | None = None) -> NDArray[np.float64]:
    """Continuous delay change ``θ̂ - θ0`` (samples); see :func:`foptd_changes`.

    Examples
    --------
    >>> from mpm_testbed.diagnose.refit import foptd_markov
    >>> h0 = foptd_markov(2.0, 6.0, 3, sample_time=1.0, lags=40)[:, None, None]
    >>> h = foptd_markov(2.4, 6.0, 4, sample_time=1.0, lags=40)[:, None, None]
    >>> round(float(delay_shift(h, h0)[0, 0]), 6)
    1.0
    """
    return foptd_changes(h, h0, max_shift=max_shift)["delay"]


def foptd_changes(
    h: ArrayLike, h0: ArrayLike, *, max_shift: int | None = None
) -> dict[str, NDArray[np.float64]]:
    """Continuous delay change ``θ̂ - θ0`` (samples) of every FOPTD model channel, NaN elsewhere.

    θ̂ is the delay of the least-squares FOPTD fit of the whole response ``h``
    (gain, time constant and fractional delay free, started from the model's
    values and from one sample later and earlier, the best kept), within
    ``max_shift`` samples of θ0.

    Parameters
    ----------
    h, h0 : (lags, outputs, inputs) array_like
        The estimate and the control model's Markov parameters.
    max_shift : int, optional
        Largest |θ̂ - θ0| searched (default ``lags // 8``, at least 2).

    Returns
    -------
    dict of (outputs, inputs) ndarrays
        ``gain`` ``K̂/K0 - 1``, ``time_constant`` ``T̂/T0 - 1``, ``delay`` ``θ̂ - θ0``
        (samples); ``delay_stderr`` inf where this fit has not located the delay (θ̂ at the edge of
        the searched range, or T̂ at its upper bound), NaN otherwise (one fit does not give the
        delay's spread; the measured floor does); NaN for channels absent from the model or whose
        model response is not exactly FOPTD (see :func:`foptd_parameters`).
    """
    h0a = markov_array("h0", h0)
    ha = markov_array("h", h, h0a.shape)
    n = h0a.shape[0]
    span = max(2, n // 8) if max_shift is None else int(max_shift)
    K0, T0, th0 = foptd_parameters(h0a)
    out = {k: np.full(K0.shape, np.nan) for k in ("gain", "time_constant", "delay", "delay_stderr")}
    idx = np.argwhere(np.isfinite(K0))
    if idx.size == 0:
        return out
    ii, jj = idx[:, 0], idx[:, 1]
    y = ha[:, ii, jj]
    k0, t0, d0 = K0[ii, jj], T0[ii, jj], th0[ii, jj]
    lo, hi = np.maximum(d0 - span, 0.0), np.minimum(d0 + span, n - 3.0)
    best = np.stack(_fit(y, k0.copy(), t0.copy(), np.clip(d0, lo, hi), lo, hi))
    for start in (1.0, -1.0):
        fit = np.stack(_fit(y, k0.copy(), t0.copy(), np.clip(d0 + start, lo, hi), lo, hi))
        best = np.where(fit[3] < best[3], fit, best)
    out["gain"][ii, jj] = best[0] / k0 - 1.0
    out["time_constant"][ii, jj] = best[1] / t0 - 1.0
    out["delay"][ii, jj] = best[2] - d0
    # A fit that ended at the edge of the searched delays (not at the physical bound 0), or with its
    # time constant at the upper bound (a ramp that never settles within the lags), has not located
    # the delay: a response near the noise lets θ run there (s15 10x10: a nominal record's refit at
    # +9.95 of a 10-sample span, 162 spreads out, gain figure 1.7).  Its error is infinite, so the
    # floor verdict calls that record's delay inconclusive rather than moved.
    edge = ((best[2] >= hi - 1e-6) & (hi < n - 3.0)) | ((best[2] <= lo + 1e-6) & (lo > 0.0))
    ramp = best[1] >= 10.0 * n * (1 - 1e-6)
    out["delay_stderr"][ii, jj] = np.where(edge | ramp, np.inf, np.nan)
    return out
