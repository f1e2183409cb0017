"""Reading a recorded table (CSV with a header, Parquet, or a pandas DataFrame) into named float columns.

Rows are numbered as a spreadsheet shows them: the header is row 1, the first
data row is row 2 (Parquet files and DataFrames, which have no header row, count
data rows from 1).  Every problem is one :class:`ScenarioError` line naming the
column and the rows.

Only the columns asked for are parsed, so a text tag or a timestamp column that the
model file never names cannot stop the load, and memory grows with the columns used,
not with the file: a CSV is streamed row by row into one growing float array per
used column.
"""

from __future__ import annotations

import csv
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError, reading

__all__ = ["DEFAULT_STATUS_STRINGS", "Table", "TableFormat", "format_rows", "read_table"]

_MISSING = frozenset({"", "nan", "na", "n/a", "null", "none"})
# Status words historians write into a value cell when there is no valid value (OSIsoft PI system
# digital states and the like); compared case-insensitively after stripping blanks.
DEFAULT_STATUS_STRINGS: tuple[str, ...] = (
    "Bad Input",
    "Bad",
    "Bad Data",
    "Bad Quality",
    "I/O Timeout",
    "Comm Fail",
    "Shutdown",
    "No Data",
    "No Sample",
    "Calc Failed",
    "Calc Off",
    "Scan Off",
    "Scan Timeout",
    "Intf Shut",
    "Pt Created",
    "Configure",
    "Not Connected",
    "Out of Service",
    "Over Range",
    "Under Range",
    "Invalid Data",
    "Error",
)
# Larger magnitudes are export glitches, and squaring them in a regression overflows.
_MAX_ABS = 1e100


def format_rows(rows: np.ndarray | list[int], limit: int = 4) -> str:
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


@dataclass(frozen=True)
class TableFormat:
    """How the cells of a table are written.

    Attributes
    ----------
    delimiter : str
        The CSV field separator, one character (``","``; ``";"`` where the decimal mark is a comma).
    decimal : str
        ``"."`` or ``","``.  With ``","`` a cell such as ``1.5`` is refused, since a point is then
        a thousands separator and reading it as a decimal point would silently scale the value.
    missing : tuple of str
        Cell texts read as a gap (NaN), compared case-insensitively: empty cells, ``nan``, ``NA``,
        ``null`` and :data:`DEFAULT_STATUS_STRINGS` always are; these are added.
    """

    delimiter: str = ","
    decimal: str = "."
    missing: tuple[str, ...] = ()
    _missing_set: frozenset[str] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.delimiter, str) or len(self.delimiter) != 1 or self.delimiter in '\r\n"':
            raise ScenarioError(
                f"[data] delimiter = {self.delimiter!r}; give one character such as ',' or ';'"
            )
        if self.decimal not in (".", ","):
            raise ScenarioError(f"[data] decimal = {self.decimal!r}; use '.' or ','")
        if self.decimal == self.delimiter:
            raise ScenarioError(
                f"[data] decimal = {self.decimal!r} is also the delimiter;"
                " use delimiter = ';' with a decimal comma"
            )
        if not all(isinstance(s, str) for s in self.missing):
            raise ScenarioError(f"[data] missing: expected a list of strings, got {list(self.missing)!r}")
        words = {s.strip().lower() for s in (*DEFAULT_STATUS_STRINGS, *self.missing)}
        object.__setattr__(self, "_missing_set", _MISSING | words)

    def parse(self, cell: str) -> float:
        """A cell's value: NaN for a gap; ValueError for anything but a plain decimal number.

        Python's ``float`` also accepts ``1_0`` and digits of other scripts (Arabic-Indic, full-width);
        an export never means those as numbers, so only ASCII without underscores goes to ``float``.
        """
        s = cell.strip()
        if s.lower() in self._missing_set:
            return np.nan
        if not s.isascii() or "_" in s:
            raise ValueError(s)
        if self.decimal == ",":
            if "." in s:
                raise ValueError(s)
            s = s.replace(",", ".")
        return float(s)


@dataclass(frozen=True, eq=False)
class Table:
    """A numeric table.

    Attributes
    ----------
    columns : tuple of str
        The columns read (only those asked for).
    values : (rows, columns) ndarray
        NaN where a cell was a gap.
    row_numbers : (rows,) ndarray of int
        The spreadsheet row of each data row.
    source : str
    time : (rows,) ndarray or None
        The time column when one was asked for: its numbers, or for ISO-8601 timestamps the
        seconds since the first timestamp (NaN where empty).
    time_is_timestamp : bool
        True when ``time`` came from timestamps (seconds), False for plain numbers.
    """

    columns: tuple[str, ...]
    values: np.ndarray
    row_numbers: np.ndarray
    source: str
    time: np.ndarray | None = None
    time_is_timestamp: bool = False

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.columns.index(name)]


