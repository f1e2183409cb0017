"""The time-constant statistic derived from the paper's β (used by the tolerances and the verdicts)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["beta_shape"]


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
