"""Exceptions raised by :mod:`scenarios`."""

from __future__ import annotations

__all__ = ["FLOATING_POINT_WARNINGS", "ScenarioError"]


class ScenarioError(ValueError):
    """A scenario file (or a CLI argument) is malformed; the message names the file and key."""


# numpy's floating-point warnings ("overflow encountered in matmul", "invalid value encountered in
# cast"): inf or NaN out of arithmetic means an input was too large or not a number.  The CLI and each
# Monte Carlo run turn them into errors (a one-line refusal, a failed run), never a printed page.
FLOATING_POINT_WARNINGS = r"(overflow|invalid value|divide by zero) encountered"
