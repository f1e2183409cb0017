"""Parameter changes: the one type for maintenance tolerances and Monte Carlo truth.

A user states what matters as parameter changes ("10 % gain, 25 % time
constant, one sample of delay").  The same three numbers serve twice: as the
*tolerance* of a diagnosis (``[diagnosis] tolerance``, mapped into signature
space by :meth:`diagnose.Tolerance.from_model`) and as the *truth* of a Monte
Carlo study (which injected changes a run is expected to report, ``mpm
montecarlo --truth``).  The defaults are those of
:meth:`diagnose.Tolerance.from_model`, read from its signature, so they are
stated in one place; the reasons for them are in its Notes.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mpm_testbed import diagnose, sim

from .checks import Check, Number, Whole, check_table

__all__ = ["ParameterChange"]

_DEFAULT = {
    name: p.default
    for name, p in inspect.signature(diagnose.Tolerance.from_model).parameters.items()
    if name in ("gain", "time_constant", "delay")
}

# Declared once: a relative change in (0, 1) (the model perturbed by -change must stay a model) and a
# whole number of samples.
_CHECKS: dict[str, Check] = {
    "gain": Number(low=0.0, high=1.0, low_open=True, high_open=True, hint="0.1 = 10 %"),
    "time_constant": Number(low=0.0, high=1.0, low_open=True, high_open=True, hint="0.1 = 10 %"),
    "delay": Whole(low=1, unit="of samples"),
}


def _has(model: sim.ChannelModel, parameter: str) -> np.ndarray:
    """``(outputs, inputs)`` bool: present channels whose type has ``parameter``."""
    return np.array(
        [[k != "" and parameter in sim.CHANNEL_KINDS[k].parameters for k in r] for r in model.kinds]
    )


def _channel_perturbed(model: sim.ChannelModel, spec: ParameterChange, lags: int) -> dict[str, Any]:
    """As :meth:`ParameterChange.perturbed_markov`, per channel type.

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
class ParameterChange:
    """The smallest change of each FOPTD parameter that matters.

    Parameters
    ----------
    gain : float
        Relative gain change in (0, 1) (default 0.10 = 10 %).
    time_constant : float
        Relative time-constant change in (0, 1) (default 0.25 = 25 %).
    delay : int
        Whole samples of delay change, >= 1 (default 1: any change).

    Examples
    --------
    >>> from mpm_testbed import sim
    >>> change = ParameterChange(gain=0.05)
    >>> change.as_dict()
    {'gain': 0.05, 'time_constant': 0.25, 'delay': 1}
    >>> tol = change.tolerance(sim.wood_berry(), 80)  # bounds in signature space
    >>> round(float(tol.alpha_hi[0, 0]), 6)
    0.05
    """

    gain: float = _DEFAULT["gain"]
    time_constant: float = _DEFAULT["time_constant"]
    delay: int = _DEFAULT["delay"]

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _CHECKS[f.name](f.name, getattr(self, f.name)))

    @classmethod
    def from_dict(cls, table: Mapping[str, Any], *, where: str = "tolerance") -> ParameterChange:
        """From ``{"gain": 0.1, ...}`` (missing keys take the defaults); errors start with ``where``."""
        return cls(**check_table(where, table, _CHECKS))

    def as_dict(self) -> dict[str, float | int]:
        """``{"gain": ..., "time_constant": ..., "delay": ...}``."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def replace(self, overrides: Mapping[str, Any], *, where: str = "tolerance") -> ParameterChange:
        """A copy with some of the three values replaced (checked as :meth:`from_dict` checks)."""
        return ParameterChange.from_dict({**self.as_dict(), **overrides}, where=where)

    def tolerance(self, model: diagnose.PerturbableModel, lags: int) -> diagnose.Tolerance:
        """These changes as signature-space bounds of ``model`` (:meth:`diagnose.Tolerance.from_model`;
        a :class:`sim.ChannelModel` per channel type, see :meth:`mapped`)."""
        if isinstance(model, sim.ChannelModel):
            return self.mapped(model, lags)
        return diagnose.Tolerance.from_model(
            model, lags, gain=self.gain, time_constant=self.time_constant, delay=self.delay
        )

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
            dc_hi=None if tol.dc_hi is None else np.where(same, np.inf, tol.dc_hi),
            dc_lo=None if tol.dc_lo is None else np.where(same, -np.inf, tol.dc_lo),
        )
