"""Canonical plants: the Wood–Berry column of the paper's Eq. (20)."""

from __future__ import annotations

from .foptd import FOPTDModel

__all__ = ["wood_berry", "wood_berry_disturbance"]


def wood_berry() -> FOPTDModel:
    """Wood & Berry (1973) distillation column, Eq. (20): (yT, yB) from (R, S), Ts = 1 min."""
    return FOPTDModel(
        gain=[[12.8, -18.9], [6.6, -19.4]],
        time_constant=[[16.7, 21.0], [10.9, 14.4]],
        delay=[[1.0, 3.0], [7.0, 3.0]],
        sample_time=1.0,
        input_names=("R", "S"),
        output_names=("yT", "yB"),
    )


def wood_berry_disturbance() -> FOPTDModel:
    """The feed-flow disturbance block of Eq. (20): (yT, yB) from F, Ts = 1 min."""
    return FOPTDModel(
        gain=[[-3.8], [4.9]],
        time_constant=[[14.9], [13.2]],
        delay=[[8.0], [3.0]],
        sample_time=1.0,
        input_names=("F",),
        output_names=("yT", "yB"),
    )
