"""Diagnosis of recorded plant data: identify, diagnose every channel, refit FOPTD parameters.

Without a baseline record the model's own Markov parameters are the reference and
the noise floor comes from the ``[diagnosis] thresholds``; with one, the older,
trusted record's estimate gives the baseline signatures x0 (the paper's Table 1)
and the FOPTD refit's changes are stated relative to that record's refit, so
estimator bias shared by both records cancels.
"""

from __future__ import annotations

import time
import warnings as _warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpm_testbed import diagnose, sim
from mpm_testbed._warnings import EstimateWarning
from mpm_testbed.diagnose.refit import FOPTDFit, refit_foptd

from ..errors import ScenarioError
from .model_file import ModelFile
from .recording import Recording

__all__ = ["RecordedDiagnosis", "diagnose_recording", "summary_line"]


@dataclass(frozen=True, eq=False)
class _Est:
    """The plant-input part of an estimate (measured-disturbance columns dropped)."""

    h: np.ndarray
    stderr: np.ndarray | None
    warnings: tuple[str, ...]


def _estimate(mf: ModelFile, rec: Recording) -> _Est:
    from mpm_testbed.identify.errors import IdentifyError

    from ..record import integrated, integrating_outputs, resolve_method, structure_options

    fn = resolve_method(mf.method)
    kw: dict[str, Any] = {"lags": mf.lags, "u_limits": mf.u_limits, **mf.identification_options}
    if mf.method == "foptd":
        kw = {**structure_options(mf.model), **kw}
    if rec.measured is not None:
        kw["measured"] = rec.measured
    where = f"{rec.source}: rows {rec.rows[0]}-{rec.rows[1]}"
    ramps = integrating_outputs(mf.model)
    y = rec.y
    if ramps.size:  # as in a scenario run: an integrating output is identified on Δy
        y = np.array(rec.y, dtype=float)
        y[:, ramps] = np.diff(y[:, ramps], axis=0, prepend=y[:1, ramps])
    try:
        est = fn(rec.r, rec.u, y, **kw)
        if ramps.size:
            est = integrated(est, ramps)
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
    if verdict["time_constant"] != "unchanged":
        parts.append("time constant changed" if verdict["time_constant"] == "changed" else "dynamics changed")
    if verdict["gain"] != "unchanged":
        parts.append(f"gain {verdict['gain']}")
    if not parts:
        parts.append("mismatch, no single parameter isolated")
    d = refit["delay_change"]
    if isinstance(refit.get("structure"), dict):  # refitted in its own structure: its parameters
        st = refit["structure"]
        ch = st["change"]
        pars = [n for n in st["fit"] if not n.endswith("_stderr") and n != "delay"]
        d = ch["delay"]
        changes = ", ".join(f"{n.replace('_', ' ')} {_pct(ch[n], ch[f'{n}_stderr'])}" for n in pars)
        plural = "s" if abs(d) != 1 else ""
        how = f"{st['kind']} refit vs {refit['reference']}: {changes}, delay {d:+d} sample{plural}"
        return f"{label}: {'; '.join(parts)} — {how}"
    how = (
        f"refit vs {refit['reference']}: gain {_pct(refit['gain_change'], refit['gain_change_stderr'])},"
        f" time constant {_pct(refit['time_constant_change'], refit['time_constant_change_stderr'])},"
        f" delay {d:+d} sample{'s' if abs(d) != 1 else ''}"
    )
    return f"{label}: {'; '.join(parts)} — {how}"


