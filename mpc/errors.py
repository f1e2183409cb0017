"""Exceptions raised by :mod:`mpc`.

User mistakes (bad settings, settings that do not fit the model) raise
:class:`MPCSettingsError`, which is also a :class:`ValueError`; a QP backend
that cannot be used at all raises :class:`SolverError`.  A single QP that does
not solve never raises: the controller falls back to a safe move and counts it.
"""

from __future__ import annotations

__all__ = ["MPCError", "MPCSettingsError", "SignalError", "SolverError"]


class MPCError(Exception):
    """Base class of every error raised by :mod:`mpc`."""


class MPCSettingsError(MPCError, ValueError):
    """An MPC setting is malformed or does not fit the control model."""


class SolverError(MPCError, RuntimeError):
    """A QP backend is unavailable or failed to set up."""


class SignalError(MPCError, ValueError):
    """A measurement or setpoint handed to :meth:`mpc.MPC.step` is malformed."""
