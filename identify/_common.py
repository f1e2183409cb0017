"""Plumbing shared by the estimators: option handling, timing, result assembly."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .checks import Record, prepare, saturation_share, saturation_warnings, take_options
from .result import MarkovEstimate


class Run:
    """One estimator call: validates, times, and builds the :class:`MarkovEstimate`."""

    def __init__(self, method: str, r, u, y, lags, measured, u_limits, options: dict, own: dict[str, Any]):
        self.t0 = time.perf_counter()
        self.method = method
        self.common, self.opts = take_options(method, options, own)
        self.rec: Record
        self.rec, self.lags = prepare(method, r, u, y, lags, measured, self.common)
        self.saturation = saturation_share(self.rec.u, u_limits, self.rec.n_plant_inputs)
        self.warnings = list(
            saturation_warnings(self.saturation, float(self.common["saturation_warn_share"]))
        )

    def result(self, h, stderr, settings: dict, *, residual_std=None, info=None) -> MarkovEstimate:
        return MarkovEstimate(
            h=h,
            stderr=stderr,
            method=self.method,
            settings={"lags": self.lags, **settings},
            n_samples=self.rec.n,
            elapsed=time.perf_counter() - self.t0,
            saturation=self.saturation,
            warnings=tuple(self.warnings),
            residual_std=None if residual_std is None else np.asarray(residual_std),
            info=dict(info or {}),
            input_names=self.rec.input_names,
            output_names=self.rec.output_names,
        )


def whole(method: str, name: str, value, minimum: int = 1, allow_none: bool = False):
    from .errors import IdentifyError

    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise IdentifyError(f"{method}: {name} = {value!r}; it must be a whole number >= {minimum}")
    return int(value)
