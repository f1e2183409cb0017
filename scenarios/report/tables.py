"""Tables of a run's signatures and verdicts: wide or long text, Markdown, CSV and JSON.

The *wide* table (``text``) has a column per channel and suits the paper's 2x2 column; past
:data:`WIDE_MAX` channels it would run thousands of characters wide, so ``text`` then falls
back to the *long* table: a row per channel, kept under :data:`LINE_WIDTH` characters whatever
the plant's size by shortening the tag names (the channel name, always shown, is the key).
Markdown and CSV are long too and never shorten anything; JSON is the run's document.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

__all__ = [
    "FORMATS",
    "LINE_WIDTH",
    "WIDE_MAX",
    "Column",
    "channel_rows",
    "csv_table",
    "format_long",
    "format_table",
    "json_text",
    "long_text",
    "markdown_table",
    "render",
    "shorten",
]

FORMATS = ("text", "long", "markdown", "csv", "json")
WIDE_MAX = 4  # channels that fit side by side in the wide table
LINE_WIDTH = 119  # longest line of a long table (under 120)

_ROWS = (
    ("eta", "η", "{:.4f}"),
    ("sigma", "σ", "{:d}"),
    ("alpha", "α", "{:+.4f}"),
    ("beta", "β", "{:+.4f}"),
    ("I_eta", "I^η", "{:+.0%}"),
    ("I_alpha", "I^α", "{:+.0%}"),
    ("I_beta", "I^β", "{:+.0%}"),
    ("mismatch", "mismatch", "{}"),
    ("delay", "delay", "{}"),
    ("time_constant", "time const.", "{}"),
    ("gain", "gain", "{}"),
    ("status", "status", "{}"),
)


def _cell(fmt: str, v) -> str:
    if v is None:  # no baseline to measure a level against, or a channel the model lacks
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    try:
        return fmt.format(v)
    except (ValueError, TypeError):
        return str(v)


def format_table(doc: dict[str, Any], paper: dict[str, Any] | None = None, title: str | None = None) -> str:
    """The wide ``mpm run`` table: one row per index or verdict, one column per channel.

    With ``paper`` (a table of ``tables.json``), the paper's η, σ, α, β are shown beside ours.
    """
    chans = doc["channels"]
    names = list(chans)
    head = [title or _title(doc)]
    labels = [f"{n} {chans[n]['input']}→{chans[n]['output']}" for n in names]
    cells = {key: [_cell(fmt, chans[n].get(key)) for n in names] for key, _, fmt in _ROWS}
    w = max(14, *(len(s) for s in labels), *(len(c) for row in cells.values() for c in row)) + 2
    lines = [" " * 13 + "".join(s.rjust(w) for s in labels)]
    for key, label, _ in _ROWS:
        lines.append(label.ljust(13) + "".join(c.rjust(w) for c in cells[key]))
        if paper is not None and key in ("eta", "sigma", "alpha", "beta"):
            vals = paper[key]
            pf = "{:d}" if key == "sigma" else ("{:.4f}" if key == "eta" else "{:+.4f}")
            lines.append(
                "  paper".ljust(13) + "".join(_cell(pf, vals[c]).rjust(w) for c in range(len(names)))
            )
    return "\n".join(head + lines)


def _title(doc: Mapping[str, Any]) -> str:
    return f"{doc['scenario']}  (method {doc['method']}, seed {doc['seed']}, lags {doc['lags']})"


# ---------------------------------------------------------------------------- long tables
@dataclass(frozen=True)
class Column:
    """A column of a long table.

    ``key`` is the CSV header and the row dict's key; ``label`` the text and Markdown header;
    ``text`` formats a value for text and Markdown (CSV and JSON keep the raw value); text
    cells are shortened to ``cap`` characters (``squeeze`` columns give way to fit the line).
    """

    key: str
    label: str
    text: Callable[[Any], str] = str
    right: bool = False
    cap: int | None = None
    squeeze: bool = False


def _number(fmt: str) -> Callable[[Any], str]:
    # the long tables show a value as the wide table's cells do
    return partial(_cell, fmt)


def _compact(fmt: str, cap: int, scale: float = 1.0, suffix: str = "") -> Callable[[Any], str]:
    # a value too large for its column is shown with one significant digit, never cut
    full = _number(fmt)

    def show(v: Any) -> str:
        s = full(v)
        if len(s) > cap and isinstance(v, (int, float)) and not isinstance(v, bool):
            s = f"{v * scale:+.0e}{suffix}".replace("e+0", "e").replace("e-0", "e-")
        return s

    return show


def _verdict(v: Any) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    return str(v)


CHANNEL_COLUMNS = (
    Column("channel", "channel"),
    Column("tags", "input→output", squeeze=True),
    Column("eta", "η", _compact("{:.4f}", 7), right=True, cap=7),
    Column("sigma", "σ", _compact("{:d}", 5), right=True, cap=5),
    Column("alpha", "α", _compact("{:+.4f}", 7), right=True, cap=7),
    Column("beta", "β", _compact("{:+.4f}", 7), right=True, cap=7),
    Column("I_eta", "I^η", _compact("{:+.0%}", 6, 100, "%"), right=True, cap=6),
    Column("I_alpha", "I^α", _compact("{:+.0%}", 6, 100, "%"), right=True, cap=6),
    Column("I_beta", "I^β", _compact("{:+.0%}", 6, 100, "%"), right=True, cap=6),
    Column("mismatch", "mismatch", _verdict),
    Column("delay", "delay", _verdict),
    Column("time_constant", "time const.", _verdict),
    Column("gain", "gain", _verdict),
)
# CSV and Markdown: the tags in two columns of their own, never shortened
_TABLE_KEYS = ("channel", "input", "output", *(c.key for c in CHANNEL_COLUMNS[2:]))


def shorten(text: str, width: int) -> str:
    """``text`` cut to ``width`` characters with "…" in the middle (tags differ at both ends)."""
    if len(text) <= width:
        return text
    if width <= 1:
        return "…"[:width]
    head = width // 2
    tail = width - 1 - head
    return text[:head] + "…" + (text[len(text) - tail :] if tail else "")


def _tags(inp: str, out: str, width: int) -> str:
    full = f"{inp}→{out}"
    if len(full) <= width:
        return full
    # share the room between the two tags, the shorter keeping what it does not need
    room = max(width - 1, 0)
    a = min(len(inp), max(room // 2, room - len(out)))
    return shorten(inp, a) + "→" + shorten(out, room - a)


def channel_rows(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A row per channel of a run document: ``channel``, ``input``, ``output`` and its results."""
    rows = []
    for name, c in doc["channels"].items():
        row = {"channel": name, **c}
        rows.append(row)
    return rows


