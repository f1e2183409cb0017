"""Channel names: the one formatter and the one parser of the names every file and table uses.

A channel is the path from input ``j`` to output ``i`` (0-based in code).  Its name keeps the
paper's ``p{i}{j}`` with 1-based indices while both are below 10 (``p12`` is output 1, input 2)
and puts an underscore between the indices as soon as either reaches 10 (``p10_3``, ``p3_12``),
so a name never reads two ways: ``p111`` could be (1, 11) or (11, 1) and is refused.

Wherever a user names a channel, the model's tag names work as well, written
``"<input>-><output>"`` (``"R->yT"`` for p11 of the Wood–Berry column; spaces around the
arrow are ignored).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Protocol

from .errors import SimError

__all__ = ["ChannelNameError", "channel_name", "parse_channel"]

# The canonical forms only: two single digits, or two whole numbers (no leading zeros) with an
# underscore when either is >= 10.  Anything else is refused rather than guessed.
_SHORT = re.compile(r"p([1-9])([1-9])")
_LONG = re.compile(r"p([1-9][0-9]*)_([1-9][0-9]*)")
_DIGITS = re.compile(r"p([0-9]+)")
ARROW = "->"


class ChannelNameError(SimError):
    """A channel name that does not parse, or names a channel the model does not have.

    ``name`` is what was given and ``reason`` the rest of the message (why, and which names
    the model has), so a caller can say where the name came from: ``[mismatch] key 'p111': ...``.
    """

    def __init__(self, name: object, reason: str) -> None:
        super().__init__(f"channel {name!r}: {reason}")
        self.name = name
        self.reason = reason


def channel_name(i: int, j: int) -> str:
    """The name of the channel from 0-based input ``j`` to 0-based output ``i``.

    Parameters
    ----------
    i, j : int
        0-based output and input index, ``>= 0``.

    Returns
    -------
    str
        ``p{i+1}{j+1}`` while both 1-based indices are below 10, else ``p{i+1}_{j+1}``.

    Examples
    --------
    >>> channel_name(0, 1), channel_name(9, 2), channel_name(2, 11)
    ('p12', 'p10_3', 'p3_12')
    """
    a, b = int(i) + 1, int(j) + 1
    if a < 1 or b < 1:
        raise ChannelNameError((i, j), "channel indices are 0-based and must be >= 0")
    return f"p{a}{b}" if a < 10 and b < 10 else f"p{a}_{b}"


def parse_channel(
    name: str,
    shape: tuple[int, int],
    input_names: Sequence[str] | None = None,
    output_names: Sequence[str] | None = None,
) -> tuple[int, int]:
    """The 0-based ``(output, input)`` index a channel name refers to.

    Parameters
    ----------
    name : str
        A name from :func:`channel_name` (``p12``, ``p10_3``), or, with tag names given,
        ``"<input>-><output>"`` such as ``"R->yT"``.
    shape : (outputs, inputs)
        The model's size; the channel must lie inside it.
    input_names, output_names : sequence of str, optional
        The model's tag names, for the ``"<input>-><output>"`` form.

    Returns
    -------
    (i, j) : tuple of int
        0-based output and input index.

    Raises
    ------
    ChannelNameError
        One line saying why ``name`` names no channel of this model and which names do.

    Examples
    --------
    >>> parse_channel("p10_3", (12, 4))
    (9, 2)
    >>> parse_channel("S->yT", (2, 2), ["R", "S"], ["yT", "yB"])
    (0, 1)
    """
    ny, nu = int(shape[0]), int(shape[1])
    if not isinstance(name, str):
        raise ChannelNameError(name, f"expected a name such as p12, got {type(name).__name__}")
    m = _SHORT.fullmatch(name) or _LONG.fullmatch(name)
    if m is not None:
        a, b = int(m.group(1)), int(m.group(2))
        if channel_name(a - 1, b - 1) != name:  # e.g. p1_2: canonical is p12
            raise ChannelNameError(
                name, f"write it {channel_name(a - 1, b - 1)} (the underscore only when an index is >= 10)"
            )
        if a > ny or b > nu:
            why = f"output {a}" if a > ny else f"input {b}"
            raise ChannelNameError(
                name, f"{why} is out of range; {_valid(ny, nu, input_names, output_names)}"
            )
        return a - 1, b - 1
    if ARROW in name and input_names is not None and output_names is not None:
        return _parse_tags(name, ny, nu, input_names, output_names)
    raise ChannelNameError(name, f"{_hint(name, ny, nu)}{_valid(ny, nu, input_names, output_names)}")


def _parse_tags(
    name: str, ny: int, nu: int, inputs: Sequence[str], outputs: Sequence[str]
) -> tuple[int, int]:
    # Tag names may themselves contain the arrow: try every split, accept exactly one match.
    inputs, outputs = list(inputs), list(outputs)
    hits = []
    start = name.find(ARROW)
    while start >= 0:
        left, right = name[:start].strip(), name[start + len(ARROW) :].strip()
        if left in inputs and right in outputs:
            hits.append((outputs.index(right), inputs.index(left)))
        start = name.find(ARROW, start + 1)
    if len(hits) == 1:
        return hits[0]
    if hits:
        names = ", ".join(channel_name(i, j) for i, j in hits)
        raise ChannelNameError(name, f"reads as {names}; name it by its p-form instead")
    left, _, right = name.partition(ARROW)
    if left.strip() not in inputs:
        why = f"input {left.strip()!r} is not one of {_tags(inputs)}"
    else:
        why = f"output {right.strip()!r} is not one of {_tags(outputs)}"
    raise ChannelNameError(name, f"{why}; {_valid(ny, nu, inputs, outputs)}")


def _hint(name: str, ny: int, nu: int) -> str:
    m = _DIGITS.fullmatch(name)
    d = "" if m is None else m.group(1)
    if len(d) < 3 or d[0] == "0":
        return "not a channel name; "
    # p111 reads as (1, 11) or (11, 1): offer the readings that are channels of this model
    fits = [
        channel_name(int(d[:k]) - 1, int(d[k:]) - 1)
        for k in range(1, len(d))
        if d[k] != "0" and int(d[:k]) <= ny and int(d[k:]) <= nu
    ]
    guess = f" (did you mean {' or '.join(fits)}?)" if fits else ""
    return f"ambiguous, an index >= 10 needs the underscore{guess}; "


def _valid(
    ny: int, nu: int, inputs: Sequence[str] | None = None, outputs: Sequence[str] | None = None
) -> str:
    tags = ""
    if inputs is not None and outputs is not None:
        tags = f", or tag names '<input>-><output>' such as '{inputs[0]}->{outputs[0]}'"
    return (
        f"this {ny}x{nu} model's channels are p{{output}}{{input}} with output 1..{ny}, input 1..{nu}"
        f" and an underscore when either is >= 10 (e.g. {channel_name(ny - 1, nu - 1)}){tags}"
    )


def _tags(names: Sequence[str]) -> str:
    shown = ", ".join(repr(n) for n in list(names)[:6])
    return f"[{shown}{', ...' if len(names) > 6 else ''}]"


class _Named(Protocol):
    @property
    def shape(self) -> tuple[int, int]: ...
    @property
    def input_names(self) -> tuple[str, ...]: ...
    @property
    def output_names(self) -> tuple[str, ...]: ...


class NamedChannels:
    """Channel names of a model with ``shape``, ``input_names`` and ``output_names`` (a mixin)."""

    @property
    def channels(self: _Named) -> list[str]:
        """Channel names (:func:`~mpm_testbed.sim.channel_name`) in row-major order (output-major)."""
        ny, nu = self.shape
        return [channel_name(i, j) for i in range(ny) for j in range(nu)]

    def channel_index(self: _Named, name: str) -> tuple[int, int]:
        """The 0-based ``(output, input)`` of a channel named ``p12``, ``p10_3`` or ``"R->yT"``.

        Raises :class:`~mpm_testbed.sim.ChannelNameError` (a ``ValueError``) naming the valid
        range when ``name`` is no channel of this model; see :func:`~mpm_testbed.sim.parse_channel`.
        """
        return parse_channel(name, self.shape, self.input_names, self.output_names)
