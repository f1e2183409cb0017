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
channel stands out of the noise.  :func:`identify.foptd` fits from the data's start where it matters
and keeps the higher likelihood, with the prior centred on the model either way: only channels whose
VARX estimate stands out of its errors take their start from the data, the others start at the
model's; and where the fit from the model's start explains every channel's VARX estimate about as
well as the data's start does, there is no other basin to find and the second fit is skipped (a
nominal record, a change within the tolerances), which keeps its cost off most records.  Both tests
are in units of the sum of squares the VARX errors alone give over the lags (:data:`LEVEL` times
``lags``; the errors are linearised ones, which understate the scatter: on nominal 4x4 records the
misfit of the fit from the model's start reached 2 per lag, the confidently wrong fits of the
shortened dead times 100-1300 per lag).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .errors import IdentifyError
from .foptd_channel import foptd_impulse

__all__ = ["LEVEL", "DataStart", "channel_start", "data_start"]

# The time-constant grid of the start, in samples: from a fraction of a sample to beyond any record's
# lag window (the joint fit refines it; the grid only has to land in the basin).
_TC_GRID = np.geomspace(0.1, 2000.0, 64)
# A channel's VARX estimate stands out of its errors, and a fit misses it, beyond this many times the
# weighted sum of squares per lag that the errors alone give (1 per lag in chi-square units).
LEVEL = 4.0


def _weights(se: np.ndarray | None, lags: int) -> np.ndarray:
    """``1/se²`` along the lags (axis 0), errors floored at 1e-12 of each channel's largest; ones without."""
    if se is None:
        return np.ones(lags)
    return 1.0 / np.maximum(se, 1e-12 * np.maximum(np.max(se, axis=0, keepdims=True), 1e-300)) ** 2


@lru_cache(maxsize=8)
def _unit_responses(lags: int) -> np.ndarray:
    """``(grid, lags)`` Markov parameters of the unit-gain, undelayed channel at each grid time constant
    (read-only): the same for every channel of every record of one lag count, so built once."""
    base = np.array([foptd_impulse(lags, 1.0, t, 0.0) for t in _TC_GRID])
    base.setflags(write=False)
    return base


def channel_start(h: np.ndarray, se: np.ndarray | None, max_delay: int) -> tuple[float, float, float, float]:
    """``(gain, time constant, delay, explained)`` (samples) of the FOPTD whose Markov parameters are
    nearest to ``h`` (one channel, ``(lags,)``) in least squares weighted by ``1/se²``; the delay is a
    whole number of samples from 0 to ``max_delay`` (at most ``lags - 2``); ``explained`` the weighted
    sum of squares the fit explains (chi-square units with ``se``; inf without)."""
    lags = h.shape[0]
    w = _weights(se, lags)
    base = _unit_responses(lags)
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
    return (*out, best if se is not None else np.inf)


@dataclass(frozen=True)
class DataStart:
    """The record's VARX estimate ``h`` ``(lags, outputs, inputs)``, its weights ``w`` (``1/se²``) and per
    output i the :func:`channel_start` of each input in the fit's ``channels[i]``."""

    h: np.ndarray
    w: np.ndarray
    fits: dict[int, list[tuple[float, float, float, float]]]

    def stands_out(self, i: int, n: int) -> bool:
        """Whether the n-th fitted channel of output i stands out of the VARX errors."""
        return self.fits[i][n][3] > LEVEL * self.h.shape[0]

    def elsewhere(self, i: int, j: int, n: int, h_fit: np.ndarray) -> bool:
        """Whether the response ``h_fit`` of channel (i, j) (the n-th of output i) misses its VARX
        estimate by more than the data's start does, beyond the level: the fit lies in another basin."""
        x, w = self.h[:, i, j], self.w[:, i, j]
        start_residual = float(w @ (x * x)) - self.fits[i][n][3]
        r = h_fit - x
        return float(w @ (r * r)) - start_residual > LEVEL * x.size


def data_start(r, u, y, lags: int, channels: list[np.ndarray], max_delay: float) -> DataStart | None:
    """The :class:`DataStart` of the record: its VARX estimate and each fitted channel's nearest FOPTD;
    None where the record does not carry a VARX (too short, rank deficient) or it gives no standard
    errors: the fit then starts from the model alone."""
    from .varx import varx

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the start's own checks: the fit's record was checked already
            est = varx(r, u, y, lags=lags)
    except (IdentifyError, np.linalg.LinAlgError):
        return None
    if est.stderr is None:
        return None
    h, se = np.asarray(est.h), np.asarray(est.stderr)
    w = _weights(se, lags)
    top = int(min(max_delay, lags - 2))
    fits = {i: [channel_start(h[:, i, j], se[:, i, j], top) for j in js] for i, js in enumerate(channels)}
    return DataStart(h, w, fits)
