"""Running a controller against the plant.

Any object with a method ``step(y_measured, r) -> u`` is a controller.  At
sample ``k`` the loop measures ``y_k`` (plant output + disturbance response +
white noise), asks the controller for ``u_k`` with the setpoint ``r_k``, and
advances the plant (see :mod:`sim.plant` for the timing convention).

The record is taken before the controller sees ``y_k``, and the setpoint rows
it sees come from a private copy, so a controller that filters its arguments
in place cannot corrupt the result.  A controller must return ``inputs``
numbers per sample (no silent broadcasting of a scalar).  The per-sample loop
does one matrix product and a few copies besides the controller, because
``elapsed`` (and the closed-loop benchmark) counts the whole loop.

Fast path.  A controller whose law is affine on most steps (the MPC off its
bounds) may say so with ``linear_law() -> LinearLaw``, ``linear_state()`` and
``linear_sync(state, steps)`` (see :class:`LinearLaw`).  The loop then runs the
controller and the plant as one stacked linear recursion — one matrix-vector
product per sample, the measured signals folded in from rows prepared for the
whole record — and checks the law's slacks a block of samples at a time with
one matrix product.  The first sample of a block whose slack is not safely
negative (or whose state is not finite) goes through the controller's own
``step`` after its state is synced; the rest of that block is recomputed.
Samples where the setpoint moves (where bounds bind in practice) are checked
one at a time, so a handover there wastes no fused steps.
The record equals the plain loop's up to floating-point re-association.
Controllers without ``linear_law`` (or returning ``None``) get the plain loop.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._channel_model import Model, as_model
from ._fused import Split, copy_split
from ._validate import as_signal, per_channel
from .errors import SignalError
from .plant import realise
from .signals import as_generator

__all__ = ["Controller", "ClosedLoopResult", "LinearLaw", "closed_loop"]

# A law step is taken only when every slack is <= -_MARGIN * max(1, |bound|): a slack this close to
# zero goes to the controller, which decides it with its own arithmetic, so re-association in the
# fused product can never flip which samples reach its constrained path.
_MARGIN = 1e-9
_MAX_BLOCK, _AFTER_HANDOVER = 256, 4


class Controller(Protocol):
    def step(self, y_measured: NDArray[np.float64], r: NDArray[np.float64]) -> ArrayLike:  # pragma: no cover
        """Return the input ``u_k`` ``(inputs,)`` for measurement ``y_k`` and setpoint ``r_k``."""


@dataclass(frozen=True, eq=False, init=False)
class LinearLaw:
    """A controller's exact affine law, offered by ``controller.linear_law()`` for the fast loop.

    With the controller's internal state ``c_k`` (``n_state`` numbers, read by
    ``controller.linear_state()``) and ``v_k = [c_k, y_k, r_k, 1]``, the product
    ``w = matrix @ v_k`` stacks ``[c_{k+1}; u_k; slack_k]``.  The promise: when
    every entry of ``slack_k`` is <= 0, ``controller.step(y_k, r_k)`` would
    return ``u_k`` and move the state to ``c_{k+1}`` (and count one step).
    ``controller.linear_sync(state, steps)`` sets the state and counts
    ``steps`` samples that followed the law, as ``step`` would have.

    Attributes
    ----------
    matrix : (n_state + inputs + slacks, n_state + 2 * outputs + 1) ndarray
        Rows ``[c_{k+1}; u_k; slack_k]``; columns ``[c_k, y_k, r_k, 1]``.
    n_state : int
        Length of ``c_k``.
    """

    matrix: NDArray[np.float64]
    n_state: int

    def __init__(self, matrix: ArrayLike, n_state: int) -> None:
        m = np.array(matrix, dtype=float)
        if m.ndim != 2:
            raise SignalError(f"LinearLaw.matrix: expected a 2-D array, got shape {m.shape}")
        if not np.all(np.isfinite(m)):
            raise SignalError(
                "LinearLaw.matrix: has NaN or inf entries; leave out the slack rows of absent bounds"
            )
        if isinstance(n_state, bool) or not isinstance(n_state, int | np.integer):
            raise SignalError(f"LinearLaw.n_state = {n_state!r}; expected an int >= 0")
        if not 0 <= n_state <= m.shape[0]:
            raise SignalError(f"LinearLaw.n_state = {n_state}; expected 0 <= n_state <= {m.shape[0]}")
        m.flags.writeable = False
        object.__setattr__(self, "matrix", m)
        object.__setattr__(self, "n_state", int(n_state))


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """A closed-loop record.  All series are ``(samples, channels)``.

    Attributes
    ----------
    r : (samples, outputs) ndarray
        Setpoints.
    u : (samples, inputs) ndarray
        Controller outputs (plant inputs).
    y : (samples, outputs) ndarray
        Measured outputs (what the controller and the identification see).
    y_true : (samples, outputs) ndarray
        Noise-free outputs, disturbance response included.
    d : (samples, disturbances) ndarray
        The unmeasured disturbance signal (zero columns when there is none).
    y_disturbance : (samples, outputs) ndarray
        The disturbance's contribution to the outputs.
    noise : (samples, outputs) ndarray
        The measurement noise added to ``y_true``.
    sample_time : float
    input_names, output_names, disturbance_names : tuple of str
    controller_info : dict
        Whatever the controller reports in its ``stats()`` (e.g. solver calls).
    elapsed : float
        Wall-clock seconds of the loop.
    """

    r: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_true: np.ndarray
    d: np.ndarray
    y_disturbance: np.ndarray
    noise: np.ndarray
    sample_time: float
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    disturbance_names: tuple[str, ...] = ()
    controller_info: dict[str, Any] = field(default_factory=dict)
    elapsed: float = 0.0

    @property
    def n_samples(self) -> int:
        return self.y.shape[0]

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times ``k * Ts``, shape ``(samples,)``."""
        return np.arange(self.n_samples, dtype=float) * self.sample_time


