"""A ready model file from a refit: the FOPTD parameters ``mpm diagnose`` found, in the model-file format.

The file keeps the diagnosed model file's ``[identification]``, ``[diagnosis]``,
``[columns]``, ``[limits]`` and ``[data]`` tables, so ``mpm diagnose --model``
takes it as it is: diagnose tomorrow's record against today's plant.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError
from .model_file import ModelFile

__all__ = ["refit_model_document", "write_refit_model", "toml_text"]


def refit_model_document(mf: ModelFile, fit, *, name: str | None = None) -> dict[str, Any]:
    """The model-file document of ``fit`` (a :class:`diagnose.FOPTDFit`) with ``mf``'s other tables.

    Channels the refit left empty (NaN: nothing to fit) get gain 0 (no channel).
    """
    m = mf.model
    ts = float(m.sample_time)
    ok = np.isfinite(fit.gain) & np.isfinite(fit.time_constant)
    gain = np.where(ok, fit.gain, 0.0)
    tau = np.where(ok, fit.time_constant, 1.0)
    delay = np.where(ok, fit.delay * ts, 0.0)
    doc: dict[str, Any] = {
        "name": name or f"{mf.name}_refit",
        "description": f"FOPTD refit of the record diagnosed against {mf.source}",
        "model": {
            "sample_time": ts,
            "inputs": list(m.input_names),
            "outputs": list(m.output_names),
            "gain": gain.tolist(),
            "time_constant": tau.tolist(),
            "delay": delay.tolist(),
        },
        "identification": {"method": mf.method, "lags": mf.lags, "options": dict(mf.identification_options)},
        "diagnosis": {"thresholds": mf.thresholds.as_dict(), "tolerance": mf.tolerance.as_dict()},
        "columns": {
            "time": mf.columns.time or "",
            "setpoints": list(mf.columns.setpoints),
            "inputs": list(mf.columns.inputs),
            "outputs": list(mf.columns.outputs),
            "measured": list(mf.columns.measured),
        },
        "data": {
            "nan": mf.nan_policy,
            "min_setpoint_changes": mf.min_setpoint_changes,
            "max_quiet": mf.max_quiet,
        },
    }
    if mf.u_limits is not None:
        lo, hi = mf.u_limits
        finite = np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))
        if finite:  # TOML has inf, but a bound of inf is the same as none
            doc["limits"] = {"u_min": lo.tolist(), "u_max": hi.tolist()}
    return doc


def write_refit_model(path: str | Path, mf: ModelFile, fit) -> Path:
    """Write :func:`refit_model_document` as TOML to ``path`` (whole or not at all)."""
    from ..report.files import atomic_write

    path = Path(path)
    if path.suffix.lower() != ".toml":
        raise ScenarioError(f"--save-model {path}: a model file ends in .toml")
    atomic_write(path, toml_text(refit_model_document(mf, fit, name=path.stem)))
    return path


def toml_text(doc: dict[str, Any]) -> str:
    """A small TOML writer for model documents: top-level scalars, then one table per dict."""
    lines = [f"{k} = {_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        x = float(v)
        if math.isnan(x):
            raise ScenarioError("model file: NaN has no place in a model file")
        return ("inf" if x > 0 else "-inf") if math.isinf(x) else repr(x)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + "}"
    raise ScenarioError(f"model file: cannot write a {type(v).__name__}")
