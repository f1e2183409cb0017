"""The first nonzero lag λ of a (possibly noisy) Markov parameter estimate (Section 4.2)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import channel_name, markov_array
from .errors import DiagnoseError
from .settings import LagRule

__all__ = ["first_nonzero_lag", "shift_by_fit"]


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
    h0a = markov_array("h0", h0)
    ha = markov_array("h", h, h0a.shape)
    if isinstance(max_shift, bool) or not isinstance(max_shift, int | np.integer) or max_shift < 0:
        raise DiagnoseError(f"max_shift = {max_shift!r}; give a whole number of samples >= 0")
    n = h0a.shape[0]
    shifts = range(-int(max_shift), int(max_shift) + 1)
    out = np.zeros(h0a.shape[1:], dtype=int)
    for i, j in np.argwhere(np.any(h0a != 0, axis=0)):
        y, x = ha[:, i, j], h0a[:, i, j]
        k0 = int(np.flatnonzero(x)[0])
        best = np.inf
        for sh in shifts:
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
            rss = float(r @ r)
            if rss < best - 1e-12 * (y @ y):
                best, out[i, j] = rss, sh
    return out
