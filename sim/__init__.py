"""Discrete-time MIMO FOPTD plants, excitation signals and the closed loop."""

from ._closed_loop import ClosedLoopResult, Controller, LinearLaw, closed_loop
from .errors import ModelError, SignalError, SimError
from .foptd import FOPTDModel, channel_name
from .models import wood_berry, wood_berry_disturbance
from .plant import Plant, realise
from .signals import piecewise_constant, prbs, random_steps, white

__all__ = [
    "FOPTDModel",
    "Plant",
    "realise",
    "channel_name",
    "closed_loop",
    "ClosedLoopResult",
    "Controller",
    "LinearLaw",
    "random_steps",
    "piecewise_constant",
    "prbs",
    "white",
    "wood_berry",
    "wood_berry_disturbance",
    "SimError",
    "ModelError",
    "SignalError",
]
