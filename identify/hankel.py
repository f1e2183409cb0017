"""Block-Hankel and lagged data matrices, samples as rows.

The paper writes block-Hankel matrices with one column per time instant
(Eq. 8); here each *row* is one time instant (the transpose), which is the
layout ``lstsq`` wants.  Blocks are ordered lag-major so that the first
``k * channels`` columns of a lagged matrix are the order-``k`` regressor.
"""

from __future__ import annotations

import numpy as np

__all__ = ["past", "future"]


def past(x: np.ndarray, lags: int, start: int, stop: int) -> np.ndarray:
    """Rows ``t = start .. stop-1`` of ``[x_{t-1}, x_{t-2}, ..., x_{t-lags}]``.

    Parameters
    ----------
    x : (samples, channels) ndarray
    lags : int
    start, stop : int
        ``start >= lags`` so every row uses recorded samples only.

    Returns
    -------
    X : (stop - start, lags * channels) ndarray
    """
    c = x.shape[1]
    out = np.empty((stop - start, lags * c))
    for k in range(1, lags + 1):
        out[:, (k - 1) * c : k * c] = x[start - k : stop - k]
    return out


def future(x: np.ndarray, horizon: int, start: int, stop: int) -> np.ndarray:
    """Rows ``t = start .. stop-1`` of ``[x_t, x_{t+1}, ..., x_{t+horizon-1}]``.

    Returns
    -------
    X : (stop - start, horizon * channels) ndarray
        Requires ``stop + horizon - 1 <= samples``.
    """
    c = x.shape[1]
    win = np.lib.stride_tricks.sliding_window_view(x[start : stop + horizon - 1], horizon, axis=0)
    return win.transpose(0, 2, 1).reshape(stop - start, horizon * c)
