"""Output: tables (wide or long text, Markdown, CSV), the Markdown report, atomic JSON, figures.

Figures need matplotlib (the ``plot`` extra).

Names are imported from their modules on first use, as the ``TYPE_CHECKING`` imports say
(see :mod:`mpm_testbed.scenarios._lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

if TYPE_CHECKING:
    from .files import atomic_write, write_json
    from .markdown import reproduction_markdown
    from .mc_plots import plot_power, plot_roc
    from .plots import have_matplotlib, plot_markov, plot_signals
    from .tables import format_long, format_table, render

__all__ = [
    "atomic_write",
    "format_long",
    "format_table",
    "render",
    "have_matplotlib",
    "plot_markov",
    "plot_power",
    "plot_roc",
    "plot_signals",
    "reproduction_markdown",
    "write_json",
]

__getattr__, __dir__ = lazy_exports(__name__)
