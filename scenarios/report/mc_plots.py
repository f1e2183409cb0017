"""Figures of ``mpm thresholds``: power curves and ROC curves (matplotlib, the ``plot`` extra)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .plots import pyplot, save_png

__all__ = ["plot_power", "plot_roc"]


def plot_power(power: Mapping[str, Any], path: str | Path) -> None:
    """One panel per swept parameter: detection probability against change size, a line per channel."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(power), figsize=(4.2 * len(power), 3.6), squeeze=False)
    for ax, (param, p) in zip(axes[0], power.items(), strict=True):
        for c, ys in p["power"].items():
            ax.plot(p["sizes"], ys, marker="o", label=c)
        ax.axhline(0.95, color="grey", lw=0.8, ls="--")
        ax.set_xlabel(f"{param} change ({'samples' if param == 'delay' else 'relative'})")
        ax.set_ylabel("detection probability")
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(p["verdict"])
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, Path(path))
    plt.close(fig)


def plot_roc(roc: Mapping[str, Any], path: str | Path) -> None:
    """One panel per verdict: detection against false-alarm rate as its threshold sweeps."""
    plt = pyplot()
    n = max(len([k for k in roc if k != "positives"]), 1)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.8), squeeze=False)
    curves = {k: v for k, v in roc.items() if k != "positives"}
    for ax, (verdict, r) in zip(axes[0], curves.items(), strict=False):
        for c in r["false_alarm"]:
            ax.plot(r["false_alarm"][c], r["detection"][c], marker=".", label=c)
        ax.plot([0, 1], [0, 1], color="grey", lw=0.8, ls=":")
        ax.set_xlabel("false-alarm rate")
        ax.set_ylabel("detection rate")
        what = ", ".join(f"{p} {v:g}" for p, v in roc.get("positives", {}).get(verdict, {}).items())
        ax.set_title(f"{verdict} (I^{r['threshold']} swept; {what})")
        ax.set_xlim(-0.02, 1.02)
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, Path(path))
    plt.close(fig)