@dataclass(frozen=True, eq=False)
class RecordedDiagnosis:
    """What the diagnosis of a recorded record found.

    Attributes
    ----------
    model_file : ModelFile
        The model, lags, method and diagnosis settings used.
    recording, baseline : Recording, Recording or None
        The rows identified, and those of the trusted baseline record when one was given.
    diagnosis : diagnose.Diagnosis
        Verdicts of every channel of the model.
    fit : FOPTDFit
        FOPTD refit of the identified Markov parameters.
    gain_change, gain_change_stderr : (outputs, inputs) ndarray
    time_constant_change, time_constant_change_stderr : (outputs, inputs) ndarray
        Relative changes ``x / reference - 1`` of the refit against the reference (the model,
        or the baseline record's refit) and their first-order standard errors.
    delay_change : (outputs, inputs) ndarray of int
        Refit delay minus the reference delay, in samples.
    h0, h, h_refit : (lags, outputs, inputs) ndarray
        Model, identified and FOPTD-refitted Markov parameters.
    h_baseline : (lags, outputs, inputs) ndarray or None
        The baseline record's identified Markov parameters.
    estimate_warnings : tuple of str
        The estimator's warnings (the baseline's prefixed ``"baseline: "``).
    h_stderr : (lags, outputs, inputs) ndarray or None
        Standard errors of ``h``, when the estimator gives them.
    timings : dict of str to float
        Seconds spent identifying, diagnosing and refitting.
    model_foptd : dict of str to (outputs, inputs) ndarray
        ``gain``, ``time_constant``, ``delay`` (samples) of the model: its own for an FOPTD matrix,
        the FOPTD refit of its Markov parameters (the best first-order description) otherwise.
    structure_refit : dict
        Per channel of a parametric non-FOPTD type: its refit in its own structure (parameters,
        standard errors, delay) and the relative changes (see :mod:`scenarios.recorded.structure`).
    """

    model_file: ModelFile
    recording: Recording
    baseline: Recording | None
    diagnosis: diagnose.Diagnosis
    fit: FOPTDFit
    gain_change: np.ndarray
    gain_change_stderr: np.ndarray
    time_constant_change: np.ndarray
    time_constant_change_stderr: np.ndarray
    delay_change: np.ndarray
    h0: np.ndarray
    h: np.ndarray
    h_refit: np.ndarray
    h_baseline: np.ndarray | None
    estimate_warnings: tuple[str, ...]
    timings: dict[str, float]
    h_stderr: np.ndarray | None = None
    model_foptd: dict[str, np.ndarray] | None = None
    structure_refit: dict[str, dict[str, Any]] | None = None

    def estimate(self):
        """The identified Markov parameters as an :class:`identify.MarkovEstimate` (for ``save``)."""
        from mpm_testbed.identify import MarkovEstimate

        m = self.model_file.model
        return MarkovEstimate(
            h=self.h,
            stderr=self.h_stderr,
            method=self.model_file.method,
            settings={"lags": self.model_file.lags, "source": self.recording.source},
            n_samples=int(self.recording.rows[1] - self.recording.rows[0] + 1),
            elapsed=float(self.timings.get("identify", 0.0)),
            input_names=tuple(m.input_names),
            output_names=tuple(m.output_names),
        )

    def to_json(self) -> dict[str, Any]:
        """The JSON document: ``mpm run``'s keys plus ``data`` (rows used), ``refit`` and ``summary``."""
        m, fit, rec, baseline = self.model_file.model, self.fit, self.recording, self.baseline

        def num(x) -> float | None:
            x = float(x)
            return x if np.isfinite(x) else None

        chans, refit, summary = {}, {}, {}
        for i in range(m.shape[0]):
            for j in range(m.shape[1]):
                name = sim.channel_name(i, j)
                if name not in self.diagnosis.channels:  # absent from the model: tested for a response
                    a = self.diagnosis.absent_channels.get(name)
                    if a is not None:
                        chans[name] = {"input": m.input_names[j], "output": m.output_names[i], **a.as_dict()}
                        if a.status == "appeared":
                            summary[name] = (
                                f"{name} ({m.input_names[j]}→{m.output_names[i]}): appeared, a coupling the"
                                f" model lacks: identified gain {a.gain:.4g} ± {a.gain_stderr:.2g}"
                            )
                    continue
                verdict = self.diagnosis.channels[name]
                v = verdict.as_dict()
                if baseline is None:  # no noise floor measured: the levels I say nothing
                    v.update(I_eta=None, I_alpha=None, I_beta=None)
                chans[name] = {"input": m.input_names[j], "output": m.output_names[i], **v}
                refit[name] = {
                    "flagged": bool(verdict.mismatch),
                    "reference": "model" if baseline is None else "baseline record",
                    "gain": num(fit.gain[i, j]),
                    "gain_stderr": num(fit.gain_stderr[i, j]),
                    "time_constant": num(fit.time_constant[i, j]),
                    "time_constant_stderr": num(fit.time_constant_stderr[i, j]),
                    "delay": int(fit.delay[i, j]),
                    "delay_stderr": num(fit.delay_stderr[i, j]),
                    "at_bound": bool(fit.at_bound[i, j]),
                    "gain_change": num(self.gain_change[i, j]),
                    "gain_change_stderr": num(self.gain_change_stderr[i, j]),
                    "time_constant_change": num(self.time_constant_change[i, j]),
                    "time_constant_change_stderr": num(self.time_constant_change_stderr[i, j]),
                    "delay_change": int(self.delay_change[i, j]),
                    "model": None
                    if self.model_foptd is None
                    else {
                        "gain": float(self.model_foptd["gain"][i, j]),
                        "time_constant": float(self.model_foptd["time_constant"][i, j]),
                        "delay": int(self.model_foptd["delay"][i, j]),
                    },
                }
                if self.structure_refit and name in self.structure_refit:
                    refit[name]["structure"] = self.structure_refit[name]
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
        return {
            "scenario": self.model_file.name,
            "seed": None,
            "method": self.model_file.method,
            "lags": self.model_file.lags,
            "samples": rec.n_samples,
            "baseline": "model" if baseline is None else "record",
            "channels": chans,
            "conclusions": self.diagnosis.conclusions(),
            "estimate_warnings": list(self.estimate_warnings),
            "timings": dict(self.timings),
            "data": data,
            "refit": refit,
            "summary": summary,
        }


