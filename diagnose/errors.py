"""Exceptions raised by :mod:`diagnose`.

Every mistake a caller can make (wrong shape, NaN, bad or unknown setting) is a
:class:`DiagnoseError`, which is also a :class:`ValueError`.
"""

from __future__ import annotations

__all__ = ["DiagnoseError"]


class DiagnoseError(ValueError):
    """Bad input to the mismatch diagnosis; the message names the field, the value and the fix."""
