"""The critical values q a floor verdict tests against: family-wise, or given per channel.

By default every test of a run is held at the Bonferroni level of
``thresholds.false_alarm`` (:meth:`diagnose.NullSpread.levels`).  A
``thresholds.critical_values`` table (calibrated on nominal runs by
``mpm thresholds``, or a sweep of the level for a ROC curve) replaces that level
for the channels and statistics it names; the others keep it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._validate import channel_name
from .errors import DiagnoseError
from .null import NullSpread
from .settings import Thresholds

__all__ = ["check_channels", "floor_levels"]


def check_channels(thresholds: Thresholds, shape: tuple[int, int]) -> None:
    """A :class:`DiagnoseError` naming the first channel of ``thresholds.critical_values`` that an
    ``(outputs, inputs)`` model of ``shape`` does not have."""
    given = thresholds.critical_values or {}
    names = {channel_name(i, j) for i, j in np.ndindex(shape)}
    for ch in given:
        if ch not in names:
            last = channel_name(shape[0] - 1, shape[1] - 1)
            raise DiagnoseError(
                f"thresholds.critical_values.{ch}: no such channel in this {shape[0]}x{shape[1]} model"
                f" (p11 .. {last})"
            )


def floor_levels(null: NullSpread, thresholds: Thresholds) -> dict[str, NDArray[np.float64]]:
    """Per statistic, the ``(outputs, inputs)`` critical values: the family-wise level of
    ``thresholds.false_alarm`` where ``thresholds.critical_values`` gives none.

    Without ``critical_values`` this is exactly ``null.levels(thresholds.false_alarm)``.
    """
    q = null.levels(thresholds.false_alarm)
    given = thresholds.critical_values
    if not given:
        return q
    check_channels(thresholds, null.shape)
    out = {k: np.array(v, dtype=float) for k, v in q.items()}
    for i, j in np.ndindex(null.shape):
        for k, v in given.get(channel_name(i, j), {}).items():
            out[k][i, j] = v
    return out
