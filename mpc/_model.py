"""What the MPC accepts as its control model: any :class:`sim.Model`, or a python-control system."""

from __future__ import annotations

from typing import Any

import numpy as np

from mpm_testbed.sim import FOPTDModel, Model, ModelError, from_control
from mpm_testbed.sim._model import active_channels, integrating_channels

from .errors import MPCSettingsError

__all__ = ["control_model", "active_channels", "integrating_outputs"]


def control_model(model: Any) -> Model:
    """``model`` as a :class:`sim.Model`; a discrete ``control`` system goes through :func:`sim.from_control`.

    Raises
    ------
    MPCSettingsError
        Not a model, or a control system without a sample time (continuous or ``dt = True``).
    """
    if isinstance(model, FOPTDModel):
        return model
    if type(model).__module__.startswith("control") and hasattr(model, "dt"):
        if model.dt is None or model.dt is True or model.dt == 0:
            raise MPCSettingsError(
                "model: this control system has no sample time; convert it with"
                " sim.from_control(sys, sample_time=..., delay_samples=...) and pass the result"
            )
        try:
            return from_control(model)
        except ModelError as exc:
            raise MPCSettingsError(f"model: {exc}") from None
    if isinstance(model, Model):
        return model
    raise MPCSettingsError(
        f"model: expected a sim.FOPTDModel, got {type(model).__name__}"
        " (a sim.ChannelModel or a discrete control.TransferFunction/StateSpace also works)"
    )


def integrating_outputs(model: Model) -> np.ndarray:
    """Indices of the outputs with at least one integrating channel (they get a ramp disturbance model)."""
    return np.flatnonzero(np.any(integrating_channels(model) & active_channels(model), axis=1))
