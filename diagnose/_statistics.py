"""Statistics derived from the paper's signatures (used by the tolerances and the verdicts)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["alpha_to_dc", "beta_shape"]


def beta_shape(
    beta: NDArray[np.float64], alpha: NDArray[np.float64], h0_peak: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``β / ((1 + α) max|h0|)`` per channel: β relative to the fitted size of the channel.

    A gain change scales β with the channel (a channel whose gain grew by half
    carries 1.5 times the β of the same time-constant change alone); dividing
    by the fitted gain ratio ``1 + α`` leaves the response's shape alone, and
    dividing by ``max|h0|`` makes the statistic scale-free.

    Parameters
    ----------
    beta, alpha, h0_peak : (outputs, inputs) ndarray
        The signatures' β and α and ``max_k |h0_k|`` (0 for a channel absent from the model).

    Returns
    -------
    (outputs, inputs) ndarray
        NaN where ``1 + α <= 0`` (the fit reversed the channel's sign, so its
        shape cannot be read) and for absent channels.
    """
    present = h0_peak > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = np.where(present, beta / np.where(present, h0_peak, 1.0), np.nan)
        ratio = 1.0 + alpha
        return np.where(present & (ratio > 0), scaled / np.where(ratio > 0, ratio, 1.0), np.nan)


def alpha_to_dc(alpha: ArrayLike, h: ArrayLike, h0: ArrayLike) -> NDArray[np.float64]:
    """α relative to the DC gain, ``(1 + α) Σh0 / Σh - 1`` per channel (NaN where Σh0 = 0 or the
    DC-gain ratio Σh / Σh0 is not > 0).

    The aligned fit's gain ratio 1 + α weighs the response's shape; Σh / Σh0 is the DC-gain ratio.
    A pure gain change of any size scales both alike, so this is 0; a shape change (a moved zero, a
    time constant) moves α alone, by an amount that scales with the channel's current gain, which
    the division takes out.
    """
    ha, h0a = np.asarray(h, dtype=float), np.asarray(h0, dtype=float)
    s0 = h0a.sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(s0 != 0, ha.sum(axis=0) / np.where(s0 != 0, s0, 1.0), np.nan)
        return np.where(ratio > 0, (1.0 + np.asarray(alpha, dtype=float)) / ratio - 1.0, np.nan)
