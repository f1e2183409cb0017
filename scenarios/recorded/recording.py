"""Recorded plant data for ``mpm diagnose``: validation and the choice of the rows to identify.

Rows are numbered as a spreadsheet shows them (see :mod:`.table`).  Every problem is one
:class:`ScenarioError` line naming the column and the rows.  Of the informative segments
(:mod:`.segments`), the one with the most setpoint changes is identified, since the
estimators take one contiguous record.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ScenarioError
from .model_file import ModelFile
from .segments import informative_segments
from .table import format_rows, read_table

__all__ = ["Recording", "load_recording"]


@dataclass(frozen=True, eq=False)
class Recording:
    """The rows of a record that are identified, split by signal.

    Attributes
    ----------
    r : (samples, setpoints) ndarray
    u : (samples, inputs) ndarray
    y : (samples, outputs) ndarray
    measured : (samples, measured) ndarray or None
    rows : (first, last)
        File rows used (inclusive).
    segments : tuple of (first, last, setpoint changes)
        Every candidate segment found, in file order.
    warnings : tuple of str
        Dropped rows, unchecked sample time and the like.
    n_rows : int
        Data rows in the file.
    """

    r: np.ndarray
    u: np.ndarray
    y: np.ndarray
    measured: np.ndarray | None
    rows: tuple[int, int]
    segments: tuple[tuple[int, int, int], ...]
    warnings: tuple[str, ...]
    n_rows: int
    source: str

    @property
    def n_samples(self) -> int:
        return self.y.shape[0]


def load_recording(path: str | Path, mf: ModelFile, *, lags: int | None = None) -> Recording:
    """Read ``path`` with the column map of ``mf`` and choose the rows to identify.

    Checks, in order: missing columns, NaN gaps (refused or split, per ``mf.nan_policy``),
    sample time, constant signals, segment length and setpoint activity.

    Raises
    ------
    ScenarioError
        One line naming the file, the column and the rows.
    """
    lags = mf.lags if lags is None else lags
    tab = read_table(path)
    src, cols = tab.source, mf.columns
    warn: list[str] = []
    used, time_col = _used_columns(tab, mf, warn)
    data = np.column_stack([tab.column(c) for c in used])
    rows = tab.row_numbers
    nan = np.isnan(data)
    _gaps(src, used, nan, rows, mf.nan_policy, warn)
    valid = ~nan.any(axis=1)
    if time_col is not None:
        _check_sample_time(src, time_col, data[:, -1], valid, rows, mf.model.sample_time)
    sig = data[:, : len(cols.all)]
    _check_not_constant(src, cols.all, sig, valid, rows)
    nr = len(cols.setpoints)
    segs = informative_segments(sig[:, :nr], valid, lags=lags, max_quiet=mf.max_quiet)
    s, e = _best_segment(src, segs, mf, lags, rows, used, nan)
    dropped = np.ones(len(rows), dtype=bool)
    dropped[s:e] = False
    dropped &= valid
    if dropped.any():
        warn.append(f"{src}: using rows {rows[s]}-{rows[e - 1]}; {format_rows(rows[dropped])} not used")
    ni, no = len(cols.inputs), len(cols.outputs)
    sl = sig[s:e]
    return Recording(
        r=sl[:, :nr].copy(),
        u=sl[:, nr : nr + ni].copy(),
        y=sl[:, nr + ni : nr + ni + no].copy(),
        measured=sl[:, nr + ni + no :].copy() if cols.measured else None,
        rows=(int(rows[s]), int(rows[e - 1])),
        segments=tuple((int(rows[a]), int(rows[b - 1]), int(np.sum(c))) for a, b, c in segs),
        warnings=tuple(warn),
        n_rows=len(rows),
        source=src,
    )


def _used_columns(tab, mf: ModelFile, warn: list[str]) -> tuple[list[str], str | None]:
    """The signal columns (and the time column last, when the file has it); missing ones raise."""
    src, cols = tab.source, mf.columns
    missing = [c for c in cols.all if c not in tab.columns]
    if missing:
        raise ScenarioError(
            f"{src}: missing column{'s' if len(missing) > 1 else ''} {', '.join(map(repr, missing))};"
            f" the file has {', '.join(tab.columns)} (map them in the model file's [columns] table)"
        )
    time_col = cols.time if cols.time in tab.columns else None
    if cols.time is not None and time_col is None:
        warn.append(f"{src}: no time column {cols.time!r}; sample time not checked")
    return [*cols.all, *([time_col] if time_col else [])], time_col


def _gaps(src: str, used: list[str], nan: np.ndarray, rows: np.ndarray, policy: str, warn: list[str]) -> None:
    """Refuse NaN gaps, or warn that the record is split at them (``[data] nan``)."""
    if not nan.any():
        return
    c = int(np.flatnonzero(nan.any(axis=0))[0])
    where = f"column {used[c]!r}: NaN or empty in {format_rows(rows[nan[:, c]])}"
    if policy == "refuse":
        raise ScenarioError(f'{src}: {where}; fill the gaps, or set [data] nan = "split" in the model file')
    bad = nan.any(axis=1)
    warn.append(f"{src}: {where}; {format_rows(rows[bad])} skipped, the record is split at the gaps")


def _check_sample_time(
    src: str, time_col: str, t: np.ndarray, valid: np.ndarray, rows: np.ndarray, ts: float
) -> None:
    """Each NaN-free stretch of the time column steps by exactly the model's sample time."""
    idx = np.flatnonzero(valid)
    for seg in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
        if seg.size < 2:
            continue
        dt = np.diff(t[seg])
        off = np.flatnonzero(np.abs(dt - dt[0]) > 1e-6 * max(abs(dt[0]), 1e-12))
        if off.size:
            k = seg[off[0]]
            raise ScenarioError(
                f"{src}: column {time_col!r}: sample time not constant: step {dt[off[0]]:g} at rows"
                f" {rows[k]}-{rows[k + 1]}, {dt[0]:g} before; resample the record to a constant step"
            )
        if abs(dt[0] - ts) > 1e-6 * ts:
            raise ScenarioError(
                f"{src}: column {time_col!r}: sample time {dt[0]:g} (rows {rows[seg[0]]}-{rows[seg[-1]]})"
                f" does not match the model's sample_time = {ts:g}; resample the data or fix [model]"
            )


