"""The fused loop: a controller's :class:`LinearLaw` and the plant run as one linear recursion.

A controller whose law is affine on most steps (the MPC off its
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
A dither (see :mod:`sim._closed_loop`) enters the recursion as more
exogenous columns that the plant rows and the recorded input read and the law
does not; the clipping of the dithered input to its limits is affine on one
side of each bound, so the bounds join the slack rows and a sample whose
dithered input would cross one goes through the controller and is clipped.
The record equals the plain loop's up to floating-point re-association.
Controllers without ``linear_law`` (or returning ``None``) get the plain loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._copy_split import Split, copy_split
from .errors import SignalError

__all__ = ["Dither", "LinearLaw", "as_input", "fused_loop"]

# A law step is taken only when every slack is <= -_MARGIN * max(1, |bound|): a slack this close to
# zero goes to the controller, which decides it with its own arithmetic, so re-association in the
# fused product can never flip which samples reach its constrained path.
_MARGIN = 1e-9
_MAX_BLOCK, _AFTER_HANDOVER = 256, 4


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
class Dither:
    """A checked dither and the limits its sum with the controller's output is clipped to.

    Attributes
    ----------
    signal : (samples, inputs) ndarray
    lo, hi : (inputs,) ndarray
        ``-inf``/``inf`` where an input has no bound.
    """

    signal: NDArray[np.float64]
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]

    def applied(self, u: np.ndarray, k: int) -> np.ndarray:
        """The plant input of sample ``k`` for controller output ``u``."""
        return np.clip(u + self.signal[k], self.lo, self.hi)


@dataclass(frozen=True)
class _Recursion:
    """The fused controller-plant recursion of one :class:`LinearLaw` on one plant.

    Row ``k`` of the work array is ``[y_off_k, r_k, 1, e_k, c_k, x_k, u_{k-1}]`` (``e_k`` the dither,
    no columns without one; then scratch columns when ``split`` is set); ``fused`` maps its first
    ``n_in`` entries to ``[c_{k+1}, x_{k+1}, u_k]``, ``u_k`` the plant input.

    Attributes
    ----------
    fused : (n_state + states + inputs, n_in) ndarray
    slack : (n_in, slacks + 1) ndarray
        The law's slack rows, transposed, then the divergence guard column.
    margin : float
        A slack at or below ``-margin`` is safely inactive.
    split : Split or None
        The dense-rows-plus-copies form of ``fused`` for long delay lines (see :mod:`sim._copy_split`).
    ne, nc, n_in, nu : int
        Exogenous columns ``2 outputs + 1`` (+ inputs with a dither), controller states, inputs to
        ``fused``, inputs.
    """

    fused: np.ndarray
    slack: np.ndarray
    margin: float
    split: Split | None
    ne: int
    nc: int
    n_in: int
    nu: int


def _fuse(law: LinearLaw, abc, ny: int, dith: Dither | None = None) -> _Recursion:
    """The :class:`_Recursion` of ``law`` closed around the plant ``abc = (A, B, C)``, with ``dith``
    added to the law's input before the plant."""
    A, B, C = abc
    ns, nu = A.shape[0], B.shape[1]
    nc, L = law.n_state, law.matrix
    if L.shape[1] != nc + 2 * ny + 1 or L.shape[0] < nc + nu:
        raise SignalError(
            f"controller: linear_law() matrix has shape {L.shape}; expected ({nc} + {nu} + slacks,"
            f" {nc + 2 * ny + 1}) for n_state = {nc}, {nu} inputs and {ny} outputs"
        )
    ly, lr, l1, lc = L[:, nc : nc + ny], L[:, nc + ny : nc + 2 * ny], L[:, -1:], L[:, :nc]
    nd = 0 if dith is None else nu
    ne = 2 * ny + 1 + nd
    n_in = ne + nc + ns
    # the law on [y_off, r, 1, e, c, x] (y = C x + y_off; the law does not see the dither e)
    law_rows = np.hstack([ly, lr, l1, np.zeros((L.shape[0], nd)), lc, ly @ C])
    to_u = law_rows[nc : nc + nu].copy()
    if nd:
        to_u[:, 2 * ny + 1 : ne] += np.eye(nd)  # the plant input: the law's output + e
    plant_rows = B @ to_u
    plant_rows[:, ne + nc :] += A
    fused = np.vstack([law_rows[:nc], plant_rows, to_u])  # -> [c_{k+1}, x_{k+1}, u_k]
    slack_rows = law_rows[nc + nu :]
    if dith is not None:  # u_k <= hi and lo <= u_k where finite: the clip is the identity there
        up, dn = np.isfinite(dith.hi), np.isfinite(dith.lo)
        upper, lower = to_u[up].copy(), -to_u[dn]
        upper[:, 2 * ny] -= dith.hi[up]
        lower[:, 2 * ny] += dith.lo[dn]
        slack_rows = np.vstack([slack_rows, upper, lower])
    # The last column sums the row minus 1e300: -1e300 while the row is finite, inf or NaN once it
    # is not, so one product and one max check every slack and that the loop has not diverged.
    guard = np.ones((n_in, 1))
    guard[2 * ny] = -1e300
    slack = np.hstack([slack_rows.T, guard])
    margin = _MARGIN * max(1.0, float(np.abs(slack_rows[:, 2 * ny]).max(initial=0.0)))
    split = copy_split(fused, n_in + nu, slack)  # long delay lines: dense rows plus copies (sim._copy_split)
    return _Recursion(fused, slack, margin, split, ne, nc, n_in, nu)