class _TimeParser:
    """Numbers or ISO-8601 timestamps (decided by the first non-empty cell); seconds for timestamps."""

    def __init__(self, fmt: TableFormat):
        self.fmt = fmt
        self.kind: str | None = None  # "number" | "timestamp"
        self.aware: bool | None = None
        self.t0: datetime | None = None

    def __call__(self, cell: str) -> float:
        s = cell.strip()
        if not s or s.lower() in self.fmt._missing_set:
            return np.nan
        if self.kind is None:
            try:
                v = self.fmt.parse(s)
                self.kind = "number"
                return v
            except ValueError:
                self.kind = "timestamp"
        if self.kind == "number":
            return self.fmt.parse(s)
        try:
            ts = datetime.fromisoformat(s)
        except ValueError:
            raise ValueError(s) from None
        aware = ts.utcoffset() is not None
        if self.t0 is None:
            self.t0, self.aware = ts, aware
        elif aware != self.aware:
            raise _MixedZones(s)
        return (ts - self.t0).total_seconds()


class _MixedZones(ValueError):
    pass


def _check_header(path, header: list[str]) -> list[str]:
    header = [c.strip() for c in header]
    if not all(header):
        raise ScenarioError(f"{path}: row 1: empty column name in the header {header!r}")
    seen: set[str] = set()
    for c in header:
        if c in seen:
            raise ScenarioError(f"{path}: row 1: column {c!r} appears more than once in the header")
        seen.add(c)
    return header


def _lines(path: Path):
    """The file's text lines, decoded lazily; a ScenarioError for binary or non-UTF-8 data."""
    with reading(path, "a CSV file"):
        return open(path, encoding="utf-8-sig", newline="")  # closed by the caller's with


def _bad_cell(path, name: str, cell: str, rows: list[int]) -> ScenarioError:
    return ScenarioError(
        f"{path}: column {name!r}: non-numeric value {cell.strip()!r} in {format_rows(rows)}"
    )


def _read_csv(path: Path, columns: Sequence[str] | None, time: str | None, fmt: TableFormat) -> Table:
    with _lines(path) as fh:
        if b"\0" in fh.buffer.read(65536):
            raise ScenarioError(f"{path}: binary data (NUL bytes), expected a CSV text file")
        fh.seek(0)
        try:
            head = fh.read(65536)
        except UnicodeDecodeError:
            raise ScenarioError(f"{path}: not a UTF-8 text file; export the CSV as UTF-8") from None
        if not head.strip():
            raise ScenarioError(f"{path}: empty file; expected a header row and data rows")
        fh.seek(0)
        reader = csv.reader(fh, delimiter=fmt.delimiter)
        try:
            return _stream(path, reader, columns, time, fmt)
        except UnicodeDecodeError:
            raise ScenarioError(f"{path}: not a UTF-8 text file; export the CSV as UTF-8") from None
        except csv.Error as exc:
            if "NUL" in str(exc):
                raise ScenarioError(f"{path}: binary data (NUL bytes), expected a CSV text file") from None
            raise ScenarioError(f"{path}: line {reader.line_num}: malformed CSV ({exc})") from None


def _stream(path, reader, columns, time, fmt: TableFormat) -> Table:
    header = _check_header(path, next(reader))
    names = list(header) if columns is None else list(columns)
    missing = [c for c in names if c not in header]
    if missing:
        raise _missing_columns(path, missing, header)
    idx = [header.index(c) for c in names]
    t_idx = header.index(time) if time in header else None
    tparse = _TimeParser(fmt)
    cols = [array("d") for _ in names]
    tcol = array("d")
    rownums = array("q")
    bad: dict[int, tuple[str, list[int]]] = {}  # column -> (first bad text, rows)
    width = len(header)
    pending_blank: list[int] = []  # blank lines: gaps unless they only trail the data
    parse = fmt.parse
    nan = np.nan
    for row in reader:
        num = reader.line_num
        if not row:
            pending_blank.append(num)
            continue
        for b in pending_blank:
            _append_gap(cols, tcol, t_idx, rownums, b)
        pending_blank.clear()
        if len(row) != width:
            if not any(c.strip() for c in row):
                _append_gap(cols, tcol, t_idx, rownums, num)
                continue
            raise ScenarioError(
                f"{path}: row {num} has {len(row)} fields, the header has {width}; fix the row or the header"
            )
        rownums.append(num)
        for k, c in enumerate(idx):
            cell = row[c]
            try:
                cols[k].append(parse(cell))
            except ValueError:
                cols[k].append(nan)
                bad.setdefault(k, (cell, []))[1].append(num)
        if t_idx is not None:
            try:
                tcol.append(tparse(row[t_idx]))
            except _MixedZones:
                raise ScenarioError(
                    f"{path}: column {time!r}: row {num}: timestamp {row[t_idx].strip()!r} mixes"
                    " timestamps with and without a time zone; export every timestamp with its offset"
                ) from None
            except ValueError:
                tcol.append(nan)
                bad.setdefault(-1, (row[t_idx], []))[1].append(num)
    if not rownums:
        raise ScenarioError(f"{path}: no data rows after the header")
    if bad:
        k = min(bad, key=lambda j: bad[j][1][0])
        text, rows = bad[k]
        name = time if k == -1 else names[k]
        if k == -1 and tparse.kind == "timestamp":
            raise ScenarioError(
                f"{path}: column {name!r}: {text.strip()!r} in {format_rows(rows)} is not an ISO-8601"
                " timestamp (e.g. 2024-05-01T08:00:00+02:00) like the first row's"
            )
        raise _bad_cell(path, name, text, rows)
    values = np.empty((len(rownums), len(names)))
    for k, a in enumerate(cols):
        values[:, k] = np.frombuffer(a, dtype=float)
        cols[k] = array("d")  # release as we go: peak memory ~ one copy of the used columns
    return Table(
        tuple(names),
        values,
        np.frombuffer(rownums, dtype=np.int64).copy(),
        str(path),
        np.frombuffer(tcol, dtype=float).copy() if t_idx is not None else None,
        tparse.kind == "timestamp",
    )


