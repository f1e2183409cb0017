"""The ``--report DIR`` documents: one self-contained HTML file and the same content in Markdown.

The HTML embeds its figures as base64 PNG and loads nothing else (no scripts, fonts
or style sheets from the network), so it opens offline and can be mailed on.  The
Markdown references the same figures as PNG files beside it.
"""

from __future__ import annotations

import base64
import html
import platform
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .files import atomic_write
from .tables import format_table

__all__ = ["Figure", "Report", "plain_line", "versions", "write_report"]


@dataclass(frozen=True)
class Figure:
    """A PNG figure: ``name`` is its file stem in the Markdown version."""

    name: str
    caption: str
    png: bytes


@dataclass(frozen=True)
class Report:
    """Everything a report shows.

    Attributes
    ----------
    title : str
    doc : dict or None
        The JSON document of a run or diagnosis (keys ``channels``, ``conclusions``, ...): its
        verdict table is shown; None for a Monte Carlo study.
    lines : sequence of str
        Plain-language findings, one per channel.
    figures : sequence of Figure
    settings, versions : mapping of str to value
    texts : sequence of (heading, preformatted text)
        Further tables (Monte Carlo rates).
    detectability : mapping or None
        Per-channel detectability, shown when the result carries it.
    """

    title: str
    doc: dict[str, Any] | None
    lines: Sequence[str]
    figures: Sequence[Figure]
    settings: Mapping[str, Any]
    versions: Mapping[str, str]
    texts: Sequence[tuple[str, str]] = ()
    detectability: Mapping[str, Any] | None = field(default=None)


def versions() -> dict[str, str]:
    """The versions a result depends on: this package, Python, numpy, scipy, and the platform."""
    import numpy
    import scipy

    from mpm_testbed import __version__

    return {
        "mpm-testbed": __version__,
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "platform": platform.platform(),
    }


def plain_line(name: str, ch: Mapping[str, Any]) -> str:
    """``"p12 (S → yT): time constant changed, delay increased by 1 sample"`` from a channel's JSON."""
    head = f"{name} ({ch['input']} → {ch['output']})"
    if not ch.get("mismatch"):
        return f"{head}: no mismatch"
    parts = []
    if ch.get("time_constant") == "changed":
        parts.append("time constant changed")
    if ch.get("delay") not in (None, "unchanged"):
        n = abs(int(ch.get("sigma", 0)))
        by = f" by {n} sample{'s' if n != 1 else ''}" if n else ""
        parts.append(f"delay {ch['delay']}{by}")
    if ch.get("gain") not in (None, "unchanged"):
        parts.append(f"gain {ch['gain']}")
    return f"{head}: mismatch — " + (", ".join(parts) if parts else "no single parameter isolated")


def _verdict_table(doc: Mapping[str, Any]) -> str:
    d = dict(doc)
    if d.get("seed") is None:
        d["seed"] = "n/a"
    return format_table(d)


def _settings_rows(settings: Mapping[str, Any]) -> list[tuple[str, str]]:
    def show(v) -> str:
        if isinstance(v, str):
            return v
        if isinstance(v, dict | list) and not v:
            return "defaults" if isinstance(v, dict) else "none"
        return repr(v)

    return [(str(k), show(v)) for k, v in settings.items()]


