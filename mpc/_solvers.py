"""QP backends for the constrained steps.

The QP over the stacked moves ``ΔU`` is ``min ½ ΔU' H ΔU + q' ΔU`` subject to
``l <= A_c ΔU <= u``; only ``q``, ``l`` and ``u`` change between samples.

:class:`OSQPBackend` keeps one ``osqp.OSQP`` object: ``setup`` once, then
``update(q=, l=, u=)`` and a warm-started ``solve(raise_error=False)`` per call
(OSQP's own MPC example).  :class:`QPSolversBackend` hands the whole problem
to ``qpsolvers.solve_qp`` on every call: slow, but any installed backend can
cross-check the fast path.
"""

from __future__ import annotations

import numpy as np
import qpsolvers
import scipy.sparse as sp

from .errors import MPCSettingsError, SolverError

__all__ = ["OSQPBackend", "QPSolversBackend", "make_backend"]

SOLVED = "solved"


class OSQPBackend:
    """Persistent OSQP (polishing off, warm start on).

    Parameters
    ----------
    hessian : (n, n) ndarray
        Symmetric positive definite ``H``.
    constraints : (m, n) ndarray
        ``A_c``.
    lower, upper : (m,) ndarray
        Bounds used for the set-up (``±inf`` allowed).
    eps_abs, eps_rel : float
    max_iter : int
    """

    name = "osqp"

    def __init__(self, hessian, constraints, lower, upper, *, eps_abs, eps_rel, max_iter) -> None:
        import osqp

        self._solver = osqp.OSQP()
        self._n = hessian.shape[0]
        try:
            self._solver.setup(
                sp.triu(sp.csc_matrix(hessian), format="csc"),
                np.zeros(self._n),
                sp.csc_matrix(constraints),
                lower,
                upper,
                eps_abs=eps_abs,
                eps_rel=eps_rel,
                max_iter=max_iter,
                polishing=False,
                warm_starting=True,
                verbose=False,
            )
        except Exception as exc:  # osqp raises ValueError/RuntimeError/its own types
            raise SolverError(f"solver = 'osqp': set-up failed ({exc})") from exc

    def solve(self, q, lower, upper) -> tuple[np.ndarray | None, str]:
        """Solve for this ``q`` and bounds; return ``(ΔU or None, status)``."""
        s = self._solver
        s.update(q=q, l=lower, u=upper)
        res = s.solve(raise_error=False)
        status = res.info.status
        if status != SOLVED or res.x is None or not np.all(np.isfinite(res.x)):
            return None, str(status)
        return res.x, SOLVED

    def reset(self) -> None:
        """Forget the warm start (back to ``ΔU = 0`` and zero duals)."""
        self._solver.warm_start(x=np.zeros(self._n))


class QPSolversBackend:
    """``qpsolvers.solve_qp(..., solver=name)`` on every call (set-up each time).

    One-sided rows ``G ΔU <= h`` are built from the finite bounds only, so
    backends that reject infinite entries work too.
    """

    def __init__(self, name: str, hessian, constraints, lower=None, upper=None, *, label=None, **options):
        self.name = label or name
        self._solver = name
        self._H = np.array(hessian)
        self._A = np.array(constraints)
        self._sparse = name not in qpsolvers.dense_solvers
        if self._sparse:  # hand sparse-only backends CSC matrices (no conversion warning)
            self._H = sp.csc_matrix(self._H)
        self._options = options

    def solve(self, q, lower, upper) -> tuple[np.ndarray | None, str]:
        lo_ok = np.isfinite(lower)
        hi_ok = np.isfinite(upper)
        G = np.vstack([self._A[hi_ok], -self._A[lo_ok]])
        h = np.concatenate([upper[hi_ok], -lower[lo_ok]])
        if self._sparse:
            G = sp.csc_matrix(G)
        try:
            x = qpsolvers.solve_qp(
                self._H, q, G if h.size else None, h if h.size else None, solver=self._solver, **self._options
            )
        except Exception as exc:  # a backend failure is a fallback, never a crash
            return None, f"error: {type(exc).__name__}"
        if x is None or not np.all(np.isfinite(x)):
            return None, "not solved"
        return x, SOLVED

    def reset(self) -> None:
        pass


def make_backend(settings, hessian, constraints, lower, upper):
    """The backend ``settings.solver`` names.

    ``"osqp"`` is the persistent OSQP object; any other installed qpsolvers
    name, or ``"qpsolvers:<name>"`` (``"qpsolvers:osqp"`` included), goes
    through ``qpsolvers.solve_qp`` on every call.
    """
    name = settings.solver
    if name == "osqp":
        return OSQPBackend(
            hessian,
            constraints,
            lower,
            upper,
            eps_abs=settings.eps_abs,
            eps_rel=settings.eps_rel,
            max_iter=settings.max_iter,
        )
    backend = name.removeprefix("qpsolvers:")
    if backend not in qpsolvers.available_solvers:
        raise MPCSettingsError(
            f"solver = {name!r} is not an installed qpsolvers backend;"
            f" installed: {', '.join(sorted(qpsolvers.available_solvers))}"
        )
    options = {}
    if backend == "osqp":  # the same tolerances as the persistent path, so timings compare like for like
        options = dict(
            eps_abs=settings.eps_abs,
            eps_rel=settings.eps_rel,
            max_iter=settings.max_iter,
            polishing=False,
            raise_error=False,
        )
    return QPSolversBackend(backend, hessian, constraints, lower, upper, label=name, **options)
