"""The MPC: DMC-style prediction from the control model, one QP in ΔU per sample.

Cost at sample ``k`` (setpoint ``r_k`` held over the horizon)::

    J = Σ_{j=1..P} ||y_{k+j} - r_k||²_Q + Σ_{l=0..M-1} ||Δu_{k+l}||²_R

with the prediction ``Y = phi x + gamma u_prev + su ΔU + 1 b`` of
:mod:`mpc._prediction` and the DMC output bias ``b = y_k - C x`` (measured
minus model output, held over the horizon), which makes the loop offset-free
for constant setpoints and disturbances.

An output driven by an integrating channel gets a ramp (velocity-form)
disturbance model instead: its bias is extrapolated along its slope,
``b_{k+j} = b_k + j g_k`` with ``g_k = (1 - κ) g_{k-1} + κ (b_k - b_{k-1})``
(κ = ``MPCSettings.ramp_filter``; 1: the last change).  A constant load on an
integrating channel makes the model-plant difference a ramp, which a held bias
would keep chasing (a steady offset); the ramp model predicts it, so at rest on
the setpoint the predicted error is zero with the input wherever the load needs
it, for any κ in (0, 1].  ``b_{k-1}`` and ``g_{k-1}`` are part of the
controller's state.

Everything the unconstrained optimum needs is linear in the vector
``z = [r, y, x, u_prev, 1]``, so one precomputed matrix gives, per sample and
in a single product, the next model state and input under the unconstrained
law and the slack of every finite bound over the control horizon.  When no
bound is violated that optimum *is* the QP's optimum (the QP is strictly
convex and its unconstrained minimiser is feasible), so the solver is
skipped; otherwise OSQP solves the QP.

The same matrix is the controller's :class:`sim.LinearLaw` (``linear_law``,
``linear_state``, ``linear_sync``), with which :func:`sim.closed_loop` runs
the shortcut steps fused with the plant and calls :meth:`MPC.step` only
where a bound may bind.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpm_testbed.sim import LinearLaw, Model

from ._model import active_channels, control_model, integrating_outputs
from ._prediction import Prediction, prediction
from ._solvers import SOLVED, make_backend
from .errors import MPCSettingsError, SignalError
from .settings import MPCSettings

__all__ = ["MPC"]


class MPC:
    """Linear MPC on the control model P0, with the ``step(y_measured, r) -> u`` protocol of :mod:`sim`.

    Signals are deviation variables; the controller starts with the model at
    rest and ``u_prev = 0``.

    Parameters
    ----------
    model : sim.FOPTDModel, sim.ChannelModel (any sim.Model) or discrete control system
        The control model P0 (never the perturbed plant).  A discrete
        ``control.TransferFunction``/``StateSpace`` goes through :func:`sim.from_control`.
    settings : MPCSettings, optional
        Defaults to ``MPCSettings()`` (tuned for Wood–Berry, Eq. (20)).

    Raises
    ------
    MPCSettingsError
        A per-channel setting has the wrong length for ``model``, the
        prediction horizon does not reach past an input's shortest delay, or
        the solver is not installed.
    SolverError
        OSQP could not be set up.

    Examples
    --------
    >>> from mpm_testbed.sim import FOPTDModel
    >>> m = FOPTDModel([[2.0]], [[5.0]], [[1.0]])
    >>> mpc = MPC(m, MPCSettings(prediction_horizon=10, control_horizon=2))
    >>> u = mpc.step([0.0], [1.0])
    >>> bool(0 < u[0] <= 0.5), mpc.stats()["steps"]
    (True, 1)
    """

    def __init__(self, model: Model, settings: MPCSettings | None = None) -> None:
        model = control_model(model)
        if settings is None:
            settings = MPCSettings()
        if not isinstance(settings, MPCSettings):
            raise MPCSettingsError(f"settings: expected MPCSettings, got {type(settings).__name__}")
        self.model = model
        self.settings = settings
        ny, nu = model.shape
        P, M = settings.prediction_horizon, settings.control_horizon
        qw = np.array(settings.per_channel("output_weight", ny, "outputs"))
        rw = np.array(settings.per_channel("move_weight", nu, "inputs"))
        self._u_min = np.array(settings.per_channel("u_min", nu, "inputs"))
        self._u_max = np.array(settings.per_channel("u_max", nu, "inputs"))
        self._du_max = np.array(settings.per_channel("du_max", nu, "inputs"))
        _check_reach(model, P, qw)

        pr = prediction(model, P, M)
        self.prediction = pr
        self._ramp = integrating_outputs(model)  # outputs with a ramp disturbance model
        nz = self._set_layout(ny, nu, pr.A.shape[0], 2 * self._ramp.size)
        E = self._error_map(pr, P, nz)
        self._ramp_map = _ramp_rows(E, pr.C, self._ramp, settings.ramp_filter, self._ix, self._ib.start)
        stacked, self._dmc_gain = _dmc_law(pr.su, qw, rw, P, M)
        self._move_map = self._dmc_gain @ E  # unconstrained ΔU as a map of z

        # Cumulative inputs U_l = u_prev + Σ_{i<=l} Δu_i over the control horizon.
        tri = np.kron(np.tril(np.ones((M, M))), np.eye(nu))
        tile_u = np.tile(np.eye(nu), (M, 1))
        lo_rate, hi_rate = np.tile(-self._du_max, M), np.tile(self._du_max, M)
        lo_lev, hi_lev = np.tile(self._u_min, M), np.tile(self._u_max, M)
        self._set_linear_rows(pr, tri, tile_u, (lo_rate, hi_rate, lo_lev, hi_lev))
        self._shortcut = settings.shortcut

        self._set_up_qp(
            stacked,
            -(pr.su.T * np.tile(qw, P)) @ E,
            np.vstack([np.eye(M * nu), tri]),
            np.concatenate([lo_rate, lo_lev]),
            np.concatenate([hi_rate, hi_lev]),
        )
        self._bound_shift = np.vstack([np.zeros((M * nu, nu)), tile_u])
        self._A, self._B = pr.A, pr.B
        self._z = np.zeros(nz)
        self._yshape = (ny,)
        self.reset()

    def _set_layout(self, ny: int, nu: int, n: int, nb: int) -> int:
        """Set the slices of ``z = [r, y, x, u_prev, b_prev, g, 1]``; return its length.

        ``nb`` counts ``b_prev`` and the slope ``g`` of each ramp output.  ``x, u_prev, b_prev, g``
        are contiguous, so one slice updates all of them.
        """
        self._ny, self._nu, self._n = ny, nu, n
        self._ir = slice(0, ny)
        self._iy = slice(ny, 2 * ny)
        self._ix = slice(2 * ny, 2 * ny + n)
        self._iu = slice(2 * ny + n, 2 * ny + n + nu)
        self._ib = slice(2 * ny + n + nu, 2 * ny + n + nu + nb)
        self._ixu = slice(2 * ny, 2 * ny + n + nu + nb)
        return 2 * ny + n + nu + nb + 1

    def _error_map(self, pr: Prediction, P: int, nz: int) -> NDArray[np.float64]:
        """``(P outputs, len(z))``: the tracking error r - free response - bias as a map of ``z``."""
        ny = self._ny
        E = np.zeros((P * ny, nz))
        E[:, self._ir] = np.tile(np.eye(ny), (P, 1))
        E[:, self._iy] = -np.tile(np.eye(ny), (P, 1))
        E[:, self._ix] = -(pr.phi - np.tile(pr.C, (P, 1)))
        E[:, self._iu] = -pr.gamma
        return E

    def _set_linear_rows(self, pr: Prediction, tri, tile_u, bounds) -> None:
        """Set the unconstrained law's rows ``_H``: next state, next input, ramp rows, then slacks.

        ``bounds = (lo_rate, hi_rate, lo_lev, hi_lev)``, each ``(M inputs,)``.
        """
        lo_rate, hi_rate, lo_lev, hi_lev = bounds
        G, nu = self._move_map, self._nu
        g0 = G[:nu]
        Fx = pr.B @ g0
        Fx[:, self._ix] += pr.A
        Fx[:, self._iu] += pr.B
        Fu = g0.copy()
        Fu[:, self._iu] += np.eye(nu)
        U = tri @ G
        U[:, self._iu] += tile_u
        slack = _slack_rows(((G, hi_rate, 1), (G, lo_rate, -1), (U, hi_lev, 1), (U, lo_lev, -1)))
        self._H = np.vstack([Fx, Fu, self._ramp_map, slack])
        self._n_state = self._n + nu + (self._ib.stop - self._ib.start)
        self._has_bounds = slack.shape[0] > 0

    def _set_up_qp(
        self,
        stacked: NDArray[np.float64],
        q_map: NDArray[np.float64],
        constraints: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
    ) -> None:
        """The QP in ΔU (Hessian ``stacked' stacked``, linear term ``q_map @ z``), scaled so the
        Hessian's largest diagonal is 1 (better for OSQP's tolerances), and its backend."""
        hess = stacked.T @ stacked
        scale = float(np.max(np.diag(hess)))
        self._qp_hessian = hess / scale
        self._q_map = q_map / scale
        self._qp_constraints = constraints
        self._l0, self._u0 = lower, upper
        self._backend = make_backend(self.settings, self._qp_hessian, constraints, lower, upper)

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Back to rest: model state 0, ``u_prev = 0``, statistics cleared, warm start dropped."""
        self._z[:] = 0.0
        self._z[-1] = 1.0
        self._steps = 0
        self._solver_calls = 0
        self._fallbacks = 0
        self._shortcut_steps = 0
        self._solve_time = 0.0
        self._statuses: dict[str, int] = {}
        self._backend.reset()

    def step(self, y_measured: ArrayLike, r: ArrayLike) -> NDArray[np.float64]:
        """The input ``u_k`` for measurement ``y_k`` and setpoint ``r_k``.

        Parameters
        ----------
        y_measured : (outputs,) array_like
        r : (outputs,) array_like
            Held constant over the prediction horizon.

        Returns
        -------
        u : (inputs,) ndarray
            Within ``[u_min, u_max]`` and within ``du_max`` of the previous
            input (a QP solved to OSQP's tolerance is clipped onto the bounds).

        Raises
        ------
        SignalError
            Wrong shape or a non-finite entry in ``y_measured`` or ``r``.
        """
        if type(y_measured) is not np.ndarray or y_measured.shape != self._yshape:
            y_measured = self._signal("y_measured", y_measured)
        if type(r) is not np.ndarray or r.shape != self._yshape:
            r = self._signal("r", r)
        z = self._z
        z[self._ir] = r
        z[self._iy] = y_measured
        if not z @ z < math.inf:  # NaN or inf in the measurement or setpoint (checked before H @ z warns)
            self._signal("y_measured", y_measured)
            self._signal("r", r)
        w = self._H @ z
        self._steps += 1
        ns = self._n_state
        if self._shortcut and (not self._has_bounds or w[ns:].max() <= 0.0):
            self._shortcut_steps += 1
            z[self._ixu] = w[:ns]
            return w[self._n : self._n + self._nu]
        return self._solve(z)

    def stats(self) -> dict[str, Any]:
        """Counters since the last :meth:`reset`.

        Returns
        -------
        dict
            ``steps``, ``solver_calls``, ``fallbacks`` (solves that did not
            report solved; the unconstrained move clipped to the bounds was
            used), ``shortcut_steps`` (solver skipped, exactly), ``solver``,
            ``solve_time`` (seconds inside the solver) and ``statuses``
            (count per non-solved status).
        """
        return {
            "steps": self._steps,
            "solver_calls": self._solver_calls,
            "fallbacks": self._fallbacks,
            "shortcut_steps": self._shortcut_steps,
            "solver": self._backend.name,
            "solve_time": self._solve_time,
            "statuses": dict(self._statuses),
        }

    # ------------------------------------------------------------------ sim.closed_loop fast path
    def linear_law(self) -> LinearLaw | None:
        """The shortcut law as a :class:`sim.LinearLaw`, or ``None`` when ``shortcut`` is off.

        The state is ``c = [x, u_prev, b_prev, g]`` (model state, previous input, previous bias
        and slope of the ramp outputs); on a step where every slack is <= 0, :meth:`step` takes
        exactly this affine law.
        """
        if not self._shortcut:
            return None
        H, n, ns = self._H, self._n, self._n_state
        cols = np.r_[np.arange(H.shape[1])[self._ixu], np.arange(H.shape[1])[self._iy]]
        cols = np.r_[cols, np.arange(H.shape[1])[self._ir], H.shape[1] - 1]
        rows = np.r_[np.arange(ns), np.arange(n, n + self._nu), np.arange(ns, H.shape[0])]
        return LinearLaw(matrix=H[np.ix_(rows, cols)], n_state=ns)

    def linear_state(self) -> NDArray[np.float64]:
        """A copy of the controller state ``c = [x, u_prev, b_prev, g]``, ``(states + inputs + 2 ramps,)``.

        ``b_prev`` and ``g`` (last bias and slope of the outputs with a ramp disturbance model) are
        empty for a model without integrating channels.
        """
        return self._z[self._ixu].copy()

    def linear_sync(self, state: ArrayLike, steps: int) -> None:
        """Set ``c = [x, u_prev, b_prev, g]`` after ``steps`` samples that followed :meth:`linear_law`.

        The steps are counted as shortcut steps.
        """
        self._z[self._ixu] = state
        self._steps += steps
        self._shortcut_steps += steps

    # ------------------------------------------------------------------ internals
    def _solve(self, z: np.ndarray) -> np.ndarray:
        nu = self._nu
        u_prev = z[self._iu].copy()
        shift = self._bound_shift @ u_prev
        t0 = time.perf_counter()
        x, status = self._backend.solve(self._q_map @ z, self._l0 - shift, self._u0 - shift)
        self._solve_time += time.perf_counter() - t0
        self._solver_calls += 1
        if status == SOLVED:
            du = x[:nu]
        else:
            self._fallbacks += 1
            self._statuses[status] = self._statuses.get(status, 0) + 1
            du = self._move_map[:nu] @ z
        # Projection onto the first move's bounds: a no-op for an exact optimum, removes OSQP's
        # tolerance-sized violations, and makes the fallback safe.
        du = np.clip(du, -self._du_max, self._du_max)
        u = np.clip(u_prev + du, self._u_min, self._u_max)
        if self._ramp.size:
            z[self._ib] = self._ramp_map @ z
        z[self._ix] = self._A @ z[self._ix] + self._B @ u
        z[self._iu] = u
        return u

    def _signal(self, name: str, v) -> np.ndarray:
        try:
            a = np.array(v, dtype=float)
        except (TypeError, ValueError):
            raise SignalError(f"{name}: expected {self._ny} numbers, got {v!r}") from None
        if a.shape != self._yshape:
            raise SignalError(f"{name}: has shape {a.shape}, expected ({self._ny},) (one value per output)")
        if not np.all(np.isfinite(a)):
            raise SignalError(f"{name} = {a.tolist()}; every entry must be finite")
        return a


