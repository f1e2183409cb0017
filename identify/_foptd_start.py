"""A second start for the FOPTD fit, read off the data: each channel's FOPTD nearest to a VARX estimate.

The prediction-error fit of :mod:`identify.structured` is local.  From the control model's structure
it finds the optimum while the plant stays near the model, but a large enough change puts the model's
start in another basin, and the fit there is confidently wrong: on the 4x4 suite plant s09 with three
strong channels' dead times two samples shorter than the model's, the fit from the model kept the old
dead times, flipped one changed channel's gain and bent unchanged neighbours to make up the misfit
(concentrated criterion -54 500 against -78 400 at the plant's own channels).  The noise model, many
lags of every output's past, predicts much of a dead-time misfit one step ahead, so near the wrong
start the likelihood hardly falls towards the right dead time.

A start read off the data does not depend on how far the plant moved.  The high-order VARX estimate
(:func:`identify.varx`) is consistent under feedback, and the FOPTD nearest to each of its channels
(weighted least squares by its standard errors, whole-sample dead times, the time constant on a
geometric grid, the gain in closed form) lies in the basin of the plant's channel wherever the
channel stands out of the noise.  :func:`identify.foptd` fits from both starts and keeps the higher
likelihood, with the prior centred on the model either way, so a poor data start (a weak channel's
noisy estimate) costs time, never the answer.
"""

from __future__ import annotations

import warnings

import numpy as np

from .errors import IdentifyError
from .foptd_channel import foptd_impulse

__all__ = ["channel_start", "data_start"]

# The time-constant grid of the start, in samples: from a fraction of a sample to beyond any record's
# lag window (the joint fit refines it; the grid only has to land in the basin).
_TC_GRID = np.geomspace(0.1, 2000.0, 64)


def channel_start(h: np.ndarray, se: np.ndarray | None, max_delay: int) -> tuple[float, float, float]:
    """``(gain, time constant, delay)`` (samples) of the FOPTD whose Markov parameters are nearest to
    ``h`` (one channel, ``(lags,)``) in least squares weighted by ``1/se²``; the delay is a whole
    number of samples from 0 to ``max_delay`` (at most ``lags - 2``)."""
    lags = h.shape[0]
    w = np.ones(lags) if se is None else 1.0 / np.maximum(se, 1e-12 * max(float(np.max(se)), 1e-300)) ** 2
    base = np.array([foptd_impulse(lags, 1.0, t, 0.0) for t in _TC_GRID])  # (grid, lags)
    wh = w * h
    best, out = -np.inf, (0.0, float(_TC_GRID[0]), 0.0)
    for d in range(min(max_delay, lags - 2) + 1):
        g = base[:, : lags - d]
        num = g @ wh[d:]
        den = (g * g) @ w[d:]
        gain = num / den
        k = int(np.argmax(num * gain))
        if num[k] * gain[k] > best:
            best, out = float(num[k] * gain[k]), (float(gain[k]), float(_TC_GRID[k]), float(d))
    return out


def data_start(r, u, y, lags: int, channels: list[np.ndarray], max_delay: float) -> dict | None:
    """Per output i, ``[(gain, time constant, delay) of each input in channels[i]]`` from the VARX estimate of
    the record; None where the record does not carry a VARX (too short, rank deficient): the fit then
    starts from the model alone."""
    from .varx import varx

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the start's own checks: the fit's record was checked already
            est = varx(r, u, y, lags=lags)
    except (IdentifyError, np.linalg.LinAlgError):
        return None
    h, se = np.asarray(est.h), None if est.stderr is None else np.asarray(est.stderr)
    top = int(min(max_delay, lags - 2))
    return {
        i: [channel_start(h[:, i, j], None if se is None else se[:, i, j], top) for j in js]
        for i, js in enumerate(channels)
    }
