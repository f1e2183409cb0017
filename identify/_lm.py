"""Levenberg-Marquardt on the normal equations, for tall least-squares problems with a box.

:func:`scipy.optimize.least_squares` factors the whole Jacobian (an SVD of ``rows x parameters``) at
every step; the joint FOPTD fit of :mod:`identify.structured` has tens of thousands of rows and a few
hundred parameters, where forming ``J^T J`` costs a fraction of that and the damped normal
equations are well conditioned in the parameters' own scales.  Bounds are kept by projection: a
parameter at its bound whose gradient points outward is held for the step (the projected
Levenberg-Marquardt of Kanzow, Yamashita and Fukushima, 2004).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.linalg

__all__ = ["levenberg_marquardt"]

# Damping (relative to the diagonal of J^T J): the start and the largest (beyond it no step lowers
# the cost: a stationary point within the box).  Between, Nielsen's (1999) gain-ratio rule.
_LAMBDA0, _LAMBDA_MAX = 1e-3, 1e12


def levenberg_marquardt(
    fun: Callable[[np.ndarray], np.ndarray],
    jac: Callable[[np.ndarray], np.ndarray],
    x0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    scale: np.ndarray,
    *,
    ftol: float = 1e-7,
    xtol: float = 1e-8,
    max_steps: int = 200,
) -> tuple[np.ndarray, bool]:
    """``(x, converged)`` minimising ``||fun(x)||^2`` over ``lo <= x <= hi``.

    ``jac(x)`` is called right after ``fun(x)`` at the same point (the caller may reuse what
    ``fun`` computed).  ``scale`` is each parameter's typical size: steps are damped in
    ``x / scale``.  Converged when a step lowers the cost by less than ``ftol`` of it or moves no
    parameter by more than ``xtol`` of its scale, or when no step lowers it (a stationary point);
    not converged after ``max_steps`` accepted steps."""
    x = np.clip(np.asarray(x0, dtype=float), lo, hi)
    r = fun(x)
    cost = float(r @ r)
    J = jac(x) * scale
    lam, nu = _LAMBDA0, 2.0
    for _ in range(max_steps):
        g = J.T @ r
        A = J.T @ J
        held = ((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0))
        free = ~held
        d = np.diag(A)[free].copy()
        d[d <= 0] = 1.0
        while True:
            step = np.zeros_like(x)
            try:
                M = A[np.ix_(free, free)] + lam * np.diag(d)
                step[free] = -scipy.linalg.solve(M, g[free], assume_a="pos")
            except (np.linalg.LinAlgError, scipy.linalg.LinAlgError):
                step[:] = np.inf
            x_new = np.clip(x + step * scale, lo, hi) if np.all(np.isfinite(step)) else x
            s = (x_new - x) / scale  # the step taken, after the box
            predicted = -(2.0 * g @ s + s @ A @ s)
            r_new = fun(x_new)
            c_new = float(r_new @ r_new)
            if np.isfinite(c_new) and c_new < cost and predicted > 0:
                break
            lam, nu = lam * nu, 2.0 * nu
            if lam > _LAMBDA_MAX:
                fun(x)  # leave the caller's state at the point returned
                return x, True
        # Nielsen's update: shrink the damping as far as the quadratic model proved right
        rho = (cost - c_new) / predicted
        lam, nu = lam * max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3), 2.0
        moved = float(np.max(np.abs(s))) if x.size else 0.0
        small = cost - c_new <= ftol * cost or moved <= xtol
        x, r, cost = x_new, r_new, c_new
        if small:
            return x, True
        J = jac(x) * scale
    return x, False
