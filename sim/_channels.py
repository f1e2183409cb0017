"""Channel types of a model matrix: parametric transfer functions, general LTI and step-response channels.

Each channel is one input–output transfer function ``G(s) e^{-θs}``, frozen and
validated on construction:

=====================  ==========================================================
``FOPTD``              ``K / (T s + 1)``
``SOPTD``              ``K / ((T s + 1)(T2 s + 1))``
``Underdamped``        ``K ωn² / (s² + 2 ζ ωn s + ωn²)``
``LeadLag``            ``K (Tn s + 1) / ((T s + 1)(T2 s + 1))``, ``T2 = 0``: one lag;
                       ``Tn < 0``: inverse response (a right-half-plane zero)
``Integrating``        ``K / s``
``IntegratingLag``     ``K / (s (T s + 1))``
``LTI``                any proper SISO state space, continuous or discrete
``StepResponse``       step-response coefficients ``s_1 .. s_N`` (non-parametric)
=====================  ==========================================================

Delays ``θ`` are in the model's time unit; the model matrix checks that they
are whole samples.  :meth:`perturbed` applies relative parameter changes
(``0.2`` = +20 %), the model matrix's own ``perturbed`` also shifts delays.
Errors name the field; the model matrix adds the channel's name ``p{i}{j}``.
"""

from __future__ import annotations

from ._channel_base import Channel
from ._nonparametric import LTI, StepResponse
from ._parametric import FOPTD, SOPTD, Integrating, IntegratingLag, LeadLag, Underdamped

__all__ = [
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
]

CHANNEL_KINDS: dict[str, type[Channel]] = {
    c.kind: c for c in (FOPTD, SOPTD, Underdamped, LeadLag, Integrating, IntegratingLag, LTI, StepResponse)
}
