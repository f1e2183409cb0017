"""Recorded plant data for ``mpm diagnose``: validation and the choice of the rows to identify.

Rows are numbered as a spreadsheet shows them (see :mod:`.table`).  Every problem is one
:class:`ScenarioError` line naming the column and the rows.  Of the informative segments
(:mod:`.segments`), the one with the most setpoint changes is identified, since the
estimators take one contiguous record.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from mpm_testbed._warnings import RecordWarning

from ..errors import ScenarioError
from .model_file import TIME_UNITS, ModelFile
from .segments import informative_segments
from .table import Table, format_rows, read_table

__all__ = ["Recording", "load_recording", "resample_zoh"]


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


def load_recording(source, mf: ModelFile, *, lags: int | None = None) -> Recording:
    """Read ``source`` (a CSV or Parquet path, or a pandas DataFrame) with the column map of ``mf``
    and choose the rows to identify.

    Checks, in order: missing columns, NaN gaps (refused or split, per ``mf.nan_policy``),
    sample time (or resampling to it, with ``[data] resample = "zoh"``), constant signals,
    segment length and setpoint activity.

    Raises
    ------
    ScenarioError
        One line naming the file, the column and the rows.
    """
    lags = mf.lags if lags is None else lags
    cols = mf.columns
    data, rows, t, used, time_col, src, warn = _read(source, mf)
    nan = np.isnan(data)
    _gaps(src, used, nan, rows, mf.nan_policy, warn)
    valid = ~nan.any(axis=1)
    if t is not None:
        _check_sample_time(f"{src}: column {time_col!r}", t, valid, rows, mf.model.sample_time, mf.resample)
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
    for w in warn:
        warnings.warn(w, RecordWarning, stacklevel=2)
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


def _read(source, mf: ModelFile):
    """The used columns (the time column last, in the model's unit), their rows, and the warnings so far."""
    cols = mf.columns
    tab = read_table(source, cols.all, time=cols.time, fmt=mf.table_format)
    src, warn = tab.source, []
    time_col = cols.time if tab.time is not None else None
    if cols.time is not None and time_col is None:
        warn.append(f"{src}: no time column {cols.time!r}; sample time not checked")
    data, rows = tab.values, tab.row_numbers
    t = None if time_col is None else _model_time(tab, mf, time_col)
    if t is not None and mf.resample:
        data, rows, t, w = resample_zoh(
            data, rows, t, mf.model.sample_time, max_gap=mf.max_gap, where=f"{src}: column {time_col!r}"
        )
        warn += [f"{src}: {x}" for x in w]
    used = [*cols.all, *([time_col] if time_col else [])]
    if t is not None:
        data = np.column_stack([data, t])
    return data, rows, t, used, time_col, src, warn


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


def _model_time(tab: Table, mf: ModelFile, name: str) -> np.ndarray:
    """The time column in the model's time unit (timestamps: since the first, via ``[data] time_unit``)."""
    t = np.asarray(tab.time, dtype=float)
    if not tab.time_is_timestamp:
        return t
    if mf.time_unit is None:
        raise ScenarioError(
            f"{tab.source}: column {name!r} holds timestamps; set [data] time_unit (s, min, h or d:"
            f" the unit of [model] sample_time = {mf.model.sample_time:g}) in the model file"
        )
    return t / TIME_UNITS[mf.time_unit]


def _time_tolerance(t: np.ndarray, ts: float) -> float:
    """How far a step may be from ``ts`` and still count as ``ts``.

    Relative 1e-6 of the step, plus the rounding of the time values themselves: epoch seconds
    (~1.7e9) carry ~2e-7 s of float error, which at a 0.1 s step is 2e-6 relative.
    """
    finite = t[np.isfinite(t)]
    scale = float(np.max(np.abs(finite))) if finite.size else 0.0
    return 1e-6 * abs(ts) + 8 * float(np.spacing(scale))


def _check_sample_time(where: str, t, valid, rows, ts: float, resampled: bool) -> None:
    idx = np.flatnonzero(valid)
    tol = _time_tolerance(t, ts)
    hint = "" if resampled else ', or set [data] resample = "zoh"'
    for seg in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
        if seg.size < 2:
            continue
        dt = np.diff(t[seg])
        off = np.flatnonzero(np.abs(dt - dt[0]) > tol)
        if off.size:
            k = seg[off[0]]
            raise ScenarioError(
                f"{where}: sample time not constant: step {dt[off[0]]:g} at rows"
                f" {rows[k]}-{rows[k + 1]}, {dt[0]:g} before; resample the record to a constant step{hint}"
            )
        if abs(dt[0] - ts) > tol:
            raise ScenarioError(
                f"{where}: sample time {dt[0]:g} (rows {rows[seg[0]]}-{rows[seg[-1]]})"
                f" does not match the model's sample_time = {ts:g}; resample the data or fix [model]"
            )


def resample_zoh(
    data: np.ndarray, rows: np.ndarray, t: np.ndarray, ts: float, *, max_gap: int, where: str = "time"
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """Put irregular records on the grid ``t[0] + k * ts`` by zero-order hold.

    Each grid time takes the last record at or before it; a record up to half a sample late
    still counts for its grid time, since historians stamp scans with jitter.  Grid times with no
    record within half a sample are *filled* (the previous record held); rows whose grid time a
    later row also claims are superseded.

    Parameters
    ----------
    data : (rows, columns) ndarray
    rows : (rows,) ndarray of int
        Spreadsheet rows; the result's row numbers are those of the record each sample holds.
    t : (rows,) ndarray
        Time of each row in the model's unit; rows without a time are dropped.
    max_gap : int
        Longest step between consecutive records, in samples, that may be held over.

    Returns
    -------
    data, rows, t, warnings

    Raises
    ------
    ScenarioError
        Time going backwards, or a step longer than ``max_gap`` samples (naming the rows).
    """
    warnings = []
    keep = np.isfinite(t)
    if not keep.all():
        warnings.append(f"{where}: no time in {format_rows(rows[~keep])}; those rows are not used")
        data, rows, t = data[keep], rows[keep], t[keep]
    if t.size < 2:
        raise ScenarioError(f"{where}: fewer than 2 rows with a time; nothing to resample")
    dt = np.diff(t)
    back = np.flatnonzero(dt < 0)
    if back.size:
        k = int(back[0])
        raise ScenarioError(
            f"{where}: time goes backwards at rows {rows[k]}-{rows[k + 1]}; sort the export by time"
        )
    tol = _time_tolerance(t, ts)
    long = np.flatnonzero(dt > max_gap * ts + tol)
    if long.size:
        k = int(long[0])
        more = f" (and {long.size - 1} more)" if long.size > 1 else ""
        raise ScenarioError(
            f"{where}: gap of {dt[k]:g} (= {dt[k] / ts:.4g} samples) between rows {rows[k]}-{rows[k + 1]}"
            f"{more} is longer than [data] max_gap = {max_gap} samples; export the stretches apart,"
            " or raise max_gap if holding the values over the gap is right"
        )
    n = int(np.floor((t[-1] - t[0]) / ts + 0.5)) + 1
    grid = t[0] + ts * np.arange(n)
    src = np.searchsorted(t, grid + 0.5 * ts - tol, side="right") - 1
    near = np.abs(t[src] - grid) < 0.5 * ts - tol
    filled = int(np.count_nonzero(~near))
    superseded = np.setdiff1d(np.arange(t.size), src)
    if filled:
        held = rows[src[~near]]
        warnings.append(
            f"{where}: resampled to sample_time = {ts:g} by zero-order hold: {filled} of {n} samples"
            f" filled by holding {format_rows(np.unique(held))}"
        )
    if superseded.size:
        warnings.append(
            f"{where}: {superseded.size} rows share a sample with a later row and are not used"
            f" ({format_rows(rows[superseded])})"
        )
    return data[src], rows[src], grid, warnings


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