def closed_loop(
    plant: Model,
    controller: Controller,
    setpoints: ArrayLike,
    *,
    disturbance_model: Model | None = None,
    disturbance: ArrayLike | None = None,
    noise_std: ArrayLike = 0.0,
    rng: np.random.Generator | int | None = None,
) -> ClosedLoopResult:
    """Simulate ``controller`` against ``plant`` over the setpoint schedule.

    Parameters
    ----------
    plant : FOPTDModel or any sim.Model (e.g. sim.ChannelModel)
        The true process P (possibly a perturbed control model).
    controller : object with ``step(y_measured, r) -> u``
        Fresh controller; it is stepped once per sample (or, on the fast
        path, follows its :class:`LinearLaw` between ``step`` calls).
    setpoints : (samples, outputs) array_like
        ``r_k``; the record has as many samples.
    disturbance_model : FOPTDModel or any sim.Model, optional
        Unmeasured-disturbance block D (outputs x disturbances).
    disturbance : (samples, disturbances) array_like, optional
        The disturbance signal (e.g. feed flow F); required with
        ``disturbance_model``.
    noise_std : float or (outputs,) array_like
        Standard deviation of the white measurement noise (paper: 0.032).
    rng : numpy.random.Generator or int, optional
        Required when ``noise_std > 0``.

    Returns
    -------
    ClosedLoopResult
    """
    as_model("plant", plant, SignalError)
    if not callable(getattr(controller, "step", None)):
        raise SignalError("controller: needs a step(y_measured, r) -> u method")
    ny = plant.n_outputs
    r = as_signal("setpoints", setpoints, ny)
    n = r.shape[0]
    d, y_dist, d_names = _disturbance(plant, disturbance_model, disturbance, n)
    std = per_channel("noise_std", noise_std, ny)
    if np.any(std > 0):
        noise = as_generator(rng).standard_normal((n, ny)) * std
    else:
        noise = np.zeros((n, ny))
    y_off = y_dist + noise  # what adds to C x in every measurement

    A, B, C = realise(plant)
    r_seen = r.copy()  # the controller gets views of a copy: mutating them cannot corrupt the record
    t0 = time.perf_counter()
    law = _law(controller)
    if law is not None:
        u_rec, y_rec = _linear_loop(law, controller, (A, B, C), r_seen, y_off)
    else:
        u_rec, y_rec = _plain_loop(controller, (A, B, C), r_seen, y_off)
    elapsed = time.perf_counter() - t0
    if not np.all(np.isfinite(u_rec)):
        k = int(np.argwhere(~np.isfinite(u_rec))[0, 0])
        raise SignalError(f"controller: returned a non-finite input at sample {k}")
    stats = getattr(controller, "stats", None)
    info = dict(stats()) if callable(stats) else {}
    return ClosedLoopResult(
        r=r,
        u=u_rec,
        y=y_rec,
        y_true=y_rec - noise,
        d=d,
        y_disturbance=y_dist,
        noise=noise,
        sample_time=plant.sample_time,
        input_names=plant.input_names,
        output_names=plant.output_names,
        disturbance_names=d_names,
        controller_info=info,
        elapsed=elapsed,
    )