def _append_gap(cols, tcol, t_idx, rownums, num: int) -> None:
    rownums.append(num)
    for a in cols:
        a.append(np.nan)
    if t_idx is not None:
        tcol.append(np.nan)


def _missing_columns(src, missing: list[str], have: Sequence[str]) -> ScenarioError:
    return ScenarioError(
        f"{src}: missing column{'s' if len(missing) > 1 else ''} {', '.join(map(repr, missing))};"
        f" the file has {', '.join(have)} (map them in the model file's [columns] table)"
    )


def _cells_to_floats(src, name: str, cells: list[Any], fmt: TableFormat, first_row: int) -> np.ndarray:
    """A column of Python objects (text, numbers, None) from Parquet or a DataFrame, as floats."""
    out = np.empty(len(cells))
    bad: list[int] = []
    for k, c in enumerate(cells):
        if c is None:
            out[k] = np.nan
        elif isinstance(c, bool):
            bad.append(k)
        elif isinstance(c, int | float | np.integer | np.floating):
            out[k] = float(c)
        else:
            try:
                out[k] = fmt.parse(str(c))
            except ValueError:
                bad.append(k)
    if bad:
        raise _bad_cell(src, name, str(cells[bad[0]]), [first_row + k for k in bad])
    return out


def _column_values(src, name: str, col: Any, fmt: TableFormat, first_row: int) -> np.ndarray:
    """A numeric column as floats fast; any other as cells through :meth:`TableFormat.parse`."""
    arr = np.asarray(col)
    if arr.dtype.kind in "iuf":
        return arr.astype(float)
    return _cells_to_floats(src, name, list(arr.tolist()), fmt, first_row)


def _time_values(src, name: str, col: Any, fmt: TableFormat, first_row: int) -> tuple[np.ndarray, bool]:
    """A time column: numbers as they are; datetimes or ISO text as seconds since the first."""
    arr = np.asarray(col)
    if arr.dtype.kind in "iuf":
        return arr.astype(float), False
    if arr.dtype.kind == "M":
        ns = arr.astype("datetime64[ns]").astype(np.int64).astype(float)
        ns[np.isnat(arr)] = np.nan
        return (ns - ns[np.isfinite(ns)][0]) / 1e9 if np.isfinite(ns).any() else ns, True
    cells = list(arr.tolist())
    if cells and isinstance(next((c for c in cells if c is not None), None), datetime):
        t0 = next(c for c in cells if c is not None)
        return np.array([np.nan if c is None else (c - t0).total_seconds() for c in cells]), True
    tp = _TimeParser(fmt)
    out = np.empty(len(cells))
    for k, c in enumerate(cells):
        try:
            out[k] = np.nan if c is None else tp(str(c))
        except ValueError:
            raise _bad_cell(src, name, str(c), [first_row + k]) from None
    return out, tp.kind == "timestamp"


