"""Figures of the ``--report`` documents, as PNG bytes (matplotlib, the ``plot`` extra).

Step responses are what an MPC engineer reads: the cumulative sums of the Markov
parameters.  Their bands are ±2 standard errors of the sum, from the per-coefficient
standard errors taken as independent: a floor, since an unmeasured disturbance
correlates the errors across lags.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from typing import Any, cast

import numpy as np

from mpm_testbed.sim import channel_name

from .plots import channel_grid, pyplot

__all__ = ["markov_matrix_png", "rates_png", "signals_png", "step_matrix_png"]

_STYLES = ("--", ":", "-.", (0, (5, 1)))


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    pyplot().close(fig)
    return buf.getvalue()


def _matrix(
    curves: Mapping[str, np.ndarray],
    bands: Mapping[str, np.ndarray],
    names: tuple[Sequence[str], Sequence[str]],
    *,
    cumulative: bool,
    ylabel: str,
) -> bytes:
    first = next(iter(curves.values()))
    fig, axes, k, cells = channel_grid(first.shape, 4.3, 2.9)
    ny = first.shape[1]
    ins, outs = names
    for i, j, ax in cells:
        for n, (label, h) in enumerate(curves.items()):
            x = np.cumsum(h[:, i, j]) if cumulative else h[:, i, j]
            style = "-" if n == 0 else _STYLES[(n - 1) % len(_STYLES)]
            (line,) = ax.plot(k, x, linestyle=style, lw=1.6 if n == 0 else 1.2, label=label)
            se = bands.get(label)
            if se is not None:
                s = np.sqrt(np.cumsum(se[:, i, j] ** 2)) if cumulative else se[:, i, j]
                ax.fill_between(k, x - 2 * s, x + 2 * s, color=line.get_color(), alpha=0.2, lw=0)
        ax.set_title(f"{channel_name(i, j)}: {ins[j]} → {outs[i]}", fontsize=10)
        ax.axhline(0, color="0.8", lw=0.5)
        if i == ny - 1:
            ax.set_xlabel("lag (samples)")
        if j == 0:
            ax.set_ylabel(ylabel)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return _png(fig)


def step_matrix_png(
    curves: Mapping[str, np.ndarray],
    bands: Mapping[str, np.ndarray],
    names: tuple[Sequence[str], Sequence[str]],
) -> bytes:
    """Step responses per channel of each ``(lags, outputs, inputs)`` Markov array; ±2σ bands for
    the labels in ``bands`` (their standard errors)."""
    return _matrix(curves, bands, names, cumulative=True, ylabel="step response")


def markov_matrix_png(
    curves: Mapping[str, np.ndarray],
    bands: Mapping[str, np.ndarray],
    names: tuple[Sequence[str], Sequence[str]],
) -> bytes:
    """Markov parameters (impulse response) per channel, ±2σ bands for the labels in ``bands``."""
    return _matrix(curves, bands, names, cumulative=False, ylabel="Markov parameter")


def signals_png(
    r: np.ndarray,
    u: np.ndarray,
    y: np.ndarray,
    input_names: Sequence[str],
    output_names: Sequence[str],
    t: np.ndarray | None = None,
) -> bytes:
    """Setpoints with outputs (one panel per output) and inputs (one panel per input)."""
    plt = pyplot()
    ny, nu = y.shape[1], u.shape[1]
    n = max(ny, nu)
    xlabel = "sample" if t is None else "time"
    t = np.arange(y.shape[0]) if t is None else t
    fig, axes = plt.subplots(2, n, figsize=(4.6 * n, 4.6), sharex=True, squeeze=False)
    for i in range(n):
        if i < ny:
            axes[0, i].plot(t, y[:, i], lw=0.5, label=f"y {output_names[i]}")
            axes[0, i].plot(t, r[:, i], lw=1.0, color="k", label=f"setpoint {output_names[i]}")
            axes[0, i].set_title(f"output {output_names[i]}", fontsize=10)
            axes[0, i].legend(fontsize=7)
        else:
            axes[0, i].set_visible(False)
        if i < nu:
            axes[1, i].plot(t, u[:, i], lw=0.6, color="tab:green")
            axes[1, i].set_title(f"input {input_names[i]}", fontsize=10)
            axes[1, i].set_xlabel(xlabel)
        else:
            axes[1, i].set_visible(False)
    fig.tight_layout()
    return _png(fig)


def rates_png(rates: Mapping[str, Mapping[str, object]], title: str) -> bytes:
    """A bar per channel and verdict of a Monte Carlo study: detection or false-alarm rate."""
    plt = pyplot()
    chans = cast(Mapping[str, Mapping[str, Mapping[str, Any]]], rates["channels"])
    labels: list[str] = []
    values: list[float] = []
    colors: list[str] = []
    for c, verdicts in chans.items():
        for v, cell in verdicts.items():
            rate = cell.get("rate")
            labels.append(f"{c} {v}")
            values.append(np.nan if rate is None else rate)
            colors.append("tab:blue" if cell["kind"] == "detection" else "tab:red")
    fig, ax = plt.subplots(figsize=(max(6, 0.45 * len(labels)), 3.4))
    ax.bar(range(len(labels)), np.nan_to_num(values), color=colors)
    for x, val, color in zip(range(len(labels)), values, colors, strict=True):  # a 0 % bar is still read
        ax.text(
            x,
            (0 if np.isnan(val) else val) + 0.02,
            "n/a" if np.isnan(val) else f"{val:.0%}",
            ha="center",
            fontsize=6,
            color=color,
            rotation=90,
        )
    ax.set_xticks(range(len(labels)), labels, rotation=70, fontsize=7)
    ax.set_ylim(0, 1.15)
    ax.set_ylabel("rate")
    ax.set_title(f"{title}: detection rate (blue), false-alarm rate (red)", fontsize=10)
    fig.tight_layout()
    return _png(fig)
