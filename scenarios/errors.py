"""Exceptions raised by :mod:`scenarios`."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["FLOATING_POINT_WARNINGS", "ScenarioError", "reading"]


class ScenarioError(ValueError):
    """A scenario file (or a CLI argument) is malformed; the message names the file and key."""


# numpy's floating-point warnings ("overflow encountered in matmul", "invalid value encountered in
# cast"): inf or NaN out of arithmetic means an input was too large or not a number.  The CLI and each
# Monte Carlo run turn them into errors (a one-line refusal, a failed run), never a printed page.
FLOATING_POINT_WARNINGS = r"(overflow|invalid value|divide by zero) encountered"


@contextmanager
def reading(path: Path, what: str) -> Iterator[None]:
    """Within the block, a file that cannot be opened is a one-line :class:`ScenarioError`.

    ``what`` names what ``path`` should be, e.g. "a .toml file", for the message of a directory.
    """
    try:
        yield
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: is a directory, expected {what}") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror})") from None