def _disturbance(
    plant: Model, model: Model | None, signal: ArrayLike | None, n: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[str, ...]]:
    """The checked disturbance signal ``(n, disturbances)``, its output response ``(n, outputs)`` and
    the disturbance names (no columns, zeros and ``()`` without a disturbance model)."""
    ny = plant.n_outputs
    if model is None:
        if signal is not None:
            raise SignalError("disturbance: given without a disturbance_model")
        return np.zeros((n, 0)), np.zeros((n, ny)), ()
    as_model("disturbance_model", model, SignalError)
    if model.n_outputs != ny or model.sample_time != plant.sample_time:
        raise SignalError(
            "disturbance_model: must have the plant's outputs and sample time"
            f" ({ny} outputs, Ts = {plant.sample_time:g})"
        )
    if signal is None:
        raise SignalError("disturbance: a disturbance_model needs a disturbance signal")
    d = as_signal("disturbance", signal, model.n_inputs, n_samples=n)
    return d, model.simulate(d), model.input_names


def _plain_loop(controller, abc, r_seen: np.ndarray, y_off: np.ndarray):
    """``(u, y)`` records, stepping the controller on every sample."""
    A, B, C = abc
    (n, ny), ns, nu = r_seen.shape, A.shape[0], B.shape[1]
    # One product per sample advances the state and gives the next noise-free output:
    # [x_{k+1}; C x_{k+1}] = [[A, B], [C A, C B]] [x_k; u_k].
    step_map = np.block([[A, B], [C @ A, C @ B]])
    xu = np.zeros(ns + nu)
    y_off = np.vstack([y_off, np.zeros((1, ny))])  # row n is never measured; it saves a branch
    u_rec = np.empty((n, nu))
    y_rec = np.empty((n, ny))
    step = controller.step
    ndarray, u_shape = np.ndarray, (nu,)
    yk = y_off[0].copy()  # the plant starts at rest: y_0 = C 0 + offsets
    for k in range(n):
        y_rec[k] = yk  # recorded before the controller sees (and might mutate) yk
        uk = step(yk, r_seen[k])
        if type(uk) is not ndarray or uk.shape != u_shape:
            uk = _input(uk, nu, k)
        u_rec[k] = uk
        xu[ns:] = uk
        w = step_map @ xu
        xu[:ns] = w[:ns]
        yk = w[ns:] + y_off[k + 1]
    return u_rec, y_rec


def _law(controller) -> LinearLaw | None:
    """The controller's :class:`LinearLaw`, or ``None`` for the plain loop."""
    get = getattr(controller, "linear_law", None)
    law = get() if callable(get) else None
    if law is None:
        return None
    if not isinstance(law, LinearLaw):
        raise SignalError(
            f"controller: linear_law() returned {type(law).__name__}; expected a sim LinearLaw or None"
        )
    for name in ("linear_state", "linear_sync"):
        if not callable(getattr(controller, name, None)):
            raise SignalError(
                f"controller: has linear_law() but no {name}() method; add it or drop linear_law"
            )
    return law


@dataclass(frozen=True)
class _Recursion:
    """The fused controller-plant recursion of one :class:`LinearLaw` on one plant.

    Row ``k`` of the work array is ``[y_off_k, r_k, 1, c_k, x_k, u_{k-1}]`` (then scratch columns
    when ``split`` is set); ``fused`` maps its first ``n_in`` entries to ``[c_{k+1}, x_{k+1}, u_k]``.

    Attributes
    ----------
    fused : (n_state + states + inputs, n_in) ndarray
    slack : (n_in, slacks + 1) ndarray
        The law's slack rows, transposed, then the divergence guard column.
    margin : float
        A slack at or below ``-margin`` is safely inactive.
    split : Split or None
        The dense-rows-plus-copies form of ``fused`` for long delay lines (see :mod:`sim._fused`).
    ne, nc, n_in, nu : int
        Exogenous columns ``2 outputs + 1``, controller states, inputs to ``fused``, inputs.
    """

    fused: np.ndarray
    slack: np.ndarray
    margin: float
    split: Split | None
    ne: int
    nc: int
    n_in: int
    nu: int


