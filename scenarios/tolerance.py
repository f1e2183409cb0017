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

from mpm_testbed import sim

from .errors import ScenarioError

__all__ = ["ToleranceSpec"]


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

    def perturbed_markov(self, model: sim.FOPTDModel, lags: int) -> dict[str, Any]:
        """Markov parameters of ``model`` perturbed by exactly each tolerance, ``(lags, outputs, inputs)``."""
        return {
            "gain_up": model.perturbed(gain=self.gain).markov(lags),
            "gain_down": model.perturbed(gain=-self.gain).markov(lags),
            "tc_up": model.perturbed(time_constant=self.time_constant).markov(lags),
            "tc_down": model.perturbed(time_constant=-self.time_constant).markov(lags),
        }
