"""The contents of a ``--report``: from an ``mpm run`` result, a recorded diagnosis or a Monte Carlo study."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .document import Figure, Report, plain_line, versions
from .figures import markov_matrix_png, rates_png, signals_png, step_matrix_png

__all__ = ["montecarlo_report", "recorded_report", "run_report"]


def _lines(doc: Mapping[str, Any]) -> list[str]:
    return [plain_line(name, ch) for name, ch in doc["channels"].items()]


def _detectability(doc: Mapping[str, Any]) -> dict[str, Any] | None:
    """Per-channel detectability when the result carries it (a ``detectability`` key per channel)."""
    found = {n: ch["detectability"] for n, ch in doc["channels"].items() if "detectability" in ch}
    return found or None


def _matrices(curves, bands, names) -> list[Figure]:
    return [
        Figure(
            "steps",
            "Step responses: the model, the identified response with ±2σ bands (per-coefficient standard"
            " errors taken as independent: a floor), and the other references",
            step_matrix_png(curves, bands, names),
        ),
        Figure(
            "markov",
            "Markov parameters (impulse response), identified with ±2σ bands",
            markov_matrix_png(curves, bands, names),
        ),
    ]


def run_report(res, doc: Mapping[str, Any]) -> Report:
    """The report of an ``mpm run`` (a :class:`~mpm_testbed.scenarios.run.RunResult` and its JSON)."""
    scn, m = res.scenario, res.scenario.model
    names = (m.input_names, m.output_names)
    ident = f"identified ({res.method})"
    curves = {
        "control model": res.h0,
        "true plant": scn.plant.markov(scn.lags),
        ident: np.asarray(res.estimate.h),
    }
    se = getattr(res.estimate, "stderr", None)
    bands = {} if se is None else {ident: np.asarray(se)}
    if res.baseline_estimate is not None:
        curves["nominal baseline run"] = np.asarray(res.baseline_estimate.h)
    rec = res.record
    figs = [
        *_matrices(curves, bands, names),
        Figure(
            "signals",
            "Signals used: setpoints, outputs and inputs of the monitored record",
            signals_png(rec.r, rec.u, rec.y, rec.input_names, rec.output_names, rec.t),
        ),
    ]
    settings = {
        "scenario": scn.name,
        "description": scn.description,
        "seed": res.seed,
        "method": res.method,
        "lags": scn.lags,
        "samples": scn.samples,
        "baseline": scn.baseline,
        "tolerance": scn.tolerance,
        "thresholds": scn.thresholds,
        "mismatch injected": {k: np.asarray(v).tolist() for k, v in scn.mismatch.items()},
    }
    return Report(
        title=f"mpm run {scn.name}: model-plant mismatch diagnosis",
        doc=dict(doc),
        lines=_lines(doc),
        figures=figs,
        settings=settings,
        versions=versions(),
        detectability=_detectability(doc),
    )


def recorded_report(res, doc: Mapping[str, Any]) -> Report:
    """The report of an ``mpm diagnose`` (a :class:`~mpm_testbed.scenarios.recorded.RecordedDiagnosis`)."""
    mf, rec = res.model_file, res.recording
    m = mf.model
    names = (m.input_names, m.output_names)
    ident = f"identified ({mf.method})"
    curves = {"control model": res.h0, ident: res.h, "FOPTD refit": res.h_refit}
    if res.h_baseline is not None:
        curves["baseline record"] = res.h_baseline
    bands = {} if res.h_stderr is None else {ident: res.h_stderr}
    figs = [
        *_matrices(curves, bands, names),
        Figure(
            "signals",
            f"Signals used: rows {rec.rows[0]}-{rec.rows[1]} of {rec.source}",
            signals_png(rec.r, rec.u, rec.y, m.input_names, m.output_names),
        ),
    ]
    lines = _lines(doc)
    lines += [f"refit: {line}" for line in doc.get("summary", {}).values()]
    settings = {
        "model file": mf.source,
        "data": rec.source,
        "rows used": f"{rec.rows[0]}-{rec.rows[1]} of {rec.n_rows}",
        "baseline": "model" if res.baseline is None else f"record {res.baseline.source}",
        "method": mf.method,
        "lags": mf.lags,
        "tolerance": mf.tolerance,
        "thresholds": mf.thresholds,
        "record warnings": list(rec.warnings),
    }
    return Report(
        title=f"mpm diagnose {rec.source}: model-plant mismatch diagnosis",
        doc=dict(doc),
        lines=lines,
        figures=figs,
        settings=settings,
        versions=versions(),
        detectability=_detectability(doc),
    )


def montecarlo_report(
    summary: Mapping[str, Any], rate_texts: Mapping[str, str], settings: Mapping[str, Any]
) -> Report:
    """The report of an ``mpm montecarlo`` study: rates per scenario as tables and bar charts."""
    figs, lines = [], []
    for name, st in summary.items():
        r = st["rates"]
        figs.append(
            Figure(
                f"rates-{name}",
                f"Rate chart of {name}: detection (blue) and false alarm (red) per channel and verdict",
                rates_png(r, name),
            )
        )
        lines.append(
            f"{name}: all verdicts matched in {r.get('all_match_count', '?')} of {r.get('runs', '?')} runs"
            f" ({st['method']}, root seed {st['root_seed']})"
        )
    return Report(
        title="mpm montecarlo: detection and false-alarm rates",
        doc=None,
        lines=lines,
        figures=figs,
        settings=settings,
        versions=versions(),
        texts=[(f"Rates of {n}", t) for n, t in rate_texts.items()],
    )
