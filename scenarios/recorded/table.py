"""Reading a recorded table (CSV with a header, or Parquet) into named float columns.

Rows are numbered as a spreadsheet shows them: the header is row 1, the first
data row is row 2 (Parquet files, which have no header row, count data rows from 1).
Every problem is one :class:`ScenarioError` line naming the column and the rows.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ScenarioError
from ..toml_io import read_bytes

__all__ = ["Table", "format_rows", "read_table"]

_MISSING = {"", "nan", "na", "n/a", "null", "none"}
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
                f"{path}: column {name!r}: non-numeric value {cells[bad[0]].strip()!r}"
                f" in {format_rows(nums[bad])}"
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
                f"{path}: column {name!r}: value {col[bad[0]]:g} in {format_rows(tab.row_numbers[bad])}"
                " is infinite"
                f" or beyond ±{_MAX_ABS:g}; fix the export"
            )
    return tab
