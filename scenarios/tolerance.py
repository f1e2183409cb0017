"""Maintenance tolerances, turned into η-, α- and β-space through the control model.

A user states tolerances as parameter changes ("10 % gain, 20 % time constant,
one sample of delay").  The diagnosis works on signatures, so each tolerance is
mapped through the noise-free signatures of the control model perturbed by
exactly that much, with the same lags (issue 5).  This needs the FOPTD model,
hence it lives here and not in :mod:`diagnose`, which sees arrays only.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mpm_testbed import diagnose, sim

from .errors import ScenarioError

__all__ = ["ToleranceSpec"]


def _has(model: sim.ChannelModel, parameter: str) -> np.ndarray:
    """``(outputs, inputs)`` bool: present channels whose type has ``parameter``."""
    return np.array(
        [[k != "" and parameter in sim.CHANNEL_KINDS[k].parameters for k in r] for r in model.kinds]
    )


def _channel_perturbed(model: sim.ChannelModel, spec: ToleranceSpec, lags: int) -> dict[str, Any]:
    """As :meth:`ToleranceSpec.perturbed_markov`, per channel type.

    A channel with two time constants changes each by the tolerance in turn and keeps, per
    direction, the one that moves its time-constant statistic least: the least change that
    matters, as the η bound takes the least η.
    """
    has_t2 = _has(model, "time_constant2")
    t2 = np.array([[getattr(c, "time_constant2", 0.0) if c else 0.0 for c in r] for r in model.entries]) > 0
    t2 &= has_t2
    h0 = model.markov(lags)
    out = {
        "gain_up": model.perturbed(gain=spec.gain).markov(lags),
        "gain_down": model.perturbed(gain=-spec.gain).markov(lags),
    }
    for name, t in (("tc_up", spec.time_constant), ("tc_down", -spec.time_constant)):
        first = model.perturbed(
            time_constant=np.where(_has(model, "time_constant"), t, 0.0),
            natural_frequency=np.where(model.kinds == "underdamped", 1 / (1 + t) - 1, 0.0),
        ).markov(lags)
        if np.any(t2):
            second = model.perturbed(time_constant2=np.where(t2, t, 0.0)).markov(lags)
            s1, s2 = (np.abs(_shape_statistic(h, h0)) for h in (first, second))
            first = np.where(t2 & (s2 < s1), second, first)
        out[name] = first
    return out


def _shape_statistic(h: np.ndarray, h0: np.ndarray) -> np.ndarray:
    sg = diagnose.signatures(h, h0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.nan_to_num(sg.beta / (1 + sg.alpha) / np.where(sg.h0_peak > 0, sg.h0_peak, 1.0))


@dataclass(frozen=True)
class ToleranceSpec:
    """Smallest parameter changes worth maintenance action.

    Parameters
    ----------
    gain : float
        Relative gain change (default 0.10 = 10 %).
    time_constant : float
        Relative time-constant change (default 0.25 = 25 %; see the class notes).
    delay : int
        Whole samples of delay change (default 1: any change counts).

    Notes
    -----
    The paper counts 20 % and 50 % gain changes, a 50 % time-constant change and
    one sample of delay as significant, 2 % and 5 % changes as not.  The gain
    tolerance sits at the geometric middle of 5 and 20 %.  The time-constant one
    is set by the noise of the time-constant statistic (``beta_shape``), which is
    weakest where the tables need it: with the default kernel estimator (3000
    samples, Table 3, 200 runs) p21 under a 5 % change reads 0.0044 ± 0.0051 and
    p12 under a 50 % change -0.113 ± 0.011.  At 25 % their bands (+0.028 and
    -0.059) sit 4.7 and 5.1 standard deviations away; at 20 % 3.5 and 6.2, at
    30 % 5.9 and 3.9.
    """

    gain: float = 0.10
    time_constant: float = 0.25
    delay: int = 1

    def __post_init__(self) -> None:
        for name in ("gain", "time_constant"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 1:
                raise ScenarioError(f"tolerance {name} = {v!r}; give a fraction between 0 and 1 (0.1 = 10 %)")
        if isinstance(self.delay, bool) or not isinstance(self.delay, int) or self.delay < 1:
            raise ScenarioError(f"tolerance delay = {self.delay!r}; give a whole number of samples >= 1")

    @classmethod
    def from_dict(cls, table: dict[str, Any]) -> ToleranceSpec:
        allowed = {f.name for f in fields(cls)}
        for k in table:
            if k not in allowed:
                raise ScenarioError(f"unknown key {k!r}; allowed: {', '.join(sorted(allowed))}")
        return cls(**table)

    def perturbed_markov(self, model: sim.FOPTDModel | sim.ChannelModel, lags: int) -> dict[str, Any]:
        """Markov parameters of ``model`` perturbed by exactly each tolerance, ``(lags, outputs, inputs)``.

        On a :class:`sim.ChannelModel` the time-constant tolerance changes each channel's
        ``time_constant`` (an underdamped channel's time scale ``1/natural_frequency``); a
        channel with neither (an integrator) keeps its response, see :meth:`mapped`.
        """
        if isinstance(model, sim.ChannelModel):
            return _channel_perturbed(model, self, lags)
        return {
            "gain_up": model.perturbed(gain=self.gain).markov(lags),
            "gain_down": model.perturbed(gain=-self.gain).markov(lags),
            "tc_up": model.perturbed(time_constant=self.time_constant).markov(lags),
            "tc_down": model.perturbed(time_constant=-self.time_constant).markov(lags),
        }

    def mapped(self, model: sim.FOPTDModel | sim.ChannelModel, lags: int) -> diagnose.Tolerance:
        """The tolerances in signature space through ``model`` (:meth:`diagnose.Tolerance.from_markov`).

        A channel whose response the time-constant tolerance cannot change (an
        integrator ``K/s``, whose shape has no parameter) gets no time-constant
        bound: its β test never fires.
        """
        h0 = model.markov(lags)
        pert = self.perturbed_markov(model, lags)
        same = np.all(pert["tc_up"] == h0, axis=0) & np.all(pert["tc_down"] == h0, axis=0)
        if not np.any(same & np.any(h0 != 0, axis=0)):
            return diagnose.Tolerance.from_markov(h0, delay=self.delay, **pert)
        # those channels' bounds come from the gain perturbations alone; the others from a
        # model whose shape-less channels are stood in for by a first-order response
        k = np.arange(lags, dtype=float)[:, None, None]
        stand = np.where(k >= 1, 0.9**k, 0.0)
        fake = {
            "gain_up": np.where(same, 1.1 * stand, pert["gain_up"]),
            "gain_down": np.where(same, 0.9 * stand, pert["gain_down"]),
            "tc_up": np.where(same, np.where(k >= 1, 0.92**k, 0.0), pert["tc_up"]),
            "tc_down": np.where(same, np.where(k >= 1, 0.88**k, 0.0), pert["tc_down"]),
        }
        tol = diagnose.Tolerance.from_markov(np.where(same, stand, h0), delay=self.delay, **fake)
        up, down = (diagnose.signatures(pert[n], h0) for n in ("gain_up", "gain_down"))
        return diagnose.Tolerance(
            eta=np.where(same, np.fmin(up.eta, down.eta), tol.eta),
            alpha_hi=np.where(same, np.abs(up.alpha), tol.alpha_hi),
            alpha_lo=np.where(same, -np.abs(down.alpha), tol.alpha_lo),
            beta_hi=np.where(same, np.inf, tol.beta_hi),
            beta_lo=np.where(same, -np.inf, tol.beta_lo),
            delay=tol.delay,
        )
