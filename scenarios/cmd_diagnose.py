"""``mpm diagnose``: mismatch diagnosis of recorded plant data, and by how much each parameter changed.

::

    mpm diagnose --data FILE --model MODEL.toml [--baseline FILE] [--method M] [--json PATH] [--plot DIR]

Without ``--baseline`` the model's own Markov parameters are the reference and
the noise floor comes from the ``[diagnosis] thresholds``; with it, the older,
trusted record's estimate gives the baseline signatures x0 (the paper's Table 1)
and the FOPTD refit's changes are stated relative to that record's refit, so
estimator bias shared by both records cancels.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ScenarioError
from .model_file import ModelFile, load_model_file
from .recorded import Recording, load_recording

__all__ = ["COMMANDS", "DiagnoseResult", "add_parser", "run", "diagnose_recording", "summary_line"]

COMMANDS = {"diagnose"}


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "diagnose",
        help="diagnose recorded plant data (CSV) against the MPC's model",
        description="Identify Markov parameters from a recorded closed-loop CSV, diagnose every channel "
        "against the model and re-estimate gain, time constant and delay of the flagged channels.",
    )
    p.add_argument(
        "--data", required=True, metavar="FILE", help="recorded data: CSV with a header (or Parquet)"
    )
    p.add_argument(
        "--model", required=True, metavar="MODEL.toml", help="model file ([model], [columns], ...)"
    )
    p.add_argument("--baseline", metavar="FILE", help="an older, trusted record of the same plant")
    p.add_argument(
        "--method", help="identification method: subspace, varx, kernel or package.module:function"
    )
    p.add_argument("--json", metavar="PATH", help="write the results as JSON")
    p.add_argument("--plot", metavar="DIR", help="write figures into DIR")


@dataclass(frozen=True, eq=False)
class _Est:
    """The plant-input part of an estimate (measured-disturbance columns dropped)."""

    h: np.ndarray
    stderr: np.ndarray | None
    warnings: tuple[str, ...]


def _estimate(mf: ModelFile, rec: Recording) -> _Est:
    from mpm_testbed.identify.errors import IdentifyError

    from .run import resolve_method

    fn = resolve_method(mf.method)
    kw: dict[str, Any] = {"lags": mf.lags, "u_limits": mf.u_limits, **mf.identification_options}
    if rec.measured is not None:
        kw["measured"] = rec.measured
    where = f"{rec.source}: rows {rec.rows[0]}-{rec.rows[1]}"
    try:
        est = fn(rec.r, rec.u, rec.y, **kw)
    except IdentifyError as exc:
        raise ScenarioError(f"{where}: {str(exc).splitlines()[0]}") from None
    ny, nu = mf.model.shape
    h = np.asarray(getattr(est, "h", None), dtype=float)
    if h.ndim != 3 or h.shape[:2] != (mf.lags, ny) or h.shape[2] < nu:
        raise ScenarioError(f"method {mf.method!r}: h has shape {h.shape}, expected {(mf.lags, ny, nu)}")
    se = getattr(est, "stderr", None)
    se = None if se is None else np.asarray(se, dtype=float)[:, :, :nu]
    if se is not None and not np.all(se > 0):
        se = None  # the refit needs positive weights; fall back to unweighted
    return _Est(h[:, :, :nu], se, tuple(getattr(est, "warnings", ())))


def _ratio_change(x, x_se, ref, ref_se):
    """Relative change x/ref - 1 and its first-order standard error."""
    with np.errstate(divide="ignore", invalid="ignore"):
        q = x / ref
        se = np.abs(q) * np.sqrt((x_se / x) ** 2 + (ref_se / ref) ** 2)
        return np.where(ref != 0, q - 1, np.nan), np.where(ref != 0, se, np.nan)


def _pct(v: float, se: float) -> str:
    if not np.isfinite(v):
        return "n/a"
    return f"{100 * v:+.1f} % ± {100 * se:.1f} %" if np.isfinite(se) else f"{100 * v:+.1f} %"


def summary_line(label: str, verdict: dict, refit: dict) -> str:
    """``"p12 (S→yT): delay +1 sample; time constant changed; gain undetermined — refit: ..."``."""
    parts = []
    s = verdict["sigma"]
    if verdict["delay"] != "unchanged":
        parts.append(f"delay {s:+d} sample{'s' if abs(s) != 1 else ''}")
    if verdict["time_constant"] == "changed":
        parts.append("time constant changed")
    if verdict["gain"] != "unchanged":
        parts.append(f"gain {verdict['gain']}")
    if not parts:
        parts.append("mismatch, no single parameter isolated")
    d = refit["delay_change"]
    how = (
        f"refit vs {refit['reference']}: gain {_pct(refit['gain_change'], refit['gain_change_stderr'])},"
        f" time constant {_pct(refit['time_constant_change'], refit['time_constant_change_stderr'])},"
        f" delay {d:+d} sample{'s' if abs(d) != 1 else ''}"
    )
    return f"{label}: {'; '.join(parts)} — {how}"


@dataclass(frozen=True, eq=False)
class DiagnoseResult:
    """What ``mpm diagnose`` found.

    Attributes
    ----------
    doc : dict
        The JSON document: ``mpm run``'s keys plus ``data`` (rows used), ``refit`` and ``summary``.
    h0, h, h_refit : (lags, outputs, inputs) ndarray
        Model, identified and FOPTD-refitted Markov parameters.
    h_baseline : (lags, outputs, inputs) ndarray or None
    """

    doc: dict[str, Any]
    h0: np.ndarray
    h: np.ndarray
    h_refit: np.ndarray
    h_baseline: np.ndarray | None


def _channels(shape):
    return [((i, j), f"p{i + 1}{j + 1}") for i in range(shape[0]) for j in range(shape[1])]


def diagnose_recording(mf: ModelFile, rec: Recording, baseline: Recording | None = None) -> DiagnoseResult:
    """Identify, diagnose and refit ``rec`` (against ``baseline`` when given)."""
    from mpm_testbed import diagnose
    from mpm_testbed.diagnose.refit import refit_foptd

    from .run import diagnose_signatures

    m, lags, t = mf.model, mf.lags, {}
    t0 = time.perf_counter()
    est = _estimate(mf, rec)
    b_est = None if baseline is None else _estimate(mf, baseline)
    t["identify"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    h0 = m.markov(lags)
    sig = diagnose.signatures(est.h, h0, noise_level=est.stderr)
    b_sig = None if b_est is None else diagnose.signatures(b_est.h, h0, noise_level=b_est.stderr)
    diag = diagnose_signatures(m, lags, sig, b_sig, tolerance=mf.tolerance, thresholds=mf.thresholds)
    t["diagnose"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit = refit_foptd(est.h, sample_time=m.sample_time, stderr=est.stderr)
    if b_est is None:
        ref = {"gain": m.gain, "gain_se": 0.0, "tc": m.time_constant, "tc_se": 0.0, "delay": m.delay_samples}
    else:
        bf = refit_foptd(b_est.h, sample_time=m.sample_time, stderr=b_est.stderr)
        ref = {
            "gain": bf.gain,
            "gain_se": bf.gain_stderr,
            "tc": bf.time_constant,
            "tc_se": bf.time_constant_stderr,
            "delay": bf.delay,
        }
    dk, dk_se = _ratio_change(fit.gain, fit.gain_stderr, ref["gain"], ref["gain_se"])
    dt, dt_se = _ratio_change(fit.time_constant, fit.time_constant_stderr, ref["tc"], ref["tc_se"])
    t["refit"] = time.perf_counter() - t0

    def num(x) -> float | None:
        x = float(x)
        return x if np.isfinite(x) else None

    chans, refit, summary = {}, {}, {}
    for (i, j), name in _channels(m.shape):
        if name not in diag.channels:  # absent from the model: not diagnosed
            continue
        verdict = diag.channels[name]
        v = verdict.as_dict()
        chans[name] = {"input": m.input_names[j], "output": m.output_names[i], **v}
        refit[name] = {
            "flagged": bool(verdict.mismatch),
            "reference": "model" if b_est is None else "baseline record",
            "gain": num(fit.gain[i, j]),
            "gain_stderr": num(fit.gain_stderr[i, j]),
            "time_constant": num(fit.time_constant[i, j]),
            "time_constant_stderr": num(fit.time_constant_stderr[i, j]),
            "delay": int(fit.delay[i, j]),
            "delay_stderr": num(fit.delay_stderr[i, j]),
            "at_bound": bool(fit.at_bound[i, j]),
            "gain_change": num(dk[i, j]),
            "gain_change_stderr": num(dk_se[i, j]),
            "time_constant_change": num(dt[i, j]),
            "time_constant_change_stderr": num(dt_se[i, j]),
            "delay_change": int(fit.delay[i, j] - ref["delay"][i, j]),
            "model": {
                "gain": float(m.gain[i, j]),
                "time_constant": float(m.time_constant[i, j]),
                "delay": int(m.delay_samples[i, j]),
            },
        }
        if verdict.mismatch:
            r = {k: (np.nan if v is None else v) for k, v in refit[name].items()}
            summary[name] = summary_line(f"{name} ({m.input_names[j]}→{m.output_names[i]})", v, r)
    data = {
        "file": rec.source,
        "rows": list(rec.rows),
        "n_rows": rec.n_rows,
        "segments": [list(sg) for sg in rec.segments],
    }
    if baseline is not None:
        data.update(baseline_file=baseline.source, baseline_rows=list(baseline.rows))
    doc = {
        "scenario": mf.name,
        "seed": None,
        "method": mf.method,
        "lags": lags,
        "samples": rec.n_samples,
        "baseline": "model" if baseline is None else "record",
        "channels": chans,
        "conclusions": diag.conclusions(),
        "estimate_warnings": list(est.warnings)
        + ([] if b_est is None else [f"baseline: {w}" for w in b_est.warnings]),
        "timings": t,
        "data": data,
        "refit": refit,
        "summary": summary,
    }
    return DiagnoseResult(doc, h0, est.h, fit.markov(), None if b_est is None else b_est.h)


def _warn(msg: str) -> None:
    print(f"mpm: warning: {msg}", file=sys.stderr)


def run(args) -> int:
    from .report import format_table, write_json

    mf = load_model_file(args.model).with_method(args.method)
    rec = load_recording(args.data, mf)
    base = None if args.baseline is None else load_recording(args.baseline, mf)
    for r in (rec, base):
        for w in () if r is None else r.warnings:
            _warn(w)
    if args.plot:
        from .plots import have_matplotlib

        if not have_matplotlib():
            raise ScenarioError("--plot needs matplotlib: pip install 'mpm-testbed[plot]'")
    res = diagnose_recording(mf, rec, base)
    doc = res.doc
    for w in doc["estimate_warnings"]:
        _warn(w)
    doc["seed"] = 0  # format_table prints it; recorded data has no seed
    print(format_table(doc).replace(", seed 0", f", rows {rec.rows[0]}-{rec.rows[1]}"))
    doc["seed"] = None
    concl = doc["conclusions"]
    print("conclusions: " + ("; ".join(f"{c}: {', '.join(v)}" for c, v in concl.items()) or "no mismatch"))
    for line in doc["summary"].values():
        print(line)
    if args.json:
        write_json(args.json, doc)
    if args.plot:
        from .plots import plot_markov

        est = {f"identified ({mf.method})": res.h, "FOPTD refit": res.h_refit}
        if res.h_baseline is not None:
            est["baseline record"] = res.h_baseline
        plot_markov(
            res.h0,
            est,
            (mf.model.input_names, mf.model.output_names),
            Path(args.plot) / "markov.png",
            reference="control model",
        )
    return 0
