"""FOPTD parameters (K, T, θ) re-estimated from Markov parameters: how much a channel changed.

The paper's Proposition 4 stops at "the gain is undetermined when the time
constant changed; more information is needed".  The identified Markov
parameters *are* that information: fitting the exact zero-order-hold FOPTD
impulse response

    h_k = K (1 - a) a^(k - θ - 1)   for k >= θ + 1,   0 before,   a = exp(-Ts / T)

to them gives the gain, the time constant and the delay with standard errors.

Method: for a fixed whole delay θ and pole a the model is linear in
g = K (1 - a), so g has a closed form and the residual is a function of a
alone (variable projection).  That profile is scanned on a grid of time
constants, refined by bounded Brent minimisation, and the best delay polished
by Gauss-Newton (:func:`scipy.optimize.least_squares`) in (K, T).  The delay
with the least residual wins.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares, minimize_scalar

from ._validate import channel_name, markov_array
from .errors import DiagnoseError

__all__ = ["FOPTDFit", "refit_foptd", "foptd_markov"]

# Time constants scanned, in samples (log-spaced); beyond the top the response
# is indistinguishable from an integrator over any practical number of lags.
_TAU_MIN, _TAU_MAX, _TAU_GRID = 0.02, 1e4, 240
# Delays (best on the grid) refined by Brent's method before the least-residual choice.
_REFINE = 3


def foptd_markov(
    gain: ArrayLike, time_constant: ArrayLike, delay: ArrayLike, *, sample_time: float, lags: int
) -> NDArray[np.float64]:
    """Markov parameters of FOPTD channels, ``(lags, outputs, inputs)`` (or ``(lags,)`` for scalars).

    Parameters
    ----------
    gain, time_constant : array_like
        K and T (T in the units of ``sample_time``), broadcast together.
    delay : array_like of int
        θ in whole samples.
    sample_time : float
    lags : int

    Returns
    -------
    h : (lags, *shape) ndarray
        ``h[k-1] = K (1 - a) a^(k - θ - 1)`` for ``k >= θ + 1``, else 0, with ``a = exp(-Ts/T)``.
    """
    K, T, d = np.broadcast_arrays(
        np.asarray(gain, float), np.asarray(time_constant, float), np.asarray(delay)
    )
    a = np.exp(-sample_time / T)
    k = np.arange(1, lags + 1).reshape((-1,) + (1,) * K.ndim)
    e = k - d - 1
    return np.where(e >= 0, K * (1 - a) * a ** np.maximum(e, 0), 0.0)


@dataclass(frozen=True, eq=False)
class FOPTDFit:
    """FOPTD parameters re-estimated from Markov parameters, per channel.

    Attributes
    ----------
    gain, time_constant : (outputs, inputs) ndarray
        K and T (T in the units of ``sample_time``).  NaN where the channel is
        identically zero (nothing to fit).
    delay : (outputs, inputs) ndarray of int
        θ in whole samples.
    gain_stderr, time_constant_stderr : (outputs, inputs) ndarray
        Linearised standard errors from the Jacobian at the optimum.  With
        ``stderr`` given they use those weights, inflated by the reduced χ² when
        it exceeds 1; without, the residual variance sets the scale.  They treat
        the coefficients' errors as independent, so they are a floor: errors of
        identified Markov parameters are correlated across lags (by the
        estimator and by an unmeasured disturbance), and the true scatter of
        gain and time constant is larger, least so when compared with a
        baseline record that shares the disturbance.
    delay_stderr : (outputs, inputs) ndarray
        Spread of the delay: the standard deviation over candidate delays
        weighted by ``exp(-Δχ²/2)`` (0 when one delay is clearly best).
    residual : (outputs, inputs) ndarray
        Weighted residual sum of squares at the optimum.
    at_bound : (outputs, inputs) ndarray of bool
        The time constant hit the end of the scanned range (the gain is then
        poorly determined: the response never settles within the lags).
    sample_time : float
    lags : int
    """

    gain: np.ndarray
    time_constant: np.ndarray
    delay: np.ndarray
    gain_stderr: np.ndarray
    time_constant_stderr: np.ndarray
    delay_stderr: np.ndarray
    residual: np.ndarray
    at_bound: np.ndarray
    sample_time: float
    lags: int

    def __post_init__(self) -> None:
        for name in (
            "gain",
            "time_constant",
            "delay",
            "gain_stderr",
            "time_constant_stderr",
            "delay_stderr",
            "residual",
            "at_bound",
        ):
            a = np.array(getattr(self, name))
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def markov(self, lags: int | None = None) -> NDArray[np.float64]:
        """Markov parameters of the fitted channels, ``(lags, outputs, inputs)`` (0 where unfitted)."""
        n = self.lags if lags is None else lags
        K = np.where(np.isfinite(self.gain), self.gain, 0.0)
        T = np.where(np.isfinite(self.time_constant), self.time_constant, 1.0)
        return foptd_markov(K, T, self.delay, sample_time=self.sample_time, lags=n)

    def relative_to(
        self, gain: ArrayLike, time_constant: ArrayLike, delay_samples: ArrayLike
    ) -> dict[str, NDArray[np.float64]]:
        """Changes versus reference parameters (e.g. the control model), per channel.

        Parameters
        ----------
        gain, time_constant : (outputs, inputs) array_like
            Reference K and T.
        delay_samples : (outputs, inputs) array_like of int
            Reference θ in samples.

        Returns
        -------
        dict
            ``gain`` and ``time_constant``: relative changes (0.2 = +20 %), with
            ``gain_stderr`` and ``time_constant_stderr``; ``delay``: change in
            whole samples, with ``delay_stderr``.  NaN where the reference is 0.
        """
        K0 = np.broadcast_to(np.asarray(gain, float), self.gain.shape)
        T0 = np.broadcast_to(np.asarray(time_constant, float), self.gain.shape)
        d0 = np.broadcast_to(np.asarray(delay_samples), self.gain.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            out = {
                "gain": np.where(K0 != 0, self.gain / K0 - 1, np.nan),
                "gain_stderr": np.where(K0 != 0, self.gain_stderr / np.abs(K0), np.nan),
                "time_constant": np.where(T0 > 0, self.time_constant / T0 - 1, np.nan),
                "time_constant_stderr": np.where(T0 > 0, self.time_constant_stderr / T0, np.nan),
            }
        out["delay"] = (self.delay - d0).astype(int)
        out["delay_stderr"] = self.delay_stderr.copy()
        return out


def _profile(h: np.ndarray, w: np.ndarray, a: np.ndarray, d: int) -> np.ndarray:
    """Residual of the best g for each pole in ``a`` (1-D) at delay ``d``: ``(len(a),)``."""
    n = h.shape[0]
    e = np.arange(n) - d  # exponent of a at lag k = index + 1
    phi = np.where(e[None, :] >= 0, a[:, None] ** np.maximum(e, 0)[None, :], 0.0)
    s_hh = np.sum(w * h * h)
    s_ph = phi @ (w * h)
    s_pp = (phi * phi) @ w
    return s_hh - s_ph**2 / s_pp


def _fit_channel(h: np.ndarray, w: np.ndarray, ts: float, max_delay: int, grid: np.ndarray, weighted: bool):
    """(K, T, θ, se_K, se_T, se_θ, rss, at_bound) of one channel."""
    n = h.shape[0]
    if not np.any(h != 0):
        return np.nan, np.nan, 0, np.nan, np.nan, 0.0, 0.0, False
    a_grid = np.exp(-1.0 / grid)
    profiles = [_profile(h, w, a_grid, d) for d in range(max_delay + 1)]
    best = [(float(np.min(p)), d, float(grid[int(np.argmin(p))])) for d, p in enumerate(profiles)]
    # Brent refinement only for the few delays whose grid minimum is competitive.
    for d in np.argsort([b[0] for b in best])[:_REFINE]:
        prof = profiles[d]
        i = int(np.argmin(prof))
        lo, hi = np.log(grid[max(i - 1, 0)]), np.log(grid[min(i + 1, len(grid) - 1)])
        res = minimize_scalar(
            lambda lt, d=d: float(_profile(h, w, np.array([np.exp(-1.0 / np.exp(lt))]), d)[0]),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-10},
        )
        if res.fun < best[d][0]:
            best[d] = (float(res.fun), int(d), float(np.exp(res.x)))
    rss_all = np.array([b[0] for b in best])
    _, d, tau = best[int(np.argmin(rss_all))]
    a = np.exp(-1.0 / tau)
    e = np.arange(n) - d
    mask = e >= 0
    phi = np.where(mask, a ** np.maximum(e, 0), 0.0)
    g = float(np.sum(w * phi * h) / np.sum(w * phi * phi))
    sw = np.sqrt(w)
    lo_t, hi_t = _TAU_MIN * ts, _TAU_MAX * ts

    def resid(p):
        return sw * (foptd_markov(p[0], p[1], d, sample_time=ts, lags=n) - h)

    def jac(p):
        K, T = p
        aa = np.exp(-ts / T)
        m = np.maximum(e, 0)
        dK = np.where(mask, (1 - aa) * aa**m, 0.0)
        dA = np.where(mask, K * (-(aa**m) + (1 - aa) * m * aa ** np.maximum(m - 1, 0)), 0.0)
        return sw[:, None] * np.column_stack([dK, dA * aa * ts / T**2])

    T0 = float(np.clip(tau * ts, lo_t * (1 + 1e-9), hi_t * (1 - 1e-9)))
    x0 = np.array([g / (1 - a), T0])
    sol = least_squares(
        resid, x0, jac=jac, bounds=([-np.inf, lo_t], [np.inf, hi_t]), xtol=1e-15, ftol=1e-15, gtol=1e-15
    )
    K, T = (sol.x if 2 * sol.cost <= rss_all.min() else x0).tolist()
    r = resid([K, T])
    rss = float(r @ r)
    at_bound = bool(T <= lo_t * (1 + 1e-6) or T >= hi_t * (1 - 1e-6))
    J = jac([K, T])
    dof = max(int(np.count_nonzero(w)) - 2, 1)
    # Given stderr: the stated errors are a floor (inflated by the reduced χ² when above 1).
    # Without: the residual variance is the only scale there is.
    scale = max(1.0, rss / dof) if weighted else rss / dof
    try:
        cov = np.linalg.pinv(J.T @ J) * scale
        se_k, se_t = np.sqrt(np.maximum(np.diag(cov), 0.0)).tolist()
    except np.linalg.LinAlgError:  # pragma: no cover - pinv of a 2x2 does not fail on finite input
        se_k = se_t = np.inf
    rss_all[int(np.argmin(rss_all))] = min(rss, rss_all.min())
    chi = (rss_all - rss_all.min()) / max(scale, 1e-300)
    p = np.exp(-0.5 * np.minimum(chi, 1e3))
    ds = np.arange(max_delay + 1)
    mean = np.sum(p * ds) / np.sum(p)
    se_d = float(np.sqrt(np.sum(p * (ds - mean) ** 2) / np.sum(p)))
    se_d = se_d if se_d > 1e-9 else 0.0  # exp(-Δχ²/2) of a clear winner leaves 1e-100-sized dust
    return K, T, d, se_k, se_t, se_d, rss, at_bound


def _weights(stderr: ArrayLike | None, h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Least-squares weights ``1/stderr²`` (ones without ``stderr``), ``h``'s shape."""
    if stderr is None:
        return np.ones_like(h)
    se = markov_array("stderr", stderr, h.shape)
    if np.any(se <= 0):
        k, i, j = np.argwhere(se <= 0)[0]
        raise DiagnoseError(
            f"stderr[{k}] of {channel_name(i, j)} is {se[k, i, j]}; standard errors must be > 0"
        )
    return 1.0 / se**2


