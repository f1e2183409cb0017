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

from mpm_testbed import diagnose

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
        """These changes as signature-space bounds of ``model`` (:meth:`diagnose.Tolerance.from_model`)."""
        return diagnose.Tolerance.from_model(
            model, lags, gain=self.gain, time_constant=self.time_constant, delay=self.delay
        )
