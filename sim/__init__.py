"""Discrete-time MIMO plants of FOPTD or mixed channel types, excitation signals and the closed loop."""

from ._channel_model import ChannelModel, from_markov
from ._channels import (
    CHANNEL_KINDS,
    FOPTD,
    LTI,
    SOPTD,
    Channel,
    Integrating,
    IntegratingLag,
    LeadLag,
    StepResponse,
    Underdamped,
)
from ._closed_loop import ClosedLoopResult, Controller, closed_loop
from ._convert import from_control, to_control, to_dlti
from ._fused_loop import LinearLaw
from ._model import Model
from .errors import ModelError, SignalError, SimError
from .foptd import FOPTDModel
from .generate import GeneratedPlant, random_plant
from .models import wood_berry, wood_berry_disturbance
from .names import ChannelNameError, channel_name, parse_channel
from .plant import Plant, realise
from .signals import piecewise_constant, prbs, random_steps, white

__all__ = [
    "FOPTDModel",
    "ChannelModel",
    "Model",
    "Channel",
    "FOPTD",
    "SOPTD",
    "Underdamped",
    "LeadLag",
    "Integrating",
    "IntegratingLag",
    "LTI",
    "StepResponse",
    "CHANNEL_KINDS",
    "from_control",
    "from_markov",
    "to_control",
    "to_dlti",
    "Plant",
    "realise",
    "channel_name",
    "parse_channel",
    "closed_loop",
    "ClosedLoopResult",
    "Controller",
    "LinearLaw",
    "random_steps",
    "piecewise_constant",
    "prbs",
    "white",
    "random_plant",
    "GeneratedPlant",
    "wood_berry",
    "wood_berry_disturbance",
    "SimError",
    "ModelError",
    "SignalError",
    "ChannelNameError",
]
