"""The one protocol every model matrix meets, and the questions asked of any model.

:class:`Model` is the interface shared by :class:`sim.FOPTDModel` and
:class:`sim.ChannelModel`, so the plant, the closed loop and the MPC take either.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from ._channel_model import ChannelModel
from .errors import ModelError
from .foptd import FOPTDModel

__all__ = ["Model", "as_model", "active_channels", "integrating_channels"]


@runtime_checkable
class Model(Protocol):
    """What the plant, the closed loop and the MPC need from a model matrix.

    Met by :class:`sim.FOPTDModel` and :class:`ChannelModel`.  ``y[k]``
    depends on ``u[0..k-1]`` only; arrays are shaped as in the README.  Both
    classes also have ``perturbed(...)``, whose parameters depend on the channel
    types, so it is not part of the protocol.
    """

    @property
    def sample_time(self) -> float: ...
    @property
    def input_names(self) -> tuple[str, ...]: ...
    @property
    def output_names(self) -> tuple[str, ...]: ...
    @property
    def shape(self) -> tuple[int, int]: ...
    @property
    def n_inputs(self) -> int: ...
    @property
    def n_outputs(self) -> int: ...
    @property
    def channels(self) -> list[str]: ...
    @property
    def delay_samples(self) -> np.ndarray: ...
    @property
    def steady_state_gain(self) -> np.ndarray: ...
    def markov(self, lags: int) -> np.ndarray: ...
    def step_response(self, lags: int) -> np.ndarray: ...
    def simulate(self, u) -> np.ndarray: ...
    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]: ...


def as_model(name: str, model: Any, error: type[Exception] = ModelError) -> Model:
    """``model`` if it meets :class:`Model`, else ``error`` naming the argument and the fix."""
    if isinstance(model, FOPTDModel | ChannelModel) or isinstance(model, Model):
        return model
    hint = "; convert it with sim.from_control" if type(model).__module__.startswith("control") else ""
    raise error(f"{name}: expected an FOPTDModel, got {type(model).__name__} (or a sim.ChannelModel){hint}")


def active_channels(model: Model) -> np.ndarray:
    """``(outputs, inputs)`` bool: which channels are present (nonzero)."""
    if isinstance(model, FOPTDModel):
        return model.gain != 0
    if isinstance(model, ChannelModel):
        return model.active
    h = model.markov(int(np.max(model.delay_samples, initial=0)) + 2)
    return np.any(h != 0, axis=0)


def integrating_channels(model: Model) -> np.ndarray:
    """``(outputs, inputs)`` bool: channels whose step response grows without bound."""
    if isinstance(model, ChannelModel):
        return model.integrating
    return ~np.isfinite(np.asarray(model.steady_state_gain, dtype=float))
