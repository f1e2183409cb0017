"""Detection and false-alarm rates of a study against the scenario's injected truth.

For every channel and verdict (mismatch, delay, time constant, gain) the truth
(:func:`.truth.expected_verdicts`) is either a change - then the
cell is a *detection rate*, the share of runs returning exactly the expected
verdict (direction included; "undetermined" gain when the time constant
changed) - or no change - then it is a *false-alarm rate*, the share of runs
flagging anything.  ``all_match`` is the share of runs (failed runs count as
misses) whose every channel's four verdicts equal the truth;
``conclusions_match`` compares the paper-style conclusions only.  A verdict
"inconclusive" (the data could not resolve a change of the tolerance) is
neither a detection nor a false alarm: it matches an unchanged truth, and the
share of channels called inconclusive is counted apart (``inconclusive``, per
channel and overall).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from ..errors import ScenarioError
from .record import RunRecord
from .truth import NO_FLAG, VERDICTS, expected_conclusions, verdict_matches

__all__ = [
    "RATES_CSV_KEYS",
    "format_rates",
    "format_rates_long",
    "rates_csv_rows",
    "rates_markdown",
    "render_rates",
    "study_rates",
    "wilson_interval",
]

_NULL = NO_FLAG


def wilson_interval(successes: float, n: float, z: float = 2.0) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (``n`` may be an effective, fractional count)."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, mid - half), min(1.0, mid + half)


def study_rates(
    records: Sequence[RunRecord], expected: Mapping[str, Mapping[str, bool | str]]
) -> dict[str, Any]:
    """Rates of ``records`` (from :func:`.study.run_one`) against ``expected``.

    Returns
    -------
    dict
        ``runs``, ``errors``, ``all_match``/``all_match_count``, ``conclusions_match``,
        and ``channels[name][verdict] = {"expected", "kind": "detection" | "false_alarm",
        "count", "n", "rate"}`` over the runs without error; ``inconclusive`` (share of channel
        verdicts with status "inconclusive") and ``inconclusive_channels[name] = {"count", "n",
        "rate"}``.  A rate with no run to measure it (every run failed) is None, never a
        number: ``errors`` says why.
    """
    # the channels of every run without error (a finished run always has them: RunRecord.from_json)
    ok = [r.channels for r in records if r.error is None and r.channels is not None]
    concl = [r.conclusions or {} for r in records if r.error is None and r.channels is not None]
    missing = sorted({c for ch in ok for c in expected if c not in ch})
    if missing:
        raise ScenarioError(
            f"records lack channel(s) {', '.join(missing)} of the scenario; they are of another model"
        )
    want_concl = _norm(expected_conclusions(expected))
    all_match = sum(
        all(verdict_matches(ch[c][v], e[v]) for c, e in expected.items() for v in VERDICTS) for ch in ok
    )
    concl_match = sum(_norm(x) == want_concl for x in concl)
    channels: dict[str, dict[str, Any]] = {}
    inconclusive: dict[str, dict[str, Any]] = {}
    for c, e in expected.items():
        cells = {}
        for v in VERDICTS:
            positive = e[v] not in _NULL
            if positive:
                count = sum(ch[c][v] == e[v] for ch in ok)
            else:
                count = sum(ch[c][v] not in _NULL for ch in ok)
            cells[v] = {
                "expected": e[v],
                "kind": "detection" if positive else "false_alarm",
                "count": count,
                "n": len(ok),
                "rate": count / len(ok) if ok else None,
            }
        channels[c] = cells
        inc = sum(ch[c].get("status") == "inconclusive" for ch in ok)
        inconclusive[c] = {"count": inc, "n": len(ok), "rate": inc / len(ok) if ok else None}
    n = len(records)
    statuses = [ch[c].get("status") for ch in ok for c in expected]
    return {
        "runs": n,
        "errors": n - len(ok),
        "all_match_count": all_match,
        "all_match": all_match / n if n else None,
        "conclusions_match": concl_match / n if n else None,
        "inconclusive": statuses.count("inconclusive") / len(statuses) if statuses else None,
        "inconclusive_channels": inconclusive,
        "channels": channels,
    }


def _norm(concl: Mapping[str, Sequence[str]]) -> dict[str, list[str]]:
    return {c: sorted(v) for c, v in concl.items() if v}


def format_rates(name: str, rates: Mapping[str, Any], method: str) -> str:
    """The results table of one scenario: a row per verdict, a column per channel.

    Cells read ``D 97.5%`` (detection rate, change injected) or ``FA 1.0%``
    (false-alarm rate, nothing significant injected).
    """
    chans = list(rates["channels"])
    w = 13
    lines = [_headline(name, rates, method), " " * 15 + "".join(c.rjust(w) for c in chans)]
    for v in VERDICTS:
        cells = [_rate_cell(rates["channels"][c][v]).rjust(w) for c in chans]
        lines.append(v.ljust(15) + "".join(cells))
    return "\n".join(lines)


def _headline(name: str, rates: Mapping[str, Any], method: str) -> str:
    return (
        f"{name} ({method}): {rates['all_match_count']}/{rates['runs']} runs with all verdicts matching "
        f"({_pct(rates['all_match'])}); conclusions match {_pct(rates['conclusions_match'])}; "
        f"{rates['errors']} failed"
        + (
            f"; {_pct(rates['inconclusive'])} of channel verdicts inconclusive"
            if rates.get("inconclusive")
            else ""
        )
    )


def _rate_cell(cell: Mapping[str, Any]) -> str:
    tag = "D" if cell["kind"] == "detection" else "FA"
    return f"{tag} {_pct(cell['rate'])}"


def _channel_rows(rates: Mapping[str, Any]) -> list[dict[str, str]]:
    return [
        {"channel": c, **{v: _rate_cell(cells[v]) for v in VERDICTS}}
        for c, cells in rates["channels"].items()
    ]


def _columns():
    from ..report.tables import Column

    return (Column("channel", "channel"), *(Column(v, v.replace("_", " "), right=True) for v in VERDICTS))


def format_rates_long(name: str, rates: Mapping[str, Any], method: str) -> str:
    """The results table of one scenario with a row per channel (any number of channels)."""
    from ..report.tables import long_text

    return long_text(_channel_rows(rates), _columns(), _headline(name, rates, method))


def rates_markdown(name: str, rates: Mapping[str, Any], method: str) -> str:
    """The results of one scenario as a Markdown paragraph and a table with a row per channel."""
    from ..report.tables import markdown_table

    return _headline(name, rates, method) + "\n\n" + markdown_table(_channel_rows(rates), _columns())


RATES_CSV_KEYS = ("scenario", "method", "channel", "verdict", "expected", "kind", "count", "n", "rate")


def rates_csv_rows(name: str, rates: Mapping[str, Any], method: str) -> list[dict[str, Any]]:
    """A row per channel and verdict (the keys of :data:`RATES_CSV_KEYS`), for CSV."""
    return [
        {"scenario": name, "method": method, "channel": c, "verdict": v, **cells[v]}
        for c, cells in rates["channels"].items()
        for v in VERDICTS
    ]


def render_rates(name: str, rates: Mapping[str, Any], method: str, fmt: str = "text") -> str:
    """One scenario's rates as ``text`` (wide up to 4 channels, else long), ``long`` or ``markdown``."""
    from ..report.tables import WIDE_MAX

    if fmt == "markdown":
        return rates_markdown(name, rates, method)
    if fmt == "long" or (fmt == "text" and len(rates["channels"]) > WIDE_MAX):
        return format_rates_long(name, rates, method)
    if fmt == "text":
        return format_rates(name, rates, method)
    raise ValueError(f"format {fmt!r}: per-scenario tables are text, long or markdown")


def _pct(x: float | None) -> str:
    return "n/a" if x is None or x != x else f"{100 * x:.1f}%"
