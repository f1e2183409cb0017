"""Markdown reports."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from .tables import format_table

__all__ = ["reproduction_markdown"]


def reproduction_markdown(
    docs: Mapping[str, dict[str, Any]], method: str, seed: int, elapsed: float, n_paper_ok: int
) -> str:
    """``report.md`` of ``mpm reproduce``: a summary table of the verdicts, then each table's signatures.

    ``docs`` maps the table number to its JSON document (with the paper's values and
    conclusions and the paper-method run); ``n_paper_ok`` counts the paper-method matches.
    """
    lines = [
        "# Reproduction of Wang, Song & Xie (2012), Tables 1–8",
        "",
        f"Estimator: `{method}`; seed {seed}; one shared nominal baseline (Table 1); {elapsed:.1f} s.",
        f"Verdicts matching the paper's conclusions: {sum(d['matches_paper'] for d in docs.values())}/8 "
        f"with `{method}`, {n_paper_ok}/8 with the paper's subspace method.",
        "",
        "| table | title | paper's conclusions | ours | match | subspace | match |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    fmt = lambda c: "; ".join(f"{k}: {', '.join(v)}" for k, v in sorted(c.items())) or "none"  # noqa: E731
    for k, d in docs.items():
        lines.append(
            f"| {k} | {d['title']} | {fmt(d['paper_conclusions'])} | {fmt(d['conclusions'])} | "
            f"{'yes' if d['matches_paper'] else 'no'} | {fmt(d['paper_method']['conclusions'])} | "
            f"{'yes' if d['paper_method']['matches_paper'] else 'no'} |"
        )
    lines.append("")
    for k, d in docs.items():
        lines += [f"## Table {k}: {d['title']}", "", "```", format_table(d, d["paper"]), "```", ""]
    lines += ["Figures: `fig2_signals.png` (setpoints and noise), `fig3_markov.png` (Markov parameters).", ""]
    return "\n".join(lines)
