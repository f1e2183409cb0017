"""Text tables of a run's signatures and verdicts, beside the paper's values when given."""

from __future__ import annotations

from typing import Any

__all__ = ["format_table"]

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
)


def _cell(fmt: str, v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    try:
        return fmt.format(v)
    except (ValueError, TypeError):
        return str(v)


def format_table(doc: dict[str, Any], paper: dict[str, Any] | None = None, title: str | None = None) -> str:
    """The ``mpm run`` table: one row per index or verdict, one column per channel.

    With ``paper`` (a table of ``tables.json``), the paper's η, σ, α, β are shown beside ours.
    """
    chans = doc["channels"]
    names = list(chans)
    head = [title or f"{doc['scenario']}  (method {doc['method']}, seed {doc['seed']}, lags {doc['lags']})"]
    labels = [f"{n} {chans[n]['input']}→{chans[n]['output']}" for n in names]
    w = max(14, *(len(s) for s in labels)) + 2
    lines = [" " * 13 + "".join(s.rjust(w) for s in labels)]
    for key, label, fmt in _ROWS:
        lines.append(label.ljust(13) + "".join(_cell(fmt, chans[n][key]).rjust(w) for n in names))
        if paper is not None and key in ("eta", "sigma", "alpha", "beta"):
            vals = paper[key]
            pf = "{:d}" if key == "sigma" else ("{:.4f}" if key == "eta" else "{:+.4f}")
            lines.append(
                "  paper".ljust(13) + "".join(_cell(pf, vals[c]).rjust(w) for c in range(len(names)))
            )
    return "\n".join(head + lines)