def _work(
    rec: _Recursion, r_seen: np.ndarray, y_off: np.ndarray, c0: np.ndarray, dith: Dither | None
) -> np.ndarray:
    """The ``(samples + 1, columns)`` work array with its exogenous part and ``c_0`` filled in."""
    n, ny = r_seen.shape
    n_scratch = 0 if rec.split is None else rec.split.rows.shape[0]
    work = np.zeros((n + 1, rec.n_in + rec.nu + n_scratch))
    work[:n, :ny] = y_off
    work[:n, ny : 2 * ny] = r_seen
    work[:n, 2 * ny] = 1.0
    if dith is not None:
        work[:n, 2 * ny + 1 : rec.ne] = dith.signal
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


def _handover(controller, rec: _Recursion, work, j: int, steps: int, abc, y_off, r_seen, caller_err, dith):
    """Run sample ``j`` through ``controller.step`` and write row ``j + 1``; the ``y_j`` it was shown.

    The controller's state is first synced to the fused one (``steps`` samples since the last sync);
    the plant gets the controller's input plus the dither, clipped (``dith``, or ``None``).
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
        uj = as_input(uj, nu, j)
    if dith is not None:
        uj = dith.applied(uj, j)
    work[j + 1, ne : ne + nc] = _linear_state(controller, nc)
    work[j + 1, ne + nc : n_in] = A @ xj + B @ uj
    work[j + 1, n_in : n_in + nu] = uj
    return shown


def fused_loop(
    law: LinearLaw, controller, abc, r_seen: np.ndarray, y_off: np.ndarray, dith: Dither | None = None
):
    """``(u, y)`` records of the fused controller-plant recursion (see the module docstring).

    Sample ``k`` writes everything after the exogenous part of row ``k + 1`` of the work array
    (see :class:`_Recursion`) with a single product of ``fused`` and the first ``n_in`` entries of
    row ``k``; blocks of samples are then checked at once and handed over where a slack may bind.
    """
    n, C = r_seen.shape[0], abc[2]
    rec = _fuse(law, abc, r_seen.shape[1], dith)
    ne, nc, n_in, nu, split, slack, margin = (
        rec.ne, rec.nc, rec.n_in, rec.nu, rec.split, rec.slack, rec.margin
    )  # fmt: skip
    work = _work(rec, r_seen, y_off, _linear_state(controller, nc), dith)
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
            handed[j] = _handover(controller, rec, work, j, j - synced, abc, y_off, r_seen, caller_err, dith)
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


def as_input(uk, nu: int, k: int) -> np.ndarray:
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
