"""Splitting the fused closed-loop map into a dense part and pure copies (long delay lines).

A model whose state is mostly shift registers (a step-response model: one
register per input as long as its coefficients) gives a fused map whose rows
are mostly a single 1: ``x_{k+1}[p] = x_k[p - 1]``.  A dense product spends
rows x columns multiply-adds on them; this computes only the other rows
densely and gathers the copies, two calls per sample instead of one but far
fewer operations once the register rows dominate.  The bound slacks, affine
in a few move variables however long the state, are checked through a
low-rank factor of their matrix computed in the same dense product.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Split", "copy_split"]

# Split only when copies are at least this share of the rows and the map is at least this tall: below
# that, one dense product (one call) costs less than two calls and a gather.
_MIN_COPY_SHARE, _MIN_ROWS = 0.5, 64


@dataclass(frozen=True, eq=False)
class Split:
    """The fused map as dense rows plus copies, and the slack check through a low-rank factor.

    With ``row`` a work row whose first ``fused.shape[1]`` entries are the
    product's input ``v`` and whose entries from ``scratch_at`` on hold
    ``rows @ v``: ``row[gather]`` equals ``fused @ v`` exactly (a copy row has
    one entry, exactly 1.0), and ``row[scratch_at + n_dense:] @ slack`` equals
    ``v @ slack_full`` up to rounding (the caller's margin absorbs it).

    Attributes
    ----------
    rows : (n_dense + rank + 1, fused columns) ndarray
        Dense rows of ``fused``, then the slack factor and the guard column.
    gather : (fused rows,) intp ndarray
    n_dense : int
    slack : (rank + 1, slacks + 1) ndarray
    """

    rows: np.ndarray
    gather: np.ndarray
    n_dense: int
    slack: np.ndarray


def copy_split(fused: np.ndarray, scratch_at: int, slack: np.ndarray) -> Split | None:
    """A :class:`Split` of ``fused`` and ``slack`` (``(columns, slacks + 1)``, the guard last), or
    ``None`` when the single dense product is cheaper."""
    rows = fused.shape[0]
    nz = fused != 0
    first = np.argmax(nz, axis=1)
    single = (nz.sum(axis=1) == 1) & (fused[np.arange(rows), first] == 1.0)
    if rows < _MIN_ROWS or single.sum() < _MIN_COPY_SHARE * rows:
        return None
    dense = np.flatnonzero(~single)
    gather = first.astype(np.intp)
    gather[dense] = scratch_at + np.arange(dense.size)
    s = slack[:, :-1]
    if s.shape[1]:
        u, sv, vt = np.linalg.svd(s, full_matrices=False)
        r = int(np.sum(sv > 1e-13 * sv[0])) if sv[0] > 0 else 0
        factor, mix = u[:, :r] * sv[:r], vt[:r]
    else:
        factor, mix = np.zeros((s.shape[0], 0)), np.zeros((0, 0))
    out = np.zeros((mix.shape[0] + 1, s.shape[1] + 1))
    out[:-1, :-1] = mix
    out[-1, -1] = 1.0
    stacked = np.vstack([fused[dense], factor.T, slack[:, -1:].T])
    return Split(np.ascontiguousarray(stacked), gather, dense.size, out)