def _dmc_law(su, qw, rw, P: int, M: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The stacked least-squares matrix ``[Q^½ Su; R^½]`` and the DMC gain ``(M inputs, P outputs)``.

    The gain ``(Su'Q Su + R)^-1 Su'Q`` comes by least squares on the stacked matrix, not from the
    normal equations.
    """
    sq = np.sqrt(np.tile(qw, P))
    sr = np.sqrt(np.tile(rw, M))
    stacked = np.vstack([sq[:, None] * su, np.diag(sr)])
    rhs = np.vstack([np.diag(sq), np.zeros((M * rw.size, P * qw.size))])
    gain = np.linalg.lstsq(stacked, rhs, rcond=None)[0]
    return stacked, gain


def _slack_rows(
    bounds: tuple[tuple[NDArray[np.float64], NDArray[np.float64], int], ...],
) -> NDArray[np.float64]:
    """Rows, maps of z, whose every entry is <= 0 exactly when every finite bound is met.

    Each ``(mat, bound, sign)`` bounds ``mat @ z`` above (sign 1) or below (sign -1) by ``bound``;
    infinite bounds give no row.
    """
    rows = []
    for mat, bound, sign in bounds:
        ok = np.isfinite(bound)
        r = sign * mat[ok]
        r[:, -1] -= sign * bound[ok]
        rows.append(r)
    return np.vstack(rows)


def _ramp_rows(
    E: NDArray[np.float64], C: NDArray[np.float64], ramp: NDArray[np.intp], kappa: float, ix: slice, ib: int
) -> NDArray[np.float64]:
    """The ramp disturbance model: adds ``-j g`` to the tracking error ``E`` (a map of z, rows
    ``(P * outputs)``) of each ramp output at step j, and returns the rows, maps of z, of the next
    ``[b_prev; g]`` (``2 * len(ramp)`` of them; b = y - C x, g = (1 - κ) g_prev + κ (b - b_prev))."""
    ny = C.shape[0]
    P = E.shape[0] // ny
    nr = ramp.size
    Fb = np.zeros((2 * nr, E.shape[1]))
    for m, i in enumerate(ramp):
        Fb[m, ny + i] = 1.0  # z = [r, y, ...]: y_i
        Fb[m, ix] = -C[i]
        Fb[nr + m] = kappa * Fb[m]
        Fb[nr + m, ib + m] -= kappa
        Fb[nr + m, ib + nr + m] += 1.0 - kappa
        E[np.arange(P) * ny + i] -= np.arange(1, P + 1)[:, None] * Fb[nr + m]
    return Fb


def _check_reach(model: Model, P: int, qw: np.ndarray) -> None:
    """Every input that drives a weighted output must act on it within the prediction horizon."""
    active = active_channels(model) & (qw[:, None] > 0)
    for j in range(model.n_inputs):
        if active[:, j].any():
            dmin = int(model.delay_samples[active[:, j], j].min())
            if P <= dmin:
                raise MPCSettingsError(
                    f"prediction_horizon = {P} does not reach past the {dmin}-sample delay of input"
                    f" {model.input_names[j]!r}; use prediction_horizon > {dmin}"
                )
