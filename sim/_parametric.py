"""Parametric channels: transfer functions ``G(s) e^{-θs}`` given by a few physical parameters."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import ClassVar

import numpy as np

from ._channel_base import Channel, number, set_fields
from ._discrete import Discrete, tf_to_ss, zoh

__all__ = ["FOPTD", "SOPTD", "Integrating", "IntegratingLag", "LeadLag", "Underdamped"]


class _Rational(Channel):
    """A parametric channel given by its continuous transfer function ``num(s)/den(s)``.

    Every field is a finite number, checked in declaration order; ``bounds`` names the
    fields that must also be ``"positive"`` or ``"nonnegative"``.
    """

    bounds: ClassVar[dict[str, str]] = {}

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]  # every subclass is a dataclass
            rule = self.bounds.get(f.name, "")
            value = number(
                self.kind,
                f.name,
                getattr(self, f.name),
                positive=rule == "positive",
                nonnegative=rule == "nonnegative",
            )
            set_fields(self, **{f.name: value})

    def tf(self) -> tuple[np.ndarray, np.ndarray]:
        """Continuous ``(num, den)`` polynomial coefficients, highest power first."""
        raise NotImplementedError

    def discrete(self, ts: float) -> Discrete:
        num, den = self.tf()
        a, b, c, d = tf_to_ss(num, den)
        return zoh(a, b, c, d, ts, self.delay_samples(ts))

    @property
    def steady_state_gain(self) -> float:
        num, den = self.tf()
        if den[-1] == 0:
            return math.copysign(math.inf, self.gain) if self.gain else 0.0  # type: ignore[attr-defined]
        return float(num[-1] / den[-1])

    @property
    def integrating(self) -> bool:
        return bool(self.tf()[1][-1] == 0)


@dataclass(frozen=True)
class FOPTD(_Rational):
    """``K e^{-θs} / (T s + 1)``; discretised in closed form exactly as :class:`sim.FOPTDModel`."""

    gain: float
    time_constant: float
    delay: float = 0.0
    kind: ClassVar[str] = "foptd"
    parameters: ClassVar[tuple[str, ...]] = ("gain", "time_constant")
    bounds: ClassVar[dict[str, str]] = {"time_constant": "positive", "delay": "nonnegative"}

    def tf(self):
        return np.array([self.gain]), np.array([self.time_constant, 1.0])

    def discrete(self, ts: float) -> Discrete:
        a = math.exp(-ts / self.time_constant)
        d = self.delay_samples(ts)
        b = self.gain * (1.0 - a)
        return Discrete(delay=d, a=np.array([[a]]), b=np.array([b]), c=np.ones(1), taps=np.zeros(0))


@dataclass(frozen=True)
class SOPTD(_Rational):
    """``K e^{-θs} / ((T s + 1)(T2 s + 1))``: second order, overdamped (T2 = T: critically damped)."""

    gain: float
    time_constant: float
    time_constant2: float
    delay: float = 0.0
    kind: ClassVar[str] = "soptd"
    parameters: ClassVar[tuple[str, ...]] = ("gain", "time_constant", "time_constant2")
    bounds: ClassVar[dict[str, str]] = {
        "time_constant": "positive",
        "time_constant2": "positive",
        "delay": "nonnegative",
    }

    def tf(self):
        return np.array([self.gain]), np.polymul([self.time_constant, 1.0], [self.time_constant2, 1.0])


@dataclass(frozen=True)
class Underdamped(_Rational):
    """``K ωn² e^{-θs} / (s² + 2 ζ ωn s + ωn²)``: second order by natural frequency ωn and damping ζ."""

    gain: float
    natural_frequency: float
    damping: float
    delay: float = 0.0
    kind: ClassVar[str] = "underdamped"
    parameters: ClassVar[tuple[str, ...]] = ("gain", "natural_frequency", "damping")
    bounds: ClassVar[dict[str, str]] = {
        "natural_frequency": "positive",
        "damping": "positive",
        "delay": "nonnegative",
    }

    def tf(self):
        wn = self.natural_frequency
        return np.array([self.gain * wn * wn]), np.array([1.0, 2.0 * self.damping * wn, wn * wn])


@dataclass(frozen=True)
class LeadLag(_Rational):
    """``K (Tn s + 1) e^{-θs} / ((T s + 1)(T2 s + 1))``; ``lead`` = Tn < 0 gives an inverse response.

    With ``time_constant2 = 0`` (one lag) the channel has direct feed-through
    ``K Tn / T``; it is sampled just before the input moves, so that jump shows
    one sample later (see :mod:`sim._discrete`).
    """

    gain: float
    lead: float
    time_constant: float
    time_constant2: float = 0.0
    delay: float = 0.0
    kind: ClassVar[str] = "lead_lag"
    parameters: ClassVar[tuple[str, ...]] = ("gain", "lead", "time_constant", "time_constant2")
    bounds: ClassVar[dict[str, str]] = {
        "time_constant": "positive",
        "time_constant2": "nonnegative",
        "delay": "nonnegative",
    }

    def tf(self):
        den = np.array([self.time_constant, 1.0])
        if self.time_constant2 > 0:
            den = np.polymul(den, [self.time_constant2, 1.0])
        return self.gain * np.array([self.lead, 1.0]), den


@dataclass(frozen=True)
class Integrating(_Rational):
    """``K e^{-θs} / s`` (a level or inventory): the step response is a ramp of slope K."""

    gain: float
    delay: float = 0.0
    kind: ClassVar[str] = "integrating"
    parameters: ClassVar[tuple[str, ...]] = ("gain",)
    bounds: ClassVar[dict[str, str]] = {"delay": "nonnegative"}

    def tf(self):
        return np.array([self.gain]), np.array([1.0, 0.0])


@dataclass(frozen=True)
class IntegratingLag(_Rational):
    """``K e^{-θs} / (s (T s + 1))``: an integrator behind a first-order lag."""

    gain: float
    time_constant: float
    delay: float = 0.0
    kind: ClassVar[str] = "integrating_lag"
    parameters: ClassVar[tuple[str, ...]] = ("gain", "time_constant")
    bounds: ClassVar[dict[str, str]] = {"time_constant": "positive", "delay": "nonnegative"}

    def tf(self):
        return np.array([self.gain]), np.array([self.time_constant, 1.0, 0.0])