def _check_not_constant(
    src: str, names: tuple[str, ...], sig: np.ndarray, valid: np.ndarray, rows: np.ndarray
) -> None:
    for c, name in enumerate(names):
        x = sig[valid, c]
        if x.size and np.ptp(x) == 0:
            raise ScenarioError(
                f"{src}: column {name!r} is constant ({x[0]:g}) over {format_rows(rows[valid])};"
                " a constant signal"
                " carries no information (check the column map or pick an active period)"
            )


def _best_segment(src, segs, mf: ModelFile, lags: int, rows, used, nan) -> tuple[int, int]:
    """The segment long and active enough with the most setpoint changes; else why none is."""
    need_n, need_c = 2 * lags + 2, mf.min_setpoint_changes
    ok = [s for s in segs if s[1] - s[0] >= need_n and np.all(s[2] >= need_c)]
    if ok:
        best = max(ok, key=lambda s: (int(np.sum(s[2])), s[1] - s[0]))
        return best[0], best[1]
    if not segs:
        c = int(np.argmax(nan.sum(axis=0)))
        raise ScenarioError(f"{src}: every row has a gap (column {used[c]!r} is NaN or empty throughout)")
    s, e, c = max(segs, key=lambda s: s[1] - s[0])
    span = f"rows {rows[s]}-{rows[e - 1]}"
    if e - s < need_n:
        raise ScenarioError(
            f"{src}: too few samples: the longest informative segment ({span}) has {e - s},"
            f" lags = {lags} needs at least {need_n}; give a longer record or fewer lags"
        )
    j = int(np.argmin(c))
    raise ScenarioError(
        f"{src}: insufficient excitation: column {mf.columns.setpoints[j]!r} changes {int(c[j])} times"
        f" in {span}; at least {need_c} needed (a record with more setpoint moves,"
        " or lower [data] min_setpoint_changes)"
    )
