"""Figures of ``mpm thresholds``: power curves and ROC curves (matplotlib, the ``plot`` extra)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .plots import pyplot, save_png

__all__ = ["plot_floor_roc", "plot_power", "plot_roc"]

FA_FLOOR = 1e-3  # the false-alarm axis starts at 0.1 %: a rate of 0 is drawn on that edge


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


def plot_floor_roc(roc: Mapping[str, Any], path: str | Path) -> None:
    """Detection (right verdict) against the per-run false-alarm rate as the level q sweeps, one
    curve per maintenance-tolerance scale; logarithmic false-alarm axis from 0.1 % to 100 % (a rate
    of 0 sits on its left edge, hollow); the defaults' and the calibrated operating points marked."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.4))
    for scale, c in roc["curves"].items():
        fa = [max(x, FA_FLOOR) for x in c["false_alarm"]]
        line = ax.plot(fa, c["detection"], marker=".", label=f"tolerance {scale}x")[0]
        zero = [k for k, x in enumerate(c["false_alarm"]) if x == 0]
        ax.plot(
            [FA_FLOOR] * len(zero),
            [c["detection"][k] for k in zero],
            ls="none",
            marker="o",
            mfc="none",
            color=line.get_color(),
        )
    d = roc.get("default", {})
    if "false_alarm" in d:
        ax.plot(
            max(d["false_alarm"], FA_FLOOR),
            d["detection"],
            marker="*",
            ms=14,
            color="k",
            ls="none",
            label=f"defaults (false_alarm {d['setting']:g})",
        )
    if "calibrated" in roc:
        c = roc["calibrated"]
        ax.plot(
            max(c["false_alarm"], FA_FLOOR),
            c["detection"],
            marker="D",
            ms=8,
            color="tab:red",
            ls="none",
            label="calibrated critical values",
        )
    ax.set_xscale("log")
    ax.set_xlim(FA_FLOOR, 1.0)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel(f"per-run false-alarm rate (any flag, {roc['nominal_runs']} nominal runs)")
    ax.set_ylabel("injected changes read right")
    what = ", ".join(f"{p} +{v:g}" for p, v in roc.get("positives", {}).items())
    ax.set_title(f"level q swept against the noise floor ({what})", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    save_png(fig, Path(path))
    plt.close(fig)
