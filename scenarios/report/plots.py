"""Figures (matplotlib, the ``plot`` extra): the paper's Fig. 2 and Fig. 3."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from mpm_testbed import sim

from ..errors import ScenarioError
from .files import atomic_write

__all__ = ["channel_grid", "have_matplotlib", "plot_markov", "plot_signals", "pyplot", "save_png"]


def have_matplotlib() -> bool:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend; a ScenarioError naming the extra if it is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ScenarioError("plots need matplotlib: pip install 'mpm-testbed[plot]'") from None
    return plt


def channel_grid(shape: tuple[int, ...], width: float, height: float):
    """A figure of one subplot per channel, laid out as the model matrix (outputs down, inputs across).

    Parameters
    ----------
    shape : (lags, outputs, inputs)
        The shape of the Markov parameters drawn.
    width, height : float
        Inches per subplot.

    Returns
    -------
    fig : matplotlib Figure
    axes : (outputs, inputs) ndarray of Axes
    k : (lags,) ndarray
        The lags 1 ... lags, the x values of every curve.
    cells : list of (i, j, Axes)
        Each channel's output index, input index and subplot, row by row.
    """
    lags, ny, nu = shape
    fig, axes = pyplot().subplots(ny, nu, figsize=(width * nu, height * ny), squeeze=False)
    cells = [(i, j, axes[i, j]) for i in range(ny) for j in range(nu)]
    return fig, axes, np.arange(1, lags + 1), cells


def save_png(fig, path: str | Path) -> None:
    """Write ``fig`` as a PNG through :func:`atomic_write`."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write(path, buf.getvalue())


def plot_signals(record, path: str | Path) -> None:
    """Setpoints and measurement noise of a closed-loop record (the paper's Fig. 2)."""
    plt = pyplot()
    t = record.t
    ny = record.r.shape[1]
    fig, axes = plt.subplots(2, ny, figsize=(5 * ny, 5), sharex=True, squeeze=False)
    for i in range(ny):
        axes[0, i].plot(t, record.r[:, i], lw=0.9)
        axes[0, i].set_title(f"setpoint {record.output_names[i]}")
        axes[1, i].plot(t, record.noise[:, i], lw=0.4, color="tab:gray")
        axes[1, i].set_title(f"measurement noise on {record.output_names[i]}")
        axes[1, i].set_xlabel("time")
    fig.tight_layout()
    save_png(fig, path)
    plt.close(fig)


def plot_markov(
    h0: np.ndarray,
    estimates: dict[str, np.ndarray],
    names,
    path: str | Path,
    *,
    reference: str = "true plant",
) -> None:
    """Reference vs identified Markov parameters per channel (the paper's Fig. 3).

    Parameters
    ----------
    h0 : (lags, outputs, inputs) ndarray
        The reference: the true plant in a simulation, the control model for recorded data.
    estimates : dict of label -> (lags, outputs, inputs) ndarray
    names : (input_names, output_names)
    reference : str
        Legend label of ``h0``.
    """
    plt = pyplot()
    fig, axes, k, cells = channel_grid(h0.shape, 4.5, 3.2)
    ins, outs = names
    for i, j, ax in cells:
        ax.plot(k, h0[:, i, j], "k-", lw=1.6, label=reference)
        for (label, h), style in zip(estimates.items(), ("--", ":", "-."), strict=False):
            ax.plot(k, h[:, i, j], style, lw=1.2, label=label)
        ax.set_title(f"{sim.channel_name(i, j)}: {ins[j]} → {outs[i]}")
        ax.axhline(0, color="0.8", lw=0.5)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    save_png(fig, path)
    plt.close(fig)
