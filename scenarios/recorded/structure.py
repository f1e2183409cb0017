"""Refits of each channel in its own structure (second order, lead-lag, integrating) for ``mpm diagnose``.

:func:`diagnose.refit_structure` takes the structure as a callable; here that
callable is the simulator's channel type, discretised exactly, so a refit of a
second-order channel is a second-order fit and a change of its second time
constant or of an inverse response's zero is read as such.  Step-response and
general state-space channels have no parameters to refit: their changes are
read from the FOPTD refit (the best low-order description).
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np

from mpm_testbed import diagnose, sim

__all__ = ["PARAMETRIC", "structure_refits"]

# channel kinds refitted in their own structure; lower bounds keep each parameter possible
PARAMETRIC = ("soptd", "underdamped", "lead_lag", "integrating", "integrating_lag")
_LOWER = {"time_constant": 1e-3, "time_constant2": 1e-3, "natural_frequency": 1e-4, "damping": 1e-3}
_DELAY_SEARCH = 3  # whole samples either side of the model's delay


def _markov_fn(cls: type, names: tuple[str, ...], ts: float):
    def markov(p: np.ndarray, d: int, n: int) -> np.ndarray:
        return cls(**dict(zip(names, p.tolist(), strict=True)), delay=d * ts).discrete(ts).markov(n)

    return markov


def _refit_one(ch: Any, h: np.ndarray, se: np.ndarray | None, ts: float) -> diagnose.StructureFit:
    cls = type(ch)
    names = tuple(f.name for f in fields(cls) if f.name != "delay")
    x0 = np.array([getattr(ch, f) for f in names], dtype=float)
    lower = [_LOWER.get(f, -np.inf) for f in names]
    d0 = ch.delay_samples(ts)
    delays = range(max(0, d0 - _DELAY_SEARCH), d0 + _DELAY_SEARCH + 1)
    if "time_constant2" in names and getattr(ch, "time_constant2", 1.0) == 0:
        keep = [k for k, f in enumerate(names) if f != "time_constant2"]  # a one-lag lead-lag keeps T2 = 0
        names, x0, lower = tuple(names[k] for k in keep), x0[keep], [lower[k] for k in keep]
    fn = _markov_fn(cls, names, ts)
    return diagnose.refit_structure(h, fn, x0, names=names, lower=lower, delays=delays, stderr=se)


def structure_refits(
    model: sim.ChannelModel, h: np.ndarray, stderr: np.ndarray | None, reference: dict | None = None
) -> dict[str, dict[str, Any]]:
    """Per parametric channel ``{"kind", "fit", "change"}`` of ``h`` ``(lags, outputs, inputs)``.

    ``change`` is relative to ``reference`` (another record's refits, e.g. the baseline's) when
    given, else to the model's own parameters.
    """
    ts = model.sample_time
    out: dict[str, dict[str, Any]] = {}
    for i in range(model.n_outputs):
        for j in range(model.n_inputs):
            ch = model.channel(i, j)
            if ch is None or ch.kind not in PARAMETRIC or not model.active[i, j]:
                continue
            name = sim.channel_name(i, j)
            se = None if stderr is None else stderr[:, i, j]
            fit = _refit_one(ch, h[:, i, j], se, ts)
            if reference is not None and name in reference:
                ref = reference[name]["fit"]
                base = [ref[n] for n in fit.names]
                d_ref = int(ref["delay"])
            else:
                base = [getattr(ch, n) for n in fit.names]
                d_ref = ch.delay_samples(ts)
            out[name] = {"kind": ch.kind, "fit": fit.as_dict(), "change": fit.relative_to(base, d_ref)}
    return out
