"""Exceptions raised by :mod:`mpc`.

User mistakes (bad settings, settings that do not fit the model, malformed
measurements or setpoints) raise an :class:`MPCError`, which is also a
:class:`ValueError`, as every user mistake in this project is.  A QP backend
that fails to set up raises :class:`SolverError`, a :class:`RuntimeError`: it
is not the caller's input that is wrong.  A single QP that does not solve
never raises: the controller falls back to a safe move and counts it.
"""

from __future__ import annotations

__all__ = ["MPCError", "MPCSettingsError", "SignalError", "SolverError"]


class MPCError(ValueError):
    """Base class of the controller's user-facing errors (bad settings or signals)."""


class MPCSettingsError(MPCError):
    """An MPC setting is malformed or does not fit the control model."""


class SignalError(MPCError):
    """A measurement or setpoint handed to :meth:`mpc.MPC.step` is malformed."""


class SolverError(RuntimeError):
    """A QP backend failed to set up (a solver failure, not a user mistake)."""
