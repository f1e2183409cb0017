"""The channel interface every channel type implements, and the checks its fields share."""

from __future__ import annotations

import math
from dataclasses import fields, replace
from typing import Any, ClassVar

from ._discrete import Discrete
from ._validate import show
from .errors import ModelError

__all__ = ["Channel", "number", "set_fields", "whole_samples"]

_WHOLE_TOL = 1e-9  # as sim.foptd: delays must be whole samples to this relative precision


def number(kind: str, name: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> float:
    """``value`` as a finite float, or a :class:`ModelError` naming ``kind.name`` and the bound it breaks."""
    if isinstance(value, bool):
        raise ModelError(f"{kind}.{name}: expected a number, got {show(value)}")
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ModelError(f"{kind}.{name}: expected a number, got {show(value)}") from None
    if not math.isfinite(v):
        raise ModelError(f"{kind}.{name} = {v}; it must be finite")
    if positive and v <= 0:
        raise ModelError(f"{kind}.{name} = {v:g}; it must be > 0")
    if nonnegative and v < 0:
        raise ModelError(f"{kind}.{name} = {v:g}; it must be >= 0")
    return v


def whole_samples(delay: float, ts: float) -> int:
    """``delay / ts`` as a whole number of samples, or a :class:`ModelError` saying how to fix it."""
    ds = delay / ts
    whole = round(ds)
    if abs(ds - whole) > _WHOLE_TOL * max(1.0, abs(whole)):
        raise ModelError(
            f"delay = {delay:g} is not a whole number of samples (sample_time = {ts:g});"
            " use a multiple of the sample time"
        )
    return int(whole)


class Channel:
    """Base of every channel type: the interface the model matrix uses.

    Subclasses are frozen dataclasses whose fields are the parameters;
    ``parameters`` names those :meth:`perturbed` changes relatively.
    """

    kind: ClassVar[str] = "channel"
    parameters: ClassVar[tuple[str, ...]] = ()

    # ----------------------------------------------------------- interface
    def discrete(self, ts: float) -> Discrete:
        """The exact ZOH discretisation at sample time ``ts`` (delay included)."""
        raise NotImplementedError

    def delay_samples(self, ts: float) -> int:
        """The dead time in whole samples (a :class:`ModelError` when it is not whole)."""
        return whole_samples(self.delay, ts)  # type: ignore[attr-defined]

    def shifted(self, samples: int, ts: float) -> Channel:
        """The same channel with its delay changed by ``samples`` whole samples (result >= 0)."""
        new = self.delay_samples(ts) + int(samples)
        if new < 0:
            raise ModelError(f"delay change of {samples:+d} samples makes the delay {new}; it must be >= 0")
        return replace(self, delay=new * ts)  # type: ignore[type-var]

    def perturbed(self, **changes: float) -> Channel:
        """A new channel with relative parameter changes, e.g. ``perturbed(gain=0.2, lead=0.5)``.

        Raises
        ------
        ModelError
            An unknown parameter for this type, or a change that makes a parameter impossible.
        """
        new = {}
        for name, rel in changes.items():
            if name not in self.parameters:
                raise ModelError(
                    f"{self.kind} has no parameter {name!r}; its parameters are {', '.join(self.parameters)}"
                )
            r = number(self.kind, f"{name} change", rel)
            if r != 0.0:
                new[name] = getattr(self, name) * (1.0 + r)
        return replace(self, **new) if new else self  # type: ignore[type-var]

    @property
    def integrating(self) -> bool:
        """True when the step response grows without bound (a pole at s = 0)."""
        return False

    @property
    def steady_state_gain(self) -> float:
        """Final value of the unit step response; ``±inf`` (sign of the slope) for integrating channels."""
        raise NotImplementedError

    @property
    def is_zero(self) -> bool:
        """True when the channel is identically zero (treated as absent)."""
        return self.gain == 0  # type: ignore[attr-defined]

    def describe(self) -> str:
        vals = ", ".join(f"{f.name}={getattr(self, f.name):g}" for f in fields(self))  # type: ignore[arg-type]
        return f"{self.kind}({vals})"


def set_fields(obj: object, **values: Any) -> None:
    """Set fields of a frozen dataclass from its ``__post_init__`` (checked values replace raw ones)."""
    for k, v in values.items():
        object.__setattr__(obj, k, v)