def _read_parquet(path: Path, columns, time, fmt: TableFormat) -> Table:
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise ScenarioError(
            f"{path}: reading Parquet needs pyarrow, which is not installed; "
            "pip install 'mpm-testbed[parquet]', or export the data as CSV"
        ) from None
    try:
        schema = pq.read_schema(path)
    except (OSError, ValueError, TypeError) as exc:
        raise ScenarioError(f"{path}: cannot read as Parquet ({str(exc).splitlines()[0]})") from None
    have = list(schema.names)
    names = have if columns is None else list(columns)
    missing = [c for c in names if c not in have]
    if missing:
        raise _missing_columns(path, missing, have)
    time = time if time in have else None
    try:
        tab = pq.read_table(path, columns=[*names, *([time] if time and time not in names else [])])
    except (OSError, ValueError, TypeError) as exc:
        raise ScenarioError(f"{path}: cannot read as Parquet ({str(exc).splitlines()[0]})") from None

    import pyarrow as pa

    def col(n):
        c = tab.column(n)
        if pa.types.is_integer(c.type) or pa.types.is_floating(c.type):
            return c.cast(pa.float64()).to_numpy(zero_copy_only=False)  # nulls -> NaN
        if pa.types.is_timestamp(c.type) or pa.types.is_date(c.type):
            return c.to_numpy(zero_copy_only=False).astype("datetime64[ns]")
        return np.array(c.to_pylist(), dtype=object)

    return _from_columns(str(path), names, col, tab.num_rows, time, fmt)


def _from_columns(src: str, names, get, n: int, time, fmt: TableFormat) -> Table:
    values = np.empty((n, len(names)))
    for k, name in enumerate(names):
        values[:, k] = _column_values(src, name, get(name), fmt, 1)
    t, is_ts = (None, False) if not time else _time_values(src, time, get(time), fmt, 1)
    if n == 0:
        raise ScenarioError(f"{src}: no data rows")
    return Table(tuple(names), values, np.arange(1, n + 1), src, t, is_ts)


def _is_dataframe(obj: Any) -> bool:
    return type(obj).__module__.split(".")[0] == "pandas" and hasattr(obj, "columns")


def _read_dataframe(df: Any, columns, time, fmt: TableFormat) -> Table:
    src = "<DataFrame>"
    have = [str(c) for c in df.columns]
    index_name = getattr(df.index, "name", None)
    names = have if columns is None else list(columns)
    missing = [c for c in names if c not in have]
    if time not in have and time != index_name:
        time = None
    if missing:
        raise _missing_columns(src, missing, have)

    def get(n):
        if n not in have:  # the time column as the index
            return df.index.to_numpy()
        c = df[df.columns[have.index(n)]]
        if c.dtype.kind == "f" or c.dtype.kind in "iu":
            return c.to_numpy(dtype=float)
        if c.dtype.kind == "M" or str(c.dtype).startswith("datetime64"):
            return c.to_numpy()
        return np.array([None if _isna(v) else v for v in c.tolist()], dtype=object)

    return _from_columns(src, names, get, len(df), time, fmt)


def _isna(v) -> bool:
    return v is None or (isinstance(v, float) and v != v)


def read_table(
    source: str | Path | Any,
    columns: Sequence[str] | None = None,
    *,
    time: str | None = None,
    fmt: TableFormat | None = None,
) -> Table:
    """Read a CSV, a Parquet file or a pandas DataFrame into a numeric :class:`Table`.

    Parameters
    ----------
    source : path or pandas.DataFrame
        A ``.parquet``/``.pq`` file (needs pyarrow), any other path is CSV with a header row.
    columns : sequence of str, optional
        The columns to read (default every column); the others are never parsed.
    time : str, optional
        A time column, read apart from ``columns`` into :attr:`Table.time` when the table has it
        (else ``time`` is None): numbers, or ISO-8601 timestamps (with or without time zones,
        not mixed).
    fmt : TableFormat, optional
        Delimiter, decimal mark and the cell texts that mean "no value".

    Empty cells, ``nan``/``NA``/``null``, historian status words (``Bad Input``, ``I/O Timeout``,
    ...) and all-empty rows become NaN (gaps); any other text is an error.
    """
    fmt = TableFormat() if fmt is None else fmt
    if _is_dataframe(source):
        tab = _read_dataframe(source, columns, time, fmt)
    else:
        path = Path(source)
        if path.suffix.lower() in (".parquet", ".pq"):
            tab = _read_parquet(path, columns, time, fmt)
        else:
            tab = _read_csv(path, columns, time, fmt)
    if tab.time is not None and not tab.time_is_timestamp and time is not None:
        _check_finite(tab.source, time, tab.time, tab.row_numbers)
    for c, name in enumerate(tab.columns):
        _check_finite(tab.source, name, tab.values[:, c], tab.row_numbers)
    return tab


def _check_finite(src: str, name: str, col: np.ndarray, rows: np.ndarray) -> None:
    bad = np.flatnonzero(np.isinf(col) | (np.abs(np.nan_to_num(col)) > _MAX_ABS))
    if bad.size:
        raise ScenarioError(
            f"{src}: column {name!r}: value {col[bad[0]]:g} in {format_rows(rows[bad])}"
            f" is infinite or beyond ±{_MAX_ABS:g}; fix the export"
        )
