"""Exceptions raised by :mod:`identify`.

Every error a user can trigger is an :class:`IdentifyError`, which is also a
:class:`ValueError`, so callers can catch either.
"""

from __future__ import annotations

__all__ = ["IdentifyError", "InsufficientExcitation"]


class IdentifyError(ValueError):
    """Malformed data or settings given to an estimator (shape, NaN, unknown option, bad value)."""


class InsufficientExcitation(IdentifyError):
    """The record cannot support the regression: too few setpoint changes, a constant signal,
    fewer samples than the horizons need, or a numerically rank-deficient data matrix."""
