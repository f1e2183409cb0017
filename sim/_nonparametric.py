"""Non-parametric and general channels: any SISO state space, or step-response coefficients."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from ._channel_base import Channel, number, set_fields
from ._discrete import Discrete, zoh
from ._validate import show
from .errors import ModelError

__all__ = ["LTI", "StepResponse"]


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
        set_fields(self, a=a, b=b, c=c, d=number(self.kind, "d", self.d))
        set_fields(self, delay=number(self.kind, "delay", self.delay, nonnegative=True))
        if self.dt is not None:
            dt = number(self.kind, "dt", self.dt, positive=True)
            set_fields(self, dt=dt)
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
        g = 1.0 + number(self.kind, "gain change", changes.get("gain", 0.0))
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
        set_fields(self, step=s)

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
        ch = {k: number(self.kind, f"{k} change", v) for k, v in changes.items()}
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