def refit_foptd(
    h: ArrayLike,
    *,
    sample_time: float,
    stderr: ArrayLike | None = None,
    max_delay: int | None = None,
) -> FOPTDFit:
    """Least-squares FOPTD parameters of every channel of identified Markov parameters.

    Parameters
    ----------
    h : (lags, outputs, inputs) array_like
        Markov parameters, ``h[k-1, i, j]`` the coefficient of ``q^-k`` (not modified).
    sample_time : float
        Ts > 0; the time constants are returned in its units.
    stderr : (lags, outputs, inputs) array_like, optional
        Standard error of each coefficient (e.g. ``MarkovEstimate.stderr``): the
        fit weights by ``1/stderr²``.  Entries must be > 0.
    max_delay : int, optional
        Largest delay searched, in samples (default ``lags // 2``; at most ``lags - 3``).

    Returns
    -------
    FOPTDFit

    Raises
    ------
    DiagnoseError
        Bad shapes, non-finite values, non-positive ``stderr`` or ``sample_time``.

    Examples
    --------
    >>> h = foptd_markov(2.0, 5.0, 3, sample_time=1.0, lags=40)[:, None, None]
    >>> fit = refit_foptd(h, sample_time=1.0)
    >>> float(fit.gain[0, 0].round(6)), float(fit.time_constant[0, 0].round(6)), int(fit.delay[0, 0])
    (2.0, 5.0, 3)
    """
    h = markov_array("h", h)
    n, ny, nu = h.shape
    ok = not isinstance(sample_time, bool) and isinstance(sample_time, (int, float, np.integer, np.floating))
    if not ok or not np.isfinite(sample_time) or sample_time <= 0:
        raise DiagnoseError(f"sample_time = {sample_time!r}; it must be a finite number > 0")
    ts = float(sample_time)
    if n < 4:
        raise DiagnoseError(f"h: has {n} lags; refitting K, T and the delay needs at least 4")
    if max_delay is None:
        max_delay = n // 2
    if isinstance(max_delay, bool) or not isinstance(max_delay, (int, np.integer)) or not 0 <= max_delay:
        raise DiagnoseError(f"max_delay = {max_delay!r}; give a whole number of samples >= 0")
    if max_delay > n - 3:
        raise DiagnoseError(
            f"max_delay = {max_delay} leaves fewer than 3 of the {n} lags to fit; give at most {n - 3}"
        )
    w = _weights(stderr, h)
    grid = np.geomspace(_TAU_MIN, _TAU_MAX, _TAU_GRID)
    out = np.empty((8, ny, nu))
    for i in range(ny):
        for j in range(nu):
            out[:, i, j] = _fit_channel(h[:, i, j], w[:, i, j], ts, int(max_delay), grid, stderr is not None)
    return FOPTDFit(
        gain=out[0],
        time_constant=out[1],
        delay=out[2].astype(int),
        gain_stderr=out[3],
        time_constant_stderr=out[4],
        delay_stderr=out[5],
        residual=out[6],
        at_bound=out[7].astype(bool),
        sample_time=ts,
        lags=n,
    )
