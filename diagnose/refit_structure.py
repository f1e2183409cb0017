"""Refit a channel of any parametric structure to Markov parameters: how much each of its parameters changed.

:func:`refit_foptd` knows the FOPTD impulse response in closed form.  Other
structures (second order, lead-lag or inverse response, integrating) are given
as a callable ``markov(params, delay, lags) -> (lags,)`` so that this package
still imports nothing from the simulator: e.g. the simulator's own channel
type, discretised exactly, wrapped by the caller.  For every whole delay in
the searched range the parameters are fitted by bounded nonlinear least
squares (:func:`scipy.optimize.least_squares`) from the caller's starting
point (the model's own parameters, usually); the delay with the least residual
wins.  Standard errors come from the Jacobian at the optimum, as in
:func:`refit_foptd`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from .errors import DiagnoseError

__all__ = ["StructureFit", "refit_structure"]

MarkovFn = Callable[[NDArray[np.float64], int, int], NDArray[np.float64]]


@dataclass(frozen=True)
class StructureFit:
    """Parameters of one channel re-estimated in its own structure.

    Attributes
    ----------
    names : tuple of str
        Parameter names, in the order of ``values``.
    values, stderr : (parameters,) ndarray
        Estimates and linearised standard errors (a floor: see :class:`FOPTDFit`).
    delay : int
        Whole-sample delay of the best fit.
    residual : float
        Weighted residual sum of squares.
    """

    names: tuple[str, ...]
    values: np.ndarray
    stderr: np.ndarray
    delay: int
    residual: float

    def as_dict(self) -> dict[str, float]:
        """``{name: value, name_stderr: stderr, ..., "delay": delay}``."""
        out: dict[str, float] = {}
        for n, v, s in zip(self.names, self.values, self.stderr, strict=True):
            out[n] = float(v)
            out[f"{n}_stderr"] = float(s)
        out["delay"] = int(self.delay)
        return out

    def relative_to(self, reference: Sequence[float], delay: int) -> dict[str, float]:
        """Relative changes ``value / reference - 1`` (NaN where the reference is 0), delay in samples."""
        out: dict[str, float] = {}
        for n, v, s, r in zip(self.names, self.values, self.stderr, reference, strict=True):
            out[n] = float(v / r - 1) if r else float("nan")
            out[f"{n}_stderr"] = float(s / abs(r)) if r else float("nan")
        out["delay"] = int(self.delay - delay)
        return out


def refit_structure(
    h: ArrayLike,
    markov: MarkovFn,
    x0: ArrayLike,
    *,
    names: Sequence[str],
    lower: ArrayLike | None = None,
    upper: ArrayLike | None = None,
    delays: Sequence[int] = (0,),
    stderr: ArrayLike | None = None,
) -> StructureFit:
    """Least-squares parameters of one channel's structure from its Markov parameters.

    Parameters
    ----------
    h : (lags,) array_like
        One channel's identified Markov parameters.
    markov : callable
        ``markov(params, delay, lags)``: the structure's Markov parameters ``(lags,)`` for the
        parameter vector and a whole-sample delay.  It may raise ``ValueError`` for impossible
        parameters (the point is then skipped by the optimiser's bounds, or costs infinity).
    x0 : (parameters,) array_like
        Starting point, e.g. the control model's parameters.
    names : sequence of str
        Parameter names.
    lower, upper : (parameters,) array_like, optional
        Bounds (default unbounded).
    delays : sequence of int
        Whole-sample delays to try.
    stderr : (lags,) array_like, optional
        Standard errors of ``h`` (weights ``1/stderr²``; > 0).

    Returns
    -------
    StructureFit

    Raises
    ------
    DiagnoseError
        Shapes that do not fit, non-finite data, no delay given.

    Examples
    --------
    >>> import numpy as np
    >>> def fo(p, d, n):
    ...     k = np.arange(1, n + 1)
    ...     a = np.exp(-1 / p[1])
    ...     return np.where(k > d, p[0] * (1 - a) * a ** np.maximum(k - d - 1, 0), 0.0)
    >>> fit = refit_structure(fo([2.0, 5.0], 3, 40), fo, [1.0, 3.0], names=("gain", "tc"),
    ...                       lower=[-np.inf, 0.05], delays=range(6))
    >>> fit.values.round(6).tolist(), fit.delay
    ([2.0, 5.0], 3)
    """
    y, x, lo, hi, w, name_tuple = _checked(h, x0, names, lower, upper, stderr)
    n = y.size
    delays = [int(d) for d in delays]
    if not delays:
        raise DiagnoseError("delays: give at least one whole-sample delay to try")
    rss, d, sol = min((_fit_at(markov, y, w, x, lo, hi, d) for d in delays), key=lambda t: t[0])
    dof = max(n - x.size, 1)
    scale = max(1.0, rss / dof) if stderr is not None else rss / dof
    cov = np.linalg.pinv(sol.jac.T @ sol.jac) * scale
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return StructureFit(names=name_tuple, values=sol.x.copy(), stderr=se, delay=d, residual=rss)


def _checked(h, x0, names, lower, upper, stderr):
    """The data, start, bounds and weights of :func:`refit_structure`, checked; the start moved inside."""
    y = np.asarray(h, dtype=float).reshape(-1)
    n = y.size
    x = np.asarray(x0, dtype=float).reshape(-1)
    names = tuple(names)
    if len(names) != x.size:
        raise DiagnoseError(f"names: {len(names)} given for {x.size} parameters")
    if not np.all(np.isfinite(y)) or not np.all(np.isfinite(x)):
        raise DiagnoseError("h and x0 must be finite")
    if n <= x.size:
        raise DiagnoseError(f"h: {n} lags cannot fit {x.size} parameters")
    lo = np.full(x.size, -np.inf) if lower is None else np.asarray(lower, dtype=float)
    hi = np.full(x.size, np.inf) if upper is None else np.asarray(upper, dtype=float)
    inside = lo.copy()
    inside[np.isfinite(lo)] += 1e-9 * (1 + np.abs(lo[np.isfinite(lo)]))
    x = np.clip(x, inside, hi)
    se = np.ones(n) if stderr is None else np.asarray(stderr, dtype=float).reshape(-1)
    if se.shape != (n,) or not np.all(np.isfinite(se)) or np.any(se <= 0):
        raise DiagnoseError("stderr: expected (lags,) finite values > 0 matching h")
    return y, x, lo, hi, 1.0 / se, names


def _fit_at(markov: MarkovFn, y, w, x, lo, hi, d: int):
    """``(rss, d, solution)`` of the weighted least-squares fit at whole-sample delay ``d``."""
    n = y.size

    def resid(p):
        try:
            r = w * (markov(p, d, n) - y)
        except ValueError:
            return np.full(n, 1e150)
        return r if np.all(np.isfinite(r)) else np.full(n, 1e150)

    sol = least_squares(resid, x, bounds=(lo, hi), x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return float(2 * sol.cost), d, sol
