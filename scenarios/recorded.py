"""Recorded plant data for ``mpm diagnose``: reading, validation, informative-segment selection.

Rows are numbered as a spreadsheet shows them: the header is row 1, the first
data row is row 2 (Parquet files, which have no header row, count data rows from 1).
Every problem is one :class:`ScenarioError` line naming the column and the rows.

The paper (Section 4) mines routine operation data and uses the stretches
"that have enough changes".  Here a segment is a NaN-free stretch of rows,
trimmed to ``lags`` samples before its first and after its last setpoint
change (and split at quiet stretches longer than ``max_quiet`` when asked);
the segment with the most setpoint changes is the one identified, since the
estimators take one contiguous record.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ScenarioError
from .model_file import ModelFile
from .toml_io import read_bytes

__all__ = ["Table", "Recording", "read_table", "load_recording", "informative_segments"]

_MISSING = {"", "nan", "na", "n/a", "null", "none"}
# Larger magnitudes are export glitches, and squaring them in a regression overflows.
_MAX_ABS = 1e100


def _rows(rows: np.ndarray | list[int], limit: int = 4) -> str:
    """``[5, 6, 7, 12]`` -> ``"rows 5-7, 12"`` (at most ``limit`` ranges, then "and N more")."""
    rows = sorted(int(r) for r in rows)
    ranges: list[list[int]] = []
    for r in rows:
        if ranges and r == ranges[-1][1] + 1:
            ranges[-1][1] = r
        else:
            ranges.append([r, r])
    text = ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in ranges[:limit])
    more = f" and {len(ranges) - limit} more ranges" if len(ranges) > limit else ""
    return f"row{'s' if len(rows) > 1 else ''} {text}{more}"


@dataclass(frozen=True, eq=False)
class Table:
    """A numeric table: ``values`` is ``(rows, columns)``, NaN where a cell was empty or NaN."""

    columns: tuple[str, ...]
    values: np.ndarray
    row_numbers: np.ndarray
    source: str

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.columns.index(name)]


def _to_float(cell: str) -> float:
    s = cell.strip()
    if s.lower() in _MISSING:
        return np.nan
    return float(s)


def _read_csv(path: Path) -> Table:
    raw = read_bytes(path, "a CSV file")
    if b"\0" in raw:
        raise ScenarioError(f"{path}: binary data (NUL bytes), expected a CSV text file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a UTF-8 text file; export the CSV as UTF-8") from None
    if not text.strip():
        raise ScenarioError(f"{path}: empty file; expected a header row and data rows")
    try:
        lines = list(csv.reader(io.StringIO(text)))
    except csv.Error as exc:
        raise ScenarioError(f"{path}: malformed CSV ({exc})") from None
    header = [c.strip() for c in lines[0]]
    if not all(header):
        raise ScenarioError(f"{path}: row 1: empty column name in the header {header!r}")
    dup = sorted({c for c in header if header.count(c) > 1})
    if dup:
        raise ScenarioError(f"{path}: row 1: column {dup[0]!r} appears more than once in the header")
    body = [(k + 2, row) for k, row in enumerate(lines[1:]) if any(c.strip() for c in row)]
    if not body:
        raise ScenarioError(f"{path}: no data rows after the header")
    for num, row in body:
        if len(row) != len(header):
            raise ScenarioError(
                f"{path}: row {num} has {len(row)} fields, the header has {len(header)};"
                " fix the row or the header"
            )
    cols = list(zip(*(row for _, row in body), strict=True))
    nums = np.array([n for n, _ in body])
    values = np.empty((len(body), len(header)))
    for c, (name, cells) in enumerate(zip(header, cols, strict=True)):
        bad = []
        for k, cell in enumerate(cells):
            try:
                values[k, c] = _to_float(cell)
            except ValueError:
                bad.append(k)
        if bad:
            raise ScenarioError(
                f"{path}: column {name!r}: non-numeric value {cells[bad[0]].strip()!r} in {_rows(nums[bad])}"
            )
    return Table(tuple(header), values, nums, str(path))


def _read_parquet(path: Path) -> Table:
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise ScenarioError(
            f"{path}: reading Parquet needs pyarrow, which is not installed; "
            "pip install pyarrow, or export the data as CSV"
        ) from None
    try:  # pragma: no cover - pyarrow is not a dependency
        tab = pq.read_table(path)
        names = tuple(tab.column_names)
        vals = np.column_stack(
            [np.asarray(tab.column(n).to_numpy(zero_copy_only=False), dtype=float) for n in names]
        )
    except (OSError, ValueError, TypeError) as exc:  # pragma: no cover
        raise ScenarioError(f"{path}: cannot read as Parquet ({str(exc).splitlines()[0]})") from None
    return Table(names, vals, np.arange(1, vals.shape[0] + 1), str(path))  # pragma: no cover


def read_table(path: str | Path) -> Table:
    """Read a CSV (header row, comma separated) or Parquet file into a numeric :class:`Table`.

    Empty cells and ``nan``/``NA``/``null`` become NaN (gaps); any other text is an error.
    """
    path = Path(path)
    if path.suffix.lower() in (".parquet", ".pq"):
        tab = _read_parquet(path)
    else:
        tab = _read_csv(path)
    for c, name in enumerate(tab.columns):
        col = tab.values[:, c]
        bad = np.flatnonzero(np.isinf(col) | (np.abs(np.nan_to_num(col)) > _MAX_ABS))
        if bad.size:
            raise ScenarioError(
                f"{path}: column {name!r}: value {col[bad[0]]:g} in {_rows(tab.row_numbers[bad])} is infinite"
                f" or beyond ±{_MAX_ABS:g}; fix the export"
            )
    return tab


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


def _changes(x: np.ndarray) -> np.ndarray:
    """Per-sample flag (length ``len(x) - 1``) of a setpoint change, as identify counts them."""
    scale = np.maximum(np.max(np.abs(x), axis=0), 1e-300)
    return np.abs(np.diff(x, axis=0)) > 1e-9 * scale


def informative_segments(
    r: np.ndarray, valid: np.ndarray, *, lags: int, max_quiet: int = 0
) -> list[tuple[int, int, np.ndarray]]:
    """Candidate segments ``(start, stop, changes per setpoint)`` (0-based, ``stop`` exclusive).

    Parameters
    ----------
    r : (samples, setpoints) ndarray
    valid : (samples,) ndarray of bool
        Rows without gaps.
    lags : int
        Margin kept before the first and after the last change of each segment.
    max_quiet : int
        Split where no setpoint moves for more than this many samples (0: never).
    """
    out = []
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        return out
    breaks = np.flatnonzero(np.diff(idx) > 1)
    for run in np.split(idx, breaks + 1):
        a, b = int(run[0]), int(run[-1]) + 1
        ch = np.flatnonzero(np.any(_changes(r[a:b]), axis=1)) + a + 1  # sample where the new value starts
        if ch.size == 0:
            out.append((a, b, np.zeros(r.shape[1], dtype=int)))
            continue
        groups = [ch]
        if max_quiet > 0:
            groups = np.split(ch, np.flatnonzero(np.diff(ch) > max_quiet) + 1)
        for g in groups:
            s, e = max(a, int(g[0]) - lags), min(b, int(g[-1]) + lags)
            out.append((s, e, np.sum(_changes(r[s:e]), axis=0)))
    return out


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
    src, cols, warn = tab.source, mf.columns, []
    missing = [c for c in cols.all if c not in tab.columns]
    if missing:
        raise ScenarioError(
            f"{src}: missing column{'s' if len(missing) > 1 else ''} {', '.join(map(repr, missing))};"
            f" the file has {', '.join(tab.columns)} (map them in the model file's [columns] table)"
        )
    time_col = cols.time if cols.time in tab.columns else None
    if cols.time is not None and time_col is None:
        warn.append(f"{src}: no time column {cols.time!r}; sample time not checked")
    used = [*cols.all, *([time_col] if time_col else [])]
    data = np.column_stack([tab.column(c) for c in used])
    nan = np.isnan(data)
    rows = tab.row_numbers
    if nan.any():
        c = int(np.flatnonzero(nan.any(axis=0))[0])
        where = f"column {used[c]!r}: NaN or empty in {_rows(rows[nan[:, c]])}"
        if mf.nan_policy == "refuse":
            raise ScenarioError(
                f'{src}: {where}; fill the gaps, or set [data] nan = "split" in the model file'
            )
        bad = nan.any(axis=1)
        warn.append(f"{src}: {where}; {_rows(rows[bad])} skipped, the record is split at the gaps")
    valid = ~nan.any(axis=1)
    ts = mf.model.sample_time
    if time_col is not None:
        t = data[:, -1]
        for seg in np.split(np.flatnonzero(valid), np.flatnonzero(np.diff(np.flatnonzero(valid)) > 1) + 1):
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
    sig = data[:, : len(cols.all)]
    for c, name in enumerate(cols.all):
        x = sig[valid, c]
        if x.size and np.ptp(x) == 0:
            raise ScenarioError(
                f"{src}: column {name!r} is constant ({x[0]:g}) over {_rows(rows[valid])}; a constant signal"
                " carries no information (check the column map or pick an active period)"
            )
    nr = len(cols.setpoints)
    segs = informative_segments(sig[:, :nr], valid, lags=lags, max_quiet=mf.max_quiet)
    need_n, need_c = 2 * lags + 2, mf.min_setpoint_changes
    ok = [s for s in segs if s[1] - s[0] >= need_n and np.all(s[2] >= need_c)]
    if not ok:
        if not segs:
            c = int(np.argmax(nan.sum(axis=0)))
            raise ScenarioError(f"{src}: every row has a gap (column {used[c]!r} is NaN or empty throughout)")
        longest = max(segs, key=lambda s: s[1] - s[0])
        s, e, c = longest
        span = f"rows {rows[s]}-{rows[e - 1]}"
        if e - s < need_n:
            raise ScenarioError(
                f"{src}: too few samples: the longest informative segment ({span}) has {e - s},"
                f" lags = {lags} needs at least {need_n}; give a longer record or fewer lags"
            )
        j = int(np.argmin(c))
        raise ScenarioError(
            f"{src}: insufficient excitation: column {cols.setpoints[j]!r} changes {int(c[j])} times"
            f" in {span}; at least {need_c} needed (a record with more setpoint moves,"
            " or lower [data] min_setpoint_changes)"
        )
    best = max(ok, key=lambda s: (int(np.sum(s[2])), s[1] - s[0]))
    s, e, _ = best
    dropped = np.ones(len(rows), dtype=bool)
    dropped[s:e] = False
    dropped &= valid
    if dropped.any():
        warn.append(f"{src}: using rows {rows[s]}-{rows[e - 1]}; {_rows(rows[dropped])} not used")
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