def _fuse(law: LinearLaw, abc, ny: int) -> _Recursion:
    """The :class:`_Recursion` of ``law`` closed around the plant ``abc = (A, B, C)``."""
    A, B, C = abc
    ns, nu = A.shape[0], B.shape[1]
    nc, L = law.n_state, law.matrix
    if L.shape[1] != nc + 2 * ny + 1 or L.shape[0] < nc + nu:
        raise SignalError(
            f"controller: linear_law() matrix has shape {L.shape}; expected ({nc} + {nu} + slacks,"
            f" {nc + 2 * ny + 1}) for n_state = {nc}, {nu} inputs and {ny} outputs"
        )
    ly, lr, l1, lc = L[:, nc : nc + ny], L[:, nc + ny : nc + 2 * ny], L[:, -1:], L[:, :nc]
    ne = 2 * ny + 1
    n_in = ne + nc + ns
    law_rows = np.hstack([ly, lr, l1, lc, ly @ C])  # the law on [y_off, r, 1, c, x], y = C x + y_off
    to_u = law_rows[nc : nc + nu]
    plant_rows = B @ to_u
    plant_rows[:, ne + nc :] += A
    fused = np.vstack([law_rows[:nc], plant_rows, to_u])  # -> [c_{k+1}, x_{k+1}, u_k]
    # The last column sums the row minus 1e300: -1e300 while the row is finite, inf or NaN once it
    # is not, so one product and one max check every slack and that the loop has not diverged.
    guard = np.ones((n_in, 1))
    guard[2 * ny] = -1e300
    slack = np.hstack([law_rows[nc + nu :].T, guard])
    margin = _MARGIN * max(1.0, float(np.abs(l1[nc + nu :]).max(initial=0.0)))
    split = copy_split(fused, n_in + nu, slack)  # long delay lines: dense rows plus copies (sim._fused)
    return _Recursion(fused, slack, margin, split, ne, nc, n_in, nu)


def _work(rec: _Recursion, r_seen: np.ndarray, y_off: np.ndarray, c0: np.ndarray) -> np.ndarray:
    """The ``(samples + 1, columns)`` work array with its exogenous part and ``c_0`` filled in."""
    n, ny = r_seen.shape
    n_scratch = 0 if rec.split is None else rec.split.rows.shape[0]
    work = np.zeros((n + 1, rec.n_in + rec.nu + n_scratch))
    work[:n, :ny] = y_off
    work[:n, ny : 2 * ny] = r_seen
    work[:n, 2 * ny] = 1.0
    work[0, rec.ne : rec.ne + rec.nc] = c0
    return work


def _moves(r_seen: np.ndarray) -> tuple[list[bool], list[int]]:
    """Per sample: whether the setpoint moves there, and the first move after it (or ``samples``).

    Python lists, since the loop reads them once per block.
    """
    n = r_seen.shape[0]
    moves = np.zeros(n, dtype=bool)
    moves[1:] = np.any(r_seen[1:] != r_seen[:-1], axis=1)
    next_move = np.r_[np.flatnonzero(moves), n][np.cumsum(moves)]
    return moves.tolist(), next_move.tolist()


def _handover(controller, rec: _Recursion, work, j: int, steps: int, abc, y_off, r_seen, caller_err):
    """Run sample ``j`` through ``controller.step`` and write row ``j + 1``; the ``y_j`` it was shown.

    The controller's state is first synced to the fused one (``steps`` samples since the last sync).
    """
    A, B, C = abc
    ne, nc, n_in, nu = rec.ne, rec.nc, rec.n_in, rec.nu
    controller.linear_sync(work[j, ne : ne + nc].copy(), steps)
    xj = work[j, ne + nc : n_in]
    yj = C @ xj + y_off[j]
    shown = yj.copy()  # recorded before the controller sees (and might mutate) it
    with np.errstate(**caller_err):
        uj = controller.step(yj, r_seen[j])
    if type(uj) is not np.ndarray or uj.shape != (nu,):
        uj = _input(uj, nu, j)
    work[j + 1, ne : ne + nc] = _linear_state(controller, nc)
    work[j + 1, ne + nc : n_in] = A @ xj + B @ uj
    work[j + 1, n_in : n_in + nu] = uj
    return shown


