"""The first nonzero lag λ of a (possibly noisy) Markov parameter estimate (Section 4.2)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from ._validate import channel_name, markov_array
from .errors import DiagnoseError
from .settings import LagRule

__all__ = ["FractionalShift", "first_nonzero_lag", "fractional_shift", "shift_by_fit"]


def first_nonzero_lag(
    h: ArrayLike, *, noise_level: ArrayLike | None = None, rule: LagRule | None = None
) -> NDArray[np.int_]:
    """First lag λ at which each channel's response starts, by :class:`LagRule`.

    λ is the first lag k (1-based, the paper's "time index of the first nonzero
    element") with ``|h_k| >= max(f * max_k |h_k|, c * s_k)`` and ``|h_k| > 0``,
    where f = ``rule.peak_fraction``, c = ``rule.noise_multiple`` and s is
    ``noise_level`` (the term is dropped when ``noise_level`` is None).

    For an exact FOPTD channel ``K e^{-θs}/(Ts+1)`` this is θ + 1 (in samples)
    for any f, because the first nonzero coefficient is the largest.

    Parameters
    ----------
    h : (lags, outputs, inputs) array_like
        Markov parameters, ``h[k-1, i, j]`` the coefficient of ``q^-k``.
    noise_level : (lags, outputs, inputs) array_like, optional
        Standard errors of ``h`` (>= 0), e.g. from the estimator.
    rule : LagRule, optional
        Default ``LagRule()`` (f = 0.5, c = 3).

    Returns
    -------
    lam : (outputs, inputs) ndarray of int
        1-based first lags; 0 where no coefficient passes the rule (an all-zero
        channel, or one whose every coefficient is within c standard errors of 0).

    Raises
    ------
    DiagnoseError
        For a non-3-D or non-finite ``h``, or a ``noise_level`` of another shape
        or with negative entries.

    Examples
    --------
    >>> import numpy as np
    >>> h = np.array([0.0, 0.02, 1.0, 0.9, 0.8])[:, None, None]
    >>> first_nonzero_lag(h).tolist()
    [[3]]
    """
    rule = LagRule() if rule is None else rule
    if not isinstance(rule, LagRule):
        raise DiagnoseError(f"rule: expected a LagRule, got {rule!r}")
    a = np.abs(markov_array("h", h))
    level = rule.peak_fraction * a.max(axis=0)[None]
    if noise_level is not None:
        s = markov_array("noise_level", noise_level, a.shape)
        if np.any(s < 0):
            k, i, j = np.argwhere(s < 0)[0]
            raise DiagnoseError(
                f"noise_level[{k}] of {channel_name(i, j)} is {s[k, i, j]}; standard errors must be >= 0"
            )
        level = np.maximum(level, rule.noise_multiple * s)
    hit = (a >= level) & (a > 0)
    lam = np.argmax(hit, axis=0) + 1
    return np.where(hit.any(axis=0), lam, 0).astype(int)


def shift_by_fit(h: ArrayLike, h0: ArrayLike, *, max_shift: int) -> NDArray[np.int_]:
    """Delay shift of each channel of ``h`` against ``h0`` by least squares over the whole response.

    The shift ``s`` in ``-max_shift .. max_shift`` minimising ``Σ_k (h_k - c g_k - e t_k g'_k)²``
    with ``g_k = h0_{k-s}``, ``t_k`` the lags since ``g`` starts and the best scale ``c`` and
    stretch ``e``: the stretch term takes up a slower or faster response (a time-constant
    change, to first order), so that it is not read as a delay.

    For a channel whose response rises smoothly (second order and up) the first lag crossing
    a fraction of the peak sits on the slope, where noise moves it by a sample or more; the
    whole response pins the shift down.  For an FOPTD channel the
    first-nonzero-lag rule of :func:`first_nonzero_lag` is exact and is the paper's.

    Parameters
    ----------
    h, h0 : (lags, outputs, inputs) array_like
    max_shift : int
        Largest shift tried, >= 0.

    Returns
    -------
    (outputs, inputs) ndarray of int
        0 for channels with h0 ≡ 0.
    """
    out = np.zeros(markov_array("h0", h0).shape[1:], dtype=int)
    for (i, j), rss, tie in _shift_profiles(h, h0, max_shift):
        out[i, j] = _best_shift(rss, tie) - max_shift
    return out


@dataclass(frozen=True, eq=False)
class FractionalShift:
    """Delay shifts refined between samples, with the standard error each record's own fit gives.

    Attributes
    ----------
    shift : (outputs, inputs) ndarray
        Samples (NaN for channels absent from the model).
    stderr : (outputs, inputs) ndarray
        ``sqrt(2 s² / c)``: s² the residual variance per lag at the best shift and c the curvature
        of the residual sum of squares over the shift (inf where the profile is flat or at the edge
        of the search).  It assumes residuals uncorrelated across lags, so it is a lower bound of
        the shift's uncertainty.
    """

    shift: NDArray[np.float64]
    stderr: NDArray[np.float64]


def fractional_shift(h: ArrayLike, h0: ArrayLike, *, max_shift: int) -> FractionalShift:
    """The shift of :func:`shift_by_fit` refined between samples: a continuous delay-change statistic.

    Within a sample either side of the best whole-sample shift, the model response is shifted by
    any fraction of a sample (its step response interpolated linearly between samples, then
    differenced) and the same scale-and-stretch fit is minimised over the shift.  A whole-sample
    shift rounds this value, so over nominal records it is almost always the same integer: its
    measured spread is then 0 and any record where the estimate tips it by a sample looks
    infinitely significant.  The continuous value has a spread that can be measured, which a delay
    test against a noise floor needs; a whole-sample shift of the response gives that number.

    The curvature of the residual over the shift says how well this record places the delay: an
    estimate whose misfit to the shifted model response is large whatever the shift (an
    estimator's artefact, such as a prior started late that piles a rising response's first
    coefficients into one spike) has a flat profile and a standard error of a sample or more.

    Parameters
    ----------
    h, h0 : (lags, outputs, inputs) array_like
    max_shift : int
        The whole-sample shifts searched first, ``-max_shift .. max_shift`` (>= 0).

    Returns
    -------
    FractionalShift
    """
    h0a = markov_array("h0", h0)
    ha = markov_array("h", h, h0a.shape)
    n = h0a.shape[0]
    out = np.full(h0a.shape[1:], np.nan)
    se = np.full(h0a.shape[1:], np.inf)
    se[np.all(h0a == 0, axis=0)] = np.nan
    for (i, j), rss, tie in _shift_profiles(ha, h0a, max_shift):
        k = _best_shift(rss, tie) - int(max_shift)
        y, x = ha[:, i, j], h0a[:, i, j]
        res = minimize_scalar(
            partial(_shifted_rss, y, x), bounds=(k - 1.0, k + 1.0), method="bounded", options={"xatol": 1e-4}
        )
        d = float(res.x)
        out[i, j] = d
        step = 0.25
        curve = (
            _shifted_rss(y, x, d + step) - 2.0 * _shifted_rss(y, x, d) + _shifted_rss(y, x, d - step)
        ) / step**2
        if curve > 0:
            se[i, j] = float(np.sqrt(2.0 * (_shifted_rss(y, x, d) / max(n - 2, 1)) / curve))
    return FractionalShift(out, se)


def _shifted_rss(y: np.ndarray, x: np.ndarray, d: float) -> float:
    """Residual sum of squares of ``y`` against ``x`` delayed by ``d`` samples (any real ``d``: its step
    response interpolated linearly), with the best scale and stretch (see :func:`shift_by_fit`)."""
    n = x.size
    t = np.arange(n + 1, dtype=float)
    step = np.concatenate([[0.0], np.cumsum(x)])  # step[k]: the response k samples after a unit step
    moved = np.interp(t - d, t, step, left=0.0, right=step[-1])
    xs = np.diff(moved)
    if not np.any(xs):
        return float(y @ y)
    k0 = int(np.flatnonzero(x)[0]) + d
    stretch = (np.arange(n) - k0).clip(0) * np.gradient(xs)
    basis = np.column_stack([xs, stretch])
    coef = np.linalg.lstsq(basis, y, rcond=None)[0]
    r = y - basis @ coef
    return float(r @ r)


def _best_shift(rss: np.ndarray, tie: float) -> int:
    """Index of the least residual; one within ``tie`` of an earlier one does not replace it."""
    best, at = np.inf, 0
    for k, r in enumerate(rss):
        if r < best - tie:
            best, at = float(r), k
    return at


def _shift_profiles(h: ArrayLike, h0: ArrayLike, max_shift: int):
    """``((i, j), rss, tie)`` per channel present in the model: the residual sum of squares of each
    shift ``-max_shift .. max_shift`` (inf where the shifted h0 is all zero) and the tie margin
    ``1e-12 Σ h²`` (differences below it are rounding)."""
    h0a = markov_array("h0", h0)
    ha = markov_array("h", h, h0a.shape)
    if isinstance(max_shift, bool) or not isinstance(max_shift, int | np.integer) or max_shift < 0:
        raise DiagnoseError(f"max_shift = {max_shift!r}; give a whole number of samples >= 0")
    n = h0a.shape[0]
    shifts = range(-int(max_shift), int(max_shift) + 1)
    for i, j in np.argwhere(np.any(h0a != 0, axis=0)):
        y, x = ha[:, i, j], h0a[:, i, j]
        k0 = int(np.flatnonzero(x)[0])
        rss = np.full(len(shifts), np.inf)
        for m, sh in enumerate(shifts):
            xs = np.zeros(n)
            if sh >= 0:
                xs[sh:] = x[: n - sh]
            else:
                xs[: n + sh] = x[-sh:]
            if not np.any(xs):
                continue
            # the response stretched in time about its start: a time-constant change, not a shift
            stretch = (np.arange(n) - (k0 + sh)).clip(0) * np.gradient(xs)
            basis = np.column_stack([xs, stretch])
            coef = np.linalg.lstsq(basis, y, rcond=None)[0]
            r = y - basis @ coef
            rss[m] = float(r @ r)
        yield (int(i), int(j)), rss, 1e-12 * float(y @ y)