def diagnose_recording(mf: ModelFile, rec: Recording, baseline: Recording | None = None) -> RecordedDiagnosis:
    """Identify, diagnose and refit ``rec`` (against ``baseline`` when given).

    Raises
    ------
    ScenarioError
        The estimator refused the record, or returned Markov parameters of the wrong shape.
    """
    from ..record import model_signatures
    from ..run import diagnose_signatures

    m, lags, t = mf.model, mf.lags, {}
    t0 = time.perf_counter()
    est = _estimate(mf, rec)
    b_est = None if baseline is None else _estimate(mf, baseline)
    t["identify"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    h0 = m.markov(lags)
    sig = model_signatures(m, est.h, h0, est.stderr)
    b_sig = None if b_est is None else model_signatures(m, b_est.h, h0, b_est.stderr)
    absent = diagnose.absent_channels(est.h, h0, est.stderr)
    diag = diagnose_signatures(
        m, lags, sig, b_sig, tolerance=mf.tolerance, thresholds=mf.thresholds, absent_tests=absent, h=est.h
    )
    t["diagnose"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fit = refit_foptd(est.h, sample_time=m.sample_time, stderr=est.stderr)
    if isinstance(m, sim.FOPTDModel):
        own = {"gain": m.gain, "time_constant": m.time_constant, "delay": m.delay_samples}
    else:  # another structure: its changes are read against the model's own best FOPTD
        mfit = refit_foptd(h0, sample_time=m.sample_time)
        own = {"gain": mfit.gain, "time_constant": mfit.time_constant, "delay": mfit.delay}
    if b_est is None:
        ref = {"gain": own["gain"], "gain_se": 0.0, "tc": own["time_constant"], "tc_se": 0.0}
        ref["delay"] = own["delay"]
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
    structure: dict[str, Any] = {}
    if isinstance(m, sim.ChannelModel):
        from .structure import structure_refits

        b_struct = None if b_est is None else structure_refits(m, b_est.h, b_est.stderr)
        structure = structure_refits(m, est.h, est.stderr, b_struct)
    t["refit"] = time.perf_counter() - t0
    warnings = est.warnings + (() if b_est is None else tuple(f"baseline: {w}" for w in b_est.warnings))
    for w in warnings:
        _warnings.warn(w, EstimateWarning, stacklevel=2)
    return RecordedDiagnosis(
        model_file=mf,
        recording=rec,
        baseline=baseline,
        diagnosis=diag,
        fit=fit,
        gain_change=dk,
        gain_change_stderr=dk_se,
        time_constant_change=dt,
        time_constant_change_stderr=dt_se,
        delay_change=np.asarray(fit.delay) - np.asarray(ref["delay"]),
        h0=h0,
        h=est.h,
        h_refit=fit.markov(),
        h_baseline=None if b_est is None else b_est.h,
        estimate_warnings=warnings,
        timings=t,
        h_stderr=est.stderr,
        model_foptd=own,
        structure_refit=structure,
    )