def _linear_loop(law: LinearLaw, controller, abc, r_seen: np.ndarray, y_off: np.ndarray):
    """``(u, y)`` records of the fused controller-plant recursion (see the module docstring).

    Sample ``k`` writes everything after the exogenous part of row ``k + 1`` of the work array
    (see :class:`_Recursion`) with a single product of ``fused`` and the first ``n_in`` entries of
    row ``k``; blocks of samples are then checked at once and handed over where a slack may bind.
    """
    n, C = r_seen.shape[0], abc[2]
    rec = _fuse(law, abc, r_seen.shape[1])
    ne, nc, n_in, nu, split, slack, margin = (
        rec.ne, rec.nc, rec.n_in, rec.nu, rec.split, rec.slack, rec.margin
    )  # fmt: skip
    work = _work(rec, r_seen, y_off, _linear_state(controller, nc))
    rows_in, rows_out = work[:n, :n_in], work[1:, ne : n_in + nu]
    # Constrained samples cluster where the setpoint moves: such a sample is checked on its own,
    # so a handover there wastes no fused steps; elsewhere blocks grow after a handover.
    move_at, next_at = _moves(r_seen)
    handed = {}  # sample -> the y the controller was shown
    caller_err = np.geterr()
    fdot = rec.fused.dot  # the bound method skips np.dot's __array_function__ dispatch per sample
    if split is not None:
        ddot, gather, scratch = split.rows.dot, split.gather, work[:n, n_in + nu :]
        factors, slack_mix = work[:n, n_in + nu + split.n_dense :], split.slack
    k = synced = 0
    block = _MAX_BLOCK
    with np.errstate(all="ignore"):  # a diverging loop is handed to the controller, which reports it
        while k < n:
            k1 = k + 1 if move_at[k] else min(k + block, next_at[k])
            if split is None:
                for v, w in zip(rows_in[k:k1], rows_out[k:k1], strict=True):
                    fdot(v, out=w)
            else:
                blk = (rows_in[k:k1], work[k:k1], scratch[k:k1], rows_out[k:k1])
                for v, row, dst, w in zip(*blk, strict=True):
                    ddot(v, out=dst)
                    row.take(gather, out=w, mode="clip")  # mode="clip": no buffered bounds check
            checks = rows_in[k:k1] @ slack if split is None else factors[k:k1] @ slack_mix
            if checks.max() <= -margin:  # NaN compares false
                block = _MAX_BLOCK if k1 == k + 1 else min(2 * block, _MAX_BLOCK)
                k = k1
                continue
            j = k + int(np.argmin(checks.max(axis=1) <= -margin))
            handed[j] = _handover(controller, rec, work, j, j - synced, abc, y_off, r_seen, caller_err)
            k = synced = j + 1
            block = _AFTER_HANDOVER
    controller.linear_sync(work[n, ne : ne + nc].copy(), n - synced)
    u_rec = work[1:, n_in : n_in + nu].copy()
    y_rec = work[:n, ne + nc : n_in] @ C.T + y_off
    for j, yj in handed.items():
        y_rec[j] = yj
    return u_rec, y_rec


def _linear_state(controller, nc: int) -> np.ndarray:
    """``controller.linear_state()`` as an ``(n_state,)`` float array, or a :class:`SignalError`."""
    c = np.array(controller.linear_state(), dtype=float)
    if c.shape != (nc,):
        raise SignalError(f"controller: linear_state() has shape {c.shape}; expected ({nc},)")
    return c


def _input(uk, nu: int, k: int) -> np.ndarray:
    """A controller's output as an ``(inputs,)`` float array, or a :class:`SignalError`."""
    try:
        a = np.array(uk, dtype=float)
    except (TypeError, ValueError):
        raise SignalError(f"controller: returned {uk!r} at sample {k}; expected {nu} numbers") from None
    if a.shape != (nu,):
        raise SignalError(
            f"controller: returned shape {a.shape} at sample {k}; expected ({nu},), one value per input"
        )
    return a
