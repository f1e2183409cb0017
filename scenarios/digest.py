"""Digests of a resolved scenario, part by part: what binds a record file or a cached floor to its inputs.

A scenario is digested *resolved* (after ``extends`` and the mismatch variant, with every
default filled in), so two files that describe the same runs have the same digest and an
edit of anything a run depends on changes it; the name and description do not count.  One
digest per part lets a refusal say what changed.  Monte Carlo record files
(:mod:`.montecarlo.study`) digest every part; the measured noise floor
(:func:`floor_parts`) only the parts its nominal records depend on.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from .schema import Scenario

__all__ = [
    "FLOOR_EXCLUDED",
    "canon",
    "code_digest",
    "digest",
    "floor_parts",
    "resolved_parts",
    "scenario_digest",
    "tool_version",
]

# parts a nominal record of the noise floor does not depend on: the plant is the control model
# (not the mismatched one), the root seed is the run's (given apart), and the diagnosis settings
# (baseline, thresholds, tolerance) apply to the floor's statistics only after it is measured
FLOOR_EXCLUDED = ("mismatch", "diagnosis", "seed")


def tool_version() -> str:
    """The installed ``mpm-testbed`` version (``0+unknown`` from a bare source tree)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("mpm-testbed")
    except PackageNotFoundError:
        return "0+unknown"


def canon(v: Any) -> Any:
    """``v`` as plain JSON values: arrays to lists, dataclasses to dicts, tuples to lists."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: canon(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, np.ndarray):
        return canon(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Mapping):
        return {str(k): canon(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [canon(x) for x in v]
    if isinstance(v, float) and not np.isfinite(v):
        return repr(v)
    return v


def _model(m) -> dict[str, Any] | None:
    if m is None:
        return None
    if not hasattr(m, "gain"):  # a sim.ChannelModel: every channel's type and parameters
        chans = [[None if c is None else {"kind": c.kind, **canon(c)} for c in row] for row in m.entries]
        keys: tuple[str, ...] = ("sample_time", "input_names", "output_names")
        return {"channels": chans, **{k: canon(getattr(m, k)) for k in keys}}
    keys = ("gain", "time_constant", "delay", "sample_time", "input_names", "output_names")
    return {k: canon(getattr(m, k)) for k in keys}


def resolved_parts(scn: Scenario) -> dict[str, Any]:
    """What a run of ``scn`` depends on, part by part, with every default filled in.

    ``excitation`` is a part only when the scenario has one, so the digests of scenarios
    without a dither are those they had before the table existed.
    """
    sig = scn.disturbance_signal
    parts: dict[str, Any] = {
        "seed": scn.seed,
        "samples": scn.samples,
        "model": _model(scn.model),
        "mismatch": canon(scn.mismatch),
        "disturbance": {
            "model": _model(scn.disturbance_model),
            "signal": None if sig is None else {"kind": sig.kind, **canon(sig.params)},
        },
        "noise": canon(scn.noise_std),
        "setpoints": {"kind": scn.setpoints.kind, **canon(scn.setpoints.params)},
        "mpc": canon(scn.mpc),
        "identification": {
            "method": scn.method,
            "lags": scn.lags,
            "options": canon(scn.identification_options),
        },
        "diagnosis": {
            "baseline": scn.baseline,
            "thresholds": canon(scn.thresholds),
            "tolerance": canon(scn.tolerance),
        },
        "null_runs": scn.null_runs,
    }
    ex = scn.excitation
    if ex is not None:
        parts["excitation"] = {"kind": ex.signal.kind, "inputs": list(ex.inputs), **canon(ex.signal.params)}
    return parts


def digest(doc: Any) -> str:
    """SHA-256 (hex) of ``doc``'s canonical JSON (keys sorted)."""
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=repr).encode()).hexdigest()


def scenario_digest(scn: Scenario) -> dict[str, Any]:
    """Digests of the resolved scenario: ``{"sha256": whole, "parts": {part: first 16 hex digits}}``.

    The parts are the tables of a scenario file plus ``seed``, ``samples`` and ``null_runs``
    (see :func:`resolved_parts`).
    """
    parts = resolved_parts(scn)
    return {"sha256": digest(parts), "parts": {k: digest(v)[:16] for k, v in parts.items()}}


def floor_parts(scn: Scenario, root_seed: Any, method: str) -> dict[str, Any]:
    """What the measured noise floor of ``scn`` depends on, part by part (the key of a cached floor).

    The nominal scenario parts (control model, controller, setpoints, disturbance, noise,
    excitation, samples, lags), the estimator ``method`` with the options it runs with (the
    scenario's identification options apply to its own method only), the root seed of the
    nominal records, their number, and the tool that computes them: its version, a digest of
    its own source code (a development checkout keeps one version number across edits) and
    the numpy and scipy versions (the last bits of a solve may change with either).  Not the
    mismatch, the root seed of the scenario file when another is given, or the diagnosis
    settings (:data:`FLOOR_EXCLUDED`).
    """
    parts = {k: v for k, v in resolved_parts(scn).items() if k not in FLOOR_EXCLUDED}
    ident = dict(parts.pop("identification"))
    ident["method"] = method
    if method != scn.method:
        ident["options"] = {}
    import scipy

    parts.update(
        identification=ident,
        root_seed=canon(root_seed),
        tool={
            "version": tool_version(),
            "code": code_digest(),
            "numpy": np.__version__,
            "scipy": scipy.__version__,
        },
    )
    return parts


_CODE: list[str] = []


def code_digest() -> str:
    """SHA-256 of the package's Python sources (every ``.py`` file under the package, by path and bytes).

    Read once per process: the sources do not change under a running interpreter that has
    imported them.
    """
    if not _CODE:
        from pathlib import Path

        import mpm_testbed

        root = Path(mpm_testbed.__file__).resolve().parent
        h = hashlib.sha256()
        for sub in ("sim", "mpc", "identify", "diagnose", "scenarios"):
            for f in sorted((root / sub).rglob("*.py")):
                h.update(str(f.relative_to(root)).encode() + b"\0" + f.read_bytes() + b"\0")
        _CODE.append(h.hexdigest())
    return _CODE[0]
