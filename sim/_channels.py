"""Channel types of a model matrix: parametric transfer functions, general LTI and step-response channels.

Each channel is one input–output transfer function ``G(s) e^{-θs}``, frozen and
validated on construction:

=====================  ==========================================================
``FOPTD``              ``K / (T s + 1)``
``SOPTD``              ``K / ((T s + 1)(T2 s + 1))``
``Underdamped``        ``K ωn² / (s² + 2 ζ ωn s + ωn²)``
``LeadLag``            ``K (Tn s + 1) / ((T s + 1)(T2 s + 1))``, ``T2 = 0``: one lag;
                       ``Tn < 0``: inverse response (a right-half-plane zero)
``Integrating``        ``K / s``
``IntegratingLag``     ``K / (s (T s + 1))``
``LTI``                any proper SISO state space, continuous or discrete
``StepResponse``       step-response coefficients ``s_1 .. s_N`` (non-parametric)
=====================  ==========================================================

Delays ``θ`` are in the model's time unit; the model matrix checks that they
are whole samples.  :meth:`perturbed` applies relative parameter changes
(``0.2`` = +20 %), the model matrix's own ``perturbed`` also shifts delays.
Errors name the field; the model matrix adds the channel's name ``p{i}{j}``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar

import numpy as np

from ._discrete import Discrete, tf_to_ss, zoh
from ._validate import show
from .errors import ModelError

__all__ = [
    "Channel",
    "FOPTD",
    "SOPTD",
    "Underdamped",
    "LeadLag",
    "Integrating",
    "IntegratingLag",
    "LTI",
    "StepResponse",
    "CHANNEL_KINDS",
]

_WHOLE_TOL = 1e-9  # as sim.foptd: delays must be whole samples to this relative precision


def _number(kind: str, name: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> float:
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
            r = _number(self.kind, f"{name} change", rel)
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


class _Rational(Channel):
    """A parametric channel given by its continuous transfer function ``num(s)/den(s)``."""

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

    def __post_init__(self) -> None:
        _set(self, gain=_number(self.kind, "gain", self.gain))
        _set(self, time_constant=_number(self.kind, "time_constant", self.time_constant, positive=True))
        _set(self, delay=_number(self.kind, "delay", self.delay, nonnegative=True))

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

    def __post_init__(self) -> None:
        _set(self, gain=_number(self.kind, "gain", self.gain))
        _set(self, time_constant=_number(self.kind, "time_constant", self.time_constant, positive=True))
        _set(self, time_constant2=_number(self.kind, "time_constant2", self.time_constant2, positive=True))
        _set(self, delay=_number(self.kind, "delay", self.delay, nonnegative=True))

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

    def __post_init__(self) -> None:
        _set(self, gain=_number(self.kind, "gain", self.gain))
        wn = _number(self.kind, "natural_frequency", self.natural_frequency, positive=True)
        _set(self, natural_frequency=wn)
        _set(self, damping=_number(self.kind, "damping", self.damping, positive=True))
        _set(self, delay=_number(self.kind, "delay", self.delay, nonnegative=True))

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

    def __post_init__(self) -> None:
        _set(self, gain=_number(self.kind, "gain", self.gain))
        _set(self, lead=_number(self.kind, "lead", self.lead))
        _set(self, time_constant=_number(self.kind, "time_constant", self.time_constant, positive=True))
        t2 = _number(self.kind, "time_constant2", self.time_constant2, nonnegative=True)
        _set(self, time_constant2=t2)
        _set(self, delay=_number(self.kind, "delay", self.delay, nonnegative=True))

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

    def __post_init__(self) -> None:
        _set(self, gain=_number(self.kind, "gain", self.gain))
        _set(self, delay=_number(self.kind, "delay", self.delay, nonnegative=True))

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

    def __post_init__(self) -> None:
        _set(self, gain=_number(self.kind, "gain", self.gain))
        _set(self, time_constant=_number(self.kind, "time_constant", self.time_constant, positive=True))
        _set(self, delay=_number(self.kind, "delay", self.delay, nonnegative=True))

    def tf(self):
        return np.array([self.gain]), np.array([self.time_constant, 1.0, 0.0])


@dataclass(frozen=True, eq=False)
class LTI(Channel):
    """Any proper SISO channel as a state space ``(a, b, c, d)``, continuous or discrete.

    Parameters
    ----------
    a : (n, n) array_like
    b, c : (n,) array_like
    d : float
        Direct feed-through.  Continuous: allowed (sampled just before the input
        moves, as :class:`LeadLag`).  Discrete: must be 0, since ``y_k`` is
        measured before ``u_k`` is chosen.
    delay : float
        Dead time in time units (whole samples of the model).
    dt : float or None
        None for a continuous channel, else its sample time, which must equal the model's.
    """

    a: Any
    b: Any
    c: Any
    d: float = 0.0
    delay: float = 0.0
    dt: float | None = None
    kind: ClassVar[str] = "lti"
    parameters: ClassVar[tuple[str, ...]] = ("gain",)

    def __post_init__(self) -> None:
        try:
            a = np.array(self.a, dtype=float)
            b = np.array(self.b, dtype=float).reshape(-1)
            c = np.array(self.c, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ModelError("lti: a, b, c must be numeric arrays") from None
        if a.size == 0:
            a = np.zeros((0, 0))
        n = a.shape[0]
        if a.shape != (n, n) or b.shape != (n,) or c.shape != (n,):
            raise ModelError(
                f"lti: shapes a {a.shape}, b {b.shape}, c {c.shape} do not fit; give a (n, n), b (n,), c (n,)"
            )
        for name, v in (("a", a), ("b", b), ("c", c)):
            if not np.all(np.isfinite(v)):
                raise ModelError(f"lti.{name} has non-finite entries; all must be finite")
            v.setflags(write=False)
        _set(self, a=a, b=b, c=c, d=_number(self.kind, "d", self.d))
        _set(self, delay=_number(self.kind, "delay", self.delay, nonnegative=True))
        if self.dt is not None:
            dt = _number(self.kind, "dt", self.dt, positive=True)
            _set(self, dt=dt)
            if self.d != 0:
                raise ModelError(
                    f"lti: discrete direct feed-through d = {self.d:g}; y_k is measured before u_k is"
                    " chosen, so give d = 0 (add one sample of delay to a channel that responds at once)"
                )

    def perturbed(self, **changes: float) -> Channel:
        """A relative ``gain`` change scales ``c`` and ``d`` (a state space has no other named parameter)."""
        for name in changes:
            if name != "gain":
                raise ModelError(f"lti has no parameter {name!r}; its only parameter is gain")
        g = 1.0 + _number(self.kind, "gain change", changes.get("gain", 0.0))
        return self if g == 1.0 else replace(self, c=self.c * g, d=self.d * g)

    def discrete(self, ts: float) -> Discrete:
        d = self.delay_samples(ts)
        if self.dt is None:
            return zoh(self.a, self.b, self.c, self.d, ts, d)
        if abs(self.dt - ts) > 1e-12 * ts:
            raise ModelError(
                f"lti: discrete with dt = {self.dt:g}, the model's sample_time is {ts:g}; they must be equal"
            )
        return Discrete(delay=d, a=self.a, b=self.b, c=self.c, taps=np.zeros(0))

    @property
    def _dc(self) -> tuple[float, bool]:
        n = self.a.shape[0]
        m = -self.a if self.dt is None else np.eye(n) - self.a
        if n and abs(np.linalg.det(m)) < 1e-12 * max(1.0, np.abs(m).max()) ** n:
            return math.nan, True
        return float(self.d + (self.c @ np.linalg.solve(m, self.b) if n else 0.0)), False

    @property
    def integrating(self) -> bool:
        return self._dc[1]

    @property
    def steady_state_gain(self) -> float:
        g, integ = self._dc
        if not integ:
            return g
        far = self.discrete(self.dt or 1.0).markov(self.delay_samples(self.dt or 1.0) + 2000)[-1]
        return math.copysign(math.inf, far) if far else math.nan

    @property
    def is_zero(self) -> bool:
        """True when ``d = 0`` and ``c a^k b = 0`` for k < n (then for every k: Cayley–Hamilton)."""
        if self.d != 0:
            return False
        v, scale = self.b, max(1.0, np.abs(self.a).max(initial=0.0))
        tol = 1e-14 * max(np.abs(self.b).max(initial=0.0), 1e-300) * np.abs(self.c).max(initial=0.0)
        for _ in range(self.a.shape[0]):
            if abs(self.c @ v) > tol:
                return False
            v = (self.a @ v) / scale
        return True

    def shifted(self, samples: int, ts: float) -> Channel:
        new = self.delay_samples(ts) + int(samples)
        if new < 0:
            raise ModelError(f"delay change of {samples:+d} samples makes the delay {new}; it must be >= 0")
        return replace(self, delay=new * ts)

    def describe(self) -> str:
        kind = "continuous" if self.dt is None else f"discrete dt={self.dt:g}"
        return f"lti({self.a.shape[0]} states, {kind}, delay={self.delay:g})"


@dataclass(frozen=True, eq=False)
class StepResponse(Channel):
    """A non-parametric channel: step-response coefficients ``s_1 .. s_N`` at the model's sample time.

    ``s[k-1]`` is the output ``k`` samples after a unit input step (leading zeros
    are the dead time).  After ``s_N`` the response is held: the channel has
    settled (Markov parameters beyond N are 0), as a DMC model assumes.

    Parameters
    ----------
    step : (N,) array_like
        Finite coefficients, N >= 1.
    """

    step: Any
    kind: ClassVar[str] = "step_response"
    parameters: ClassVar[tuple[str, ...]] = ("gain", "time_constant")

    def __post_init__(self) -> None:
        try:
            s = np.array(self.step, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ModelError(f"step_response: expected numeric coefficients, got {show(self.step)}") from None
        if s.size == 0:
            raise ModelError("step_response: no coefficients; give at least one")
        if not np.all(np.isfinite(s)):
            k = int(np.argwhere(~np.isfinite(s))[0, 0])
            raise ModelError(
                f"step_response: coefficient s_{k + 1} = {s[k]}; every coefficient must be finite"
            )
        s.setflags(write=False)
        _set(self, step=s)

    @classmethod
    def from_impulse(cls, h) -> StepResponse:
        """From impulse-response (Markov) coefficients ``h_1 .. h_N``: ``s_k = Σ_{m<=k} h_m``."""
        try:
            a = np.array(h, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise ModelError(f"step_response: expected numeric coefficients, got {show(h)}") from None
        return cls(np.cumsum(a))

    @property
    def impulse(self) -> np.ndarray:
        """Markov parameters ``h_k = s_k - s_{k-1}`` (``s_0 = 0``), shape ``(N,)``."""
        return np.diff(self.step, prepend=0.0)

    @property
    def gain(self) -> float:
        return float(self.step[-1])

    @property
    def is_zero(self) -> bool:
        return not np.any(self.step)

    @property
    def steady_state_gain(self) -> float:
        return float(self.step[-1])

    def delay_samples(self, ts: float) -> int:
        nz = np.flatnonzero(self.step)
        return int(nz[0]) if nz.size else 0

    def discrete(self, ts: float) -> Discrete:
        h = self.impulse
        return Discrete(
            delay=self.delay_samples(ts), a=np.zeros((0, 0)), b=np.zeros(0), c=np.zeros(0), taps=h
        )

    def shifted(self, samples: int, ts: float) -> Channel:
        k = int(samples)
        d = self.delay_samples(ts)
        if d + k < 0:
            raise ModelError(f"delay change of {k:+d} samples makes the delay {d + k}; it must be >= 0")
        s = np.concatenate([np.zeros(k), self.step]) if k >= 0 else self.step[-k:]
        return StepResponse(s)

    def perturbed(self, **changes: float) -> Channel:
        """Relative ``gain`` (scales every coefficient) and ``time_constant`` (stretches the time axis
        after the dead time by ``1 + change``, linear interpolation, N kept)."""
        ch = {k: _number(self.kind, f"{k} change", v) for k, v in changes.items()}
        for name in ch:
            if name not in self.parameters:
                raise ModelError(
                    f"{self.kind} has no parameter {name!r}; its parameters are {', '.join(self.parameters)}"
                )
        s = self.step
        stretch = 1.0 + ch.get("time_constant", 0.0)
        if stretch <= 0:
            raise ModelError(
                f"{self.kind}: time_constant change {stretch - 1:+.0%} would make the time axis <= 0;"
                " relative changes must be > -100 %"
            )
        if stretch != 1.0:
            d = self.delay_samples(1.0)
            t = np.arange(s.size + 1, dtype=float) - d  # samples after the dead time; s_0 = 0 at t = -d
            full = np.concatenate([[0.0], s])
            src = np.clip(t / stretch, 0.0, None) + d
            s = np.where(t > 0, np.interp(src, np.arange(s.size + 1), full), full)[1:]
        return StepResponse(s * (1.0 + ch.get("gain", 0.0)))

    def describe(self) -> str:
        return f"step_response(N={self.step.size}, final={self.step[-1]:g})"


CHANNEL_KINDS: dict[str, type[Channel]] = {
    c.kind: c for c in (FOPTD, SOPTD, Underdamped, LeadLag, Integrating, IntegratingLag, LTI, StepResponse)
}


def _set(obj: object, **values: Any) -> None:
    for k, v in values.items():
        object.__setattr__(obj, k, v)