def to_html(rep: Report) -> str:
    """The report as one HTML page with every figure embedded."""
    e = html.escape
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(rep.title)}</title>",
        "<style>body{font-family:sans-serif;max-width:1300px;margin:1em auto;padding:0 1em;color:#222}"
        "pre{background:#f6f6f6;padding:.6em;overflow-x:auto;font-size:13px}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:.2em .6em;text-align:left}"
        "img{max-width:100%;border:1px solid #eee}figure{margin:1em 0}figcaption{font-size:90%;color:#555}"
        "li.flag{color:#a00}</style>",
        "</head><body>",
        f"<h1>{e(rep.title)}</h1>",
    ]
    if rep.doc is not None:
        out += ["<h2>Verdicts</h2>", "<ul>"]
        flags = [bool(ch.get("mismatch")) for ch in rep.doc["channels"].values()]
        for k, line in enumerate(rep.lines):
            cls = ' class="flag"' if (flags[k] if k < len(flags) else True) else ""
            out.append(f"<li{cls}>{e(line)}</li>")
        out += ["</ul>", f"<pre>{e(_verdict_table(rep.doc))}</pre>"]
        concl = rep.doc.get("conclusions") or {}
        text = "; ".join(f"{c}: {', '.join(v)}" for c, v in concl.items()) or "no mismatch"
        out.append(f"<p><b>Conclusions:</b> {e(text)}</p>")
        warn = rep.doc.get("estimate_warnings") or []
        if warn:
            out += ["<p><b>Estimator warnings:</b></p><ul>", *(f"<li>{e(w)}</li>" for w in warn), "</ul>"]
    else:
        out += ["<ul>", *(f"<li>{e(line)}</li>" for line in rep.lines), "</ul>"]
    for heading, text in rep.texts:
        out += [f"<h2>{e(heading)}</h2>", f"<pre>{e(text)}</pre>"]
    if rep.detectability is not None:
        out += ["<h2>Detectability per channel</h2>", f"<pre>{e(repr(dict(rep.detectability)))}</pre>"]
    for fig in rep.figures:
        data = base64.b64encode(fig.png).decode("ascii")
        out += [
            f"<h2>{e(fig.caption.split(':')[0])}</h2>",
            f'<figure><img alt="{e(fig.caption)}" src="data:image/png;base64,{data}">',
            f"<figcaption>{e(fig.caption)}</figcaption></figure>",
        ]
    for heading, rows in (
        ("Settings", _settings_rows(rep.settings)),
        ("Versions", list(rep.versions.items())),
    ):
        out += [f"<h2>{heading}</h2>", "<table>"]
        out += [f"<tr><th>{e(k)}</th><td>{e(str(v))}</td></tr>" for k, v in rows]
        out.append("</table>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def to_markdown(rep: Report, image_names: Mapping[str, str]) -> str:
    """The report in Markdown, each figure referenced by its file name in ``image_names``."""
    out = [f"# {rep.title}", ""]
    if rep.doc is not None:
        out += ["## Verdicts", ""]
    out += [*(f"- {line}" for line in rep.lines), ""]
    if rep.doc is not None:
        out += ["```", _verdict_table(rep.doc), "```", ""]
        concl = rep.doc.get("conclusions") or {}
        text = "; ".join(f"{c}: {', '.join(v)}" for c, v in concl.items()) or "no mismatch"
        out += [f"**Conclusions:** {text}", ""]
        for w in rep.doc.get("estimate_warnings") or []:
            out.append(f"- warning: {w}")
    for heading, text in rep.texts:
        out += [f"## {heading}", "", "```", text, "```", ""]
    if rep.detectability is not None:
        out += ["## Detectability per channel", "", "```", repr(dict(rep.detectability)), "```", ""]
    for fig in rep.figures:
        out += [
            f"## {fig.caption.split(':')[0]}",
            "",
            f"![{fig.caption}]({image_names[fig.name]})",
            "",
            fig.caption,
            "",
        ]
    for heading, rows in (
        ("Settings", _settings_rows(rep.settings)),
        ("Versions", list(rep.versions.items())),
    ):
        out += [f"## {heading}", "", "| key | value |", "| --- | --- |"]
        out += [f"| {k} | `{str(v).replace('|', '/')}` |" for k, v in rows]
        out.append("")
    return "\n".join(out)


def write_report(directory: str | Path, rep: Report) -> Path:
    """Write ``report.html`` (self-contained), ``report.md`` and its ``report-*.png`` into ``directory``.

    Returns the path of the HTML file.
    """
    d = Path(directory)
    names = {f.name: f"report-{f.name}.png" for f in rep.figures}
    for f in rep.figures:
        atomic_write(d / names[f.name], f.png)
    atomic_write(d / "report.md", to_markdown(rep, names))
    atomic_write(d / "report.html", to_html(rep))
    return d / "report.html"