def long_text(
    rows: Sequence[Mapping[str, Any]],
    columns: Sequence[Column],
    title: str | None = None,
    width: int = LINE_WIDTH,
    tags: Callable[[Mapping[str, Any], int], str] | None = None,
) -> str:
    """A long text table, every line at most ``width`` characters.

    Columns marked ``squeeze`` share what the others leave (``tags(row, room)`` fills a
    squeezed column named ``tags``); the gaps close from two spaces to one if that is needed.
    """
    cells = []
    for r in rows:
        line = []
        for c in columns:
            s = "" if c.squeeze else c.text(r.get(c.key))
            if c.cap is not None and len(s) > c.cap:
                s = shorten(s, c.cap)
            line.append(s)
        cells.append(line)
    fixed = [max([len(c.label), *(len(line[k]) for line in cells)]) for k, c in enumerate(columns)]
    squeezed = [k for k, c in enumerate(columns) if c.squeeze]
    for k in squeezed:
        full = [_squeezed(columns[k], r, tags, 10**6) for r in rows]
        fixed[k] = max([len(columns[k].label), *(len(s) for s in full)])
    for gap in (2, 1):
        other = sum(w for k, w in enumerate(fixed) if k not in squeezed) + gap * (len(columns) - 1)
        room = width - other
        if not squeezed or room >= 9 * len(squeezed) or gap == 1:
            break
    for k in squeezed:
        fixed[k] = max(1, min(fixed[k], room // len(squeezed)))
        for line, r in zip(cells, rows, strict=True):
            line[k] = _squeezed(columns[k], r, tags, fixed[k])
    sep = " " * gap

    def fmt(line: Sequence[str]) -> str:
        out = []
        for k, c in enumerate(columns):
            s = shorten(line[k], fixed[k])
            out.append(s.rjust(fixed[k]) if c.right else s.ljust(fixed[k]))
        return sep.join(out).rstrip()

    head = [] if title is None else [shorten(title, width)]
    header = fmt([c.label for c in columns])
    return "\n".join([*head, header, *(fmt(line) for line in cells)])


def _squeezed(col: Column, row: Mapping[str, Any], tags, room: int) -> str:
    if col.key == "tags" and tags is not None:
        return tags(row, room)
    return shorten(col.text(row.get(col.key)), room)


def _row_tags(row: Mapping[str, Any], room: int) -> str:
    return _tags(str(row.get("input", "")), str(row.get("output", "")), room)


def format_long(doc: Mapping[str, Any], title: str | None = None, width: int = LINE_WIDTH) -> str:
    """The long ``mpm run`` table: a row per channel, lines at most ``width`` characters."""
    return long_text(channel_rows(doc), CHANNEL_COLUMNS, title or _title(doc), width, _row_tags)


def markdown_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[Column]) -> str:
    """A Markdown pipe table, a row per entry of ``rows``; nothing shortened, pipes escaped."""

    def cell(s: str) -> str:
        return s.replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")

    lines = [
        "| " + " | ".join(cell(c.label) for c in columns) + " |",
        "|" + "|".join("---:" if c.right else "---" for c in columns) + "|",
    ]
    for r in rows:
        lines.append("| " + " | ".join(cell(c.text(r.get(c.key))) for c in columns) + " |")
    return "\n".join(lines)


def csv_table(rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> str:
    """CSV with a header of ``keys`` and a row per entry of ``rows`` (raw values, full precision)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(keys)
    for r in rows:
        w.writerow(["" if r.get(k) is None else _csv_value(r.get(k)) for k in keys])
    return buf.getvalue()


def _csv_value(v: Any) -> Any:
    return ("true" if v else "false") if isinstance(v, bool) else v


def json_text(doc: Mapping[str, Any]) -> str:
    """``doc`` as the indented JSON that ``--json`` files hold (NaN refused, versions stamped)."""
    from .files import stamped

    return json.dumps(stamped(dict(doc)), indent=2, allow_nan=False) + "\n"


def _markdown_columns() -> tuple[Column, ...]:
    return (
        Column("channel", "channel"),
        Column("input", "input"),
        Column("output", "output"),
        *(Column(c.key, c.label, _number_or_verdict(c), c.right) for c in CHANNEL_COLUMNS[2:]),
    )


def _number_or_verdict(c: Column) -> Callable[[Any], str]:
    fmt = {k: f for k, _, f in _ROWS}[c.key]
    return _number(fmt)


def render(doc: Mapping[str, Any], fmt: str = "text", title: str | None = None) -> str:
    """A run document (``mpm run`` / ``mpm diagnose`` JSON) as ``fmt`` (one of :data:`FORMATS`).

    ``text`` is the wide table up to :data:`WIDE_MAX` channels and the long one beyond.
    The result ends without a newline except for CSV and JSON, which end with one.
    """
    if fmt == "text":
        return (
            format_table(dict(doc), title=title)
            if len(doc["channels"]) <= WIDE_MAX
            else format_long(doc, title)
        )
    if fmt == "long":
        return format_long(doc, title)
    if fmt == "markdown":
        return markdown_table(channel_rows(doc), _markdown_columns())
    if fmt == "csv":
        return csv_table(channel_rows(doc), _TABLE_KEYS)
    if fmt == "json":
        return json_text(doc)
    raise ValueError(f"format {fmt!r}: use one of {', '.join(FORMATS)}")
