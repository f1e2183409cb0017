"""Argument types for the ``mpm`` sub-commands: each turns a bad value into argparse's one-line error."""

from __future__ import annotations

import argparse
from collections.abc import Callable

__all__ = ["fraction", "whole_number"]


def whole_number(minimum: int) -> Callable[[str], int]:
    """A parser for whole numbers ``>= minimum``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < minimum:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {minimum}, got {text!r}")
        return v

    return parse


def fraction(text: str) -> float:
    """A number strictly between 0 and 1."""
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not 0 < v < 1:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 1, got {text!r}")
    return v
