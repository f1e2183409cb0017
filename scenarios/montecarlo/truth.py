"""The injected truth of a scenario: which verdicts a Monte Carlo run should return.

A scenario's ``[mismatch]`` table is the truth.  Which injected changes a run
must report is a :class:`~mpm_testbed.scenarios.tolerance.ParameterChange`
(the ``--truth`` of ``mpm montecarlo``), by default the maintenance tolerance
(10 % gain, 25 % time constant, one sample of delay).  With it the paper's
tables read as the paper reads them: the 20 % and 50 % gain changes, the 50 %
time-constant change and the +1-sample delay are beyond tolerance, the 2 % and
5 % ones are not.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from mpm_testbed import sim
from mpm_testbed.diagnose.verdict import delay_verdict
from mpm_testbed.sim import ChannelModel

from ..record import DYNAMICS_KINDS
from ..schema import Scenario
from ..tolerance import ParameterChange

__all__ = ["VERDICTS", "expected_conclusions", "expected_verdicts"]

VERDICTS = ("mismatch", "delay", "time_constant", "gain")
# verdict values that flag nothing: "inconclusive" says the data could not tell, which is no alarm
NO_FLAG = ("unchanged", False, "inconclusive")


def verdict_matches(got: Any, want: Any) -> bool:
    """Whether a returned verdict agrees with the truth: equal, or "inconclusive" where nothing changed
    (an honest "cannot tell" is neither a detection nor a false alarm; the rates count it apart)."""
    return bool(got == want or (want in ("unchanged", False) and got == "inconclusive"))


# A relative change this far beyond the setting still counts as at the setting (TOML 0.1 vs 0.1).
_EPS = 1e-9
_NOT_SHAPE = ("gain", "delay", "delay_samples")


def expected_verdicts(
    scenario: Scenario, truth: ParameterChange | None = None
) -> dict[str, dict[str, bool | str]]:
    """The verdicts a perfect diagnosis returns for ``scenario``, per channel.

    * delay: "increased" / "decreased" when the whole-sample shift reaches ``truth.delay``;
    * time_constant: "changed" when |Δτ/τ| >= ``truth.time_constant``;
    * gain: "undetermined" when the time constant changed (Proposition 4), else
      "increased" / "decreased" when |Δk/k| >= ``truth.gain``, else "unchanged";
    * mismatch: any of the three significant.  A channel with no significant
      change expects all "unchanged" and mismatch False.

    ``truth`` defaults to :class:`ParameterChange` ``()``, the default maintenance tolerance.

    Returns
    -------
    dict
        ``{"p11": {"mismatch": bool, "delay": str, "time_constant": str, "gain": str}, ...}``
        for the channels present in the model (nonzero gain).
    """
    s = ParameterChange() if truth is None else truth
    model = scenario.model
    ny, nu = model.shape
    dg = scenario.mismatch["gain"]
    shift = scenario.delay_shift
    if isinstance(model, ChannelModel):
        present, dynamics = model.active, np.isin(model.kinds, DYNAMICS_KINDS)
    else:
        present, dynamics = np.asarray(model.gain, dtype=float) != 0, np.zeros((ny, nu), dtype=bool)
    # every time-like or shape parameter counts against the time-constant significance
    shape = np.max([np.abs(v) for k, v in scenario.mismatch.items() if k not in _NOT_SHAPE], axis=0)
    out: dict[str, dict[str, bool | str]] = {}
    for i in range(ny):
        for j in range(nu):
            if not present[i, j]:
                continue
            delay = delay_verdict(shift[i, j], s.delay)
            tc = "unchanged"
            if shape[i, j] >= s.time_constant - _EPS:
                # a channel without a single time constant (lead-lag, underdamped, non-parametric)
                # changes its dynamics, which the time-constant verdict cannot name
                tc = "dynamics changed" if dynamics[i, j] else "changed"
            gain = "unchanged"
            if tc != "unchanged":
                gain = "undetermined"
            elif abs(dg[i, j]) >= s.gain - _EPS:
                gain = "increased" if dg[i, j] > 0 else "decreased"
            mismatch = bool(delay != "unchanged" or tc != "unchanged" or abs(dg[i, j]) >= s.gain - _EPS)
            if not mismatch:
                gain = "unchanged"
            out[sim.channel_name(i, j)] = dict(mismatch=mismatch, delay=delay, time_constant=tc, gain=gain)
    return out


def expected_conclusions(expected: Mapping[str, Mapping[str, bool | str]]) -> dict[str, list[str]]:
    """The paper-style conclusions of :func:`expected_verdicts` (as ``Diagnosis.conclusions()``)."""
    out = {}
    for name, v in expected.items():
        flagged = [
            p
            for p, on in (
                ("gain", v["gain"] in ("increased", "decreased")),
                ("time_constant", v["time_constant"] == "changed"),
                ("dynamics", v["time_constant"] == "dynamics changed"),
                ("delay", v["delay"] != "unchanged"),
            )
            if on
        ]
        if flagged:
            out[name] = flagged
    return out
