"""Exceptions raised by :mod:`scenarios`."""

from __future__ import annotations

__all__ = ["ScenarioError"]


class ScenarioError(ValueError):
    """A scenario file (or a CLI argument) is malformed; the message names the file and key."""
