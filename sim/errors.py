"""Exceptions raised by :mod:`sim`.

Every error a user can trigger is a :class:`SimError`, which is also a
:class:`ValueError`, so callers can catch either.
"""

from __future__ import annotations

__all__ = ["SimError", "ModelError", "SignalError"]


class SimError(ValueError):
    """Base class of the simulator's user-facing errors."""


class ModelError(SimError):
    """An FOPTD model (or a perturbation of one) is malformed."""


class SignalError(SimError):
    """A signal (setpoint schedule, disturbance, noise, input record) is malformed."""
