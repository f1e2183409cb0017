"""One scenario, end to end: simulate the closed loop, identify, diagnose.

A run is a monitored record and (``[diagnosis] baseline = "nominal"``) a nominal baseline
record (:mod:`.record`), tested against the measured noise floor (:mod:`.floor`).  The nominal
baseline of ``mpm run`` uses the same seed by default, so (as in the paper, where
one Fig. 2 serves every table) baseline and monitored runs see the same
setpoints, disturbance and noise and differ only by the mismatch; this flatters
detection, and a nominal scenario then compares a record with itself.  A
``baseline_seed`` gives an independent nominal record instead, as a baseline
recorded at another time would be (and as every Monte Carlo run uses).  The names of
:mod:`.record` and :mod:`.floor` that were defined here are importable from here as before.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import Executor
from contextlib import contextmanager
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from mpm_testbed import diagnose, sim
from mpm_testbed._warnings import EstimateWarning

from .floor import NULL_KEY, floor_estimator_hold, given_floor, holds, null_seed, null_spread, start_floor
from .floor_cache import FloorCache, FloorOrigin
from .record import (
    Seed,
    estimate_markov,
    model_signatures,
    noise_level,
    record_statistics,
    resolve_method,
    simulate_record,
    structure_hints,
)
from .response import probe_changes, statistic_response
from .schema import Scenario
from .tolerance import ParameterChange

__all__ = [
    "NULL_KEY",
    "RunResult",
    "null_spread",
    "null_seed",
    "record_statistics",
    "diagnose_signatures",
    "estimate_markov",
    "mapped_tolerance",
    "resolve_method",
    "run_scenario",
    "simulate_record",
]


@dataclass(frozen=True, eq=False)
class RunResult:
    """Everything one ``mpm run`` produces."""

    scenario: Scenario
    seed: Seed
    method: str
    h0: np.ndarray
    record: sim.ClosedLoopResult
    estimate: Any
    signatures: Any
    diagnosis: Any
    baseline_record: sim.ClosedLoopResult | None = None
    baseline_estimate: Any = None
    baseline_signatures: Any = None
    timings: dict[str, float] = field(default_factory=dict)
    baseline_seed: Seed | None = None
    statistics: diagnose.VerdictStatistics | None = None  # what a measured floor tested
    floor_origin: FloorOrigin | None = None

    def baseline_description(self) -> str:
        """Which baseline the diagnosis used, in words (printed by ``mpm run`` and kept in its JSON)."""
        if self.scenario.baseline == "model":
            return "none: the model's Markov parameters only (tolerances, no noise floor)"
        b = self.baseline_seed
        if b is None or (not isinstance(b, np.random.SeedSequence) and b == self.seed):
            return "nominal plant on the same seed (same setpoints, disturbance, noise: flatters detection)"
        if isinstance(b, np.random.SeedSequence):
            return f"independent nominal record (seed {b.entropy}, spawn key {list(b.spawn_key)})"
        return f"independent nominal record (seed {b})"

    def noise_floor(self) -> dict[str, Any] | None:
        """The measured noise floor the verdicts were tested against (None: the paper's levels I)."""
        null = getattr(self.diagnosis, "null", None)
        if null is None:
            return None
        thr = self.diagnosis.thresholds
        out: dict[str, Any] = {
            "records": null.draws,
            "tests": null.tests(),
            "false_alarm": thr.false_alarm,
            "power": thr.power,
            "level": diagnose.family_level(thr.false_alarm, null.tests(), null.draws),
            "origin": None if self.floor_origin is None else self.floor_origin.as_dict(),
        }
        if thr.critical_values:  # they replace the family-wise level for these channels
            out["critical_values"] = {c: dict(v) for c, v in thr.critical_values.items()}
        hold = floor_estimator_hold(null)
        if hold is not None:  # every record estimated at the hyperparameters of the floor's first
            out["held_hyperparameters"] = {"free": hold["free"]}
        return out

    def noise_floor_description(self) -> str:
        """The noise floor in words (printed by ``mpm run``)."""
        nf = self.noise_floor()
        if nf is None:
            return "the paper's levels I against the baseline (false alarms not held per run)"
        given = nf.get("critical_values")
        what = f"; critical values given for {', '.join(given)}" if given else ""
        held = nf.get("held_hyperparameters")
        if held is not None:
            free = sum(map(sum, held["free"]))
            what += f"; hyperparameters held from its first record ({free} free channels tuned per record)"
        return (
            f"{nf['records']} independent nominal records; any false alarm in a run"
            f" <= {nf['false_alarm']:.1%} ({nf['tests']} tests at {nf['level']:.2f} spreads{what});"
            f" detectability at {nf['power']:.0%} power"
            + ("" if self.floor_origin is None else f"; {self.floor_origin.describe()}")
        )

    def to_json(self) -> dict[str, Any]:
        """The documented JSON document (README): scenario, seed, method, lags and per-channel results."""
        m = self.scenario.model
        diag = self.diagnosis
        chans = {}
        for name in m.channels:
            i, j = m.channel_index(name)
            v = diag.channels.get(name) or diag.absent_channels.get(name)
            if v is not None:  # an absent channel is missing only when no test was run
                chans[name] = {"input": m.input_names[j], "output": m.output_names[i], **v.as_dict()}
        b = self.baseline_seed
        return {
            "scenario": self.scenario.name,
            "seed": self.seed,
            "method": self.method,
            "lags": self.scenario.lags,
            "samples": self.scenario.samples,
            "baseline": self.scenario.baseline,
            "baseline_seed": b if isinstance(b, int) else None,
            "baseline_description": self.baseline_description(),
            "channels": chans,
            "conclusions": self.diagnosis.conclusions(),
            "noise_floor": self.noise_floor(),
            "controller": {k: v for k, v in self.record.controller_info.items() if _jsonable(v)},
            "estimate_warnings": list(getattr(self.estimate, "warnings", ())),
            "timings": self.timings,
        }


def _jsonable(v) -> bool:
    return isinstance(v, (int, float, str, bool)) or v is None


# Tolerances mapped through a model, by value of (model, lags, tolerance): a Monte Carlo worker
# diagnoses every run of a scenario against the same ones, so each is mapped once per worker.
_TOLERANCES: dict[tuple, tuple[diagnose.Tolerance, Any]] = {}
_TOLERANCES_MAX = 64


def mapped_tolerance(
    model: sim.FOPTDModel | sim.ChannelModel, lags: int, tolerance: ParameterChange
) -> diagnose.Tolerance:
    """The signature-space bounds of a maintenance ``tolerance`` mapped through ``model``.

    Cached per (model, lags, table) and read-only, since every run of a study shares them.
    """
    if isinstance(model, sim.FOPTDModel):
        ident: tuple = (model.gain.tobytes(), model.time_constant.tobytes(), model.delay.tobytes())
        ident += (model.gain.shape, model.sample_time)
    else:  # channel objects hold arrays: key on the object, kept alive by the cache entry
        ident = ("object", id(model))
    key = (*ident, lags, tolerance)
    tol = _TOLERANCES.get(key, (None, None))[0]
    if tol is None:
        tol = tolerance.tolerance(model, lags)
        for f in fields(tol):  # shared between runs: nobody may write its bounds
            if isinstance(bound := getattr(tol, f.name), np.ndarray):
                bound.setflags(write=False)
        if len(_TOLERANCES) >= _TOLERANCES_MAX:
            _TOLERANCES.clear()
        _TOLERANCES[key] = (tol, model)
    return tol


def diagnose_signatures(
    model: sim.FOPTDModel | sim.ChannelModel,
    lags: int,
    sig: diagnose.Signatures,
    baseline_sig: diagnose.Signatures | None,
    *,
    tolerance: ParameterChange,
    thresholds: diagnose.Thresholds,
    absent_tests=None,
    h=None,
    null: diagnose.NullSpread | None = None,
    statistics: diagnose.VerdictStatistics | None = None,
) -> diagnose.Diagnosis:
    """Verdicts of ``sig`` (against the noise floor of ``baseline_sig``, if given) with the
    maintenance ``tolerance`` mapped through ``model``; shared by ``mpm run`` and ``mpm diagnose``.

    ``absent_tests`` (:func:`diagnose.absent_channels`) is kept in the diagnosis; ``h``, the
    estimate ``sig`` came from, lets a model of other channel types check α against the DC gain
    (see :func:`structure_hints`); ``null`` and ``statistics`` test against a measured noise floor."""
    return diagnose.diagnose(
        sig,
        baseline=baseline_sig,
        tolerance=mapped_tolerance(model, lags, tolerance),
        thresholds=thresholds,
        absent_tests=absent_tests,
        null=null,
        statistics=statistics if null is not None else None,
        **structure_hints(model, h),
    )


def _warn(reasons, prefix: str = "") -> None:
    """An estimate's reasons for doubt through :mod:`warnings` too (they stay in the result)."""
    for w in reasons:
        warnings.warn(prefix + w, EstimateWarning, stacklevel=3)


def _baseline(scenario: Scenario, seed: Seed, baseline_seed: Seed | None, baseline, method: str, hold=None):
    """``(record, estimate, seed)`` of the nominal baseline (all None without one)."""
    if scenario.baseline != "nominal":
        return None, None, None
    b_seed = seed if baseline_seed is None else baseline_seed
    if baseline is not None:
        return (*baseline, b_seed)
    b_rec = simulate_record(scenario, b_seed, plant=scenario.model)
    b_est = estimate_markov(scenario, b_rec, method, hold)
    _warn(b_est.warnings, "baseline: ")
    return b_rec, b_est, b_seed


def _probes(scenario: Scenario, hold) -> np.ndarray | None:
    """The probes (:func:`.response.probe_changes`) of a record estimated at held hyperparameters
    (the kernel's per-output route, whose estimate answers them), else None."""
    if hold is None:
        return None
    probes = probe_changes(scenario.model, scenario.lags, scenario.tolerance)
    return None if probes is None else probes[0]


def _diagnosis(scenario: Scenario, est, h0: np.ndarray, b_est, null: diagnose.NullSpread | None):
    """``(signatures, baseline signatures, diagnosis, verdict statistics)`` of the estimate ``est``
    (baseline ``b_est``); where the estimate answered probes (``info["probe_response"]``), the
    statistics carry their response (:mod:`.response`)."""
    sig, stats = record_statistics(scenario.model, est.h, h0, noise_level(est))
    shown = est.info.get("probe_response")
    probes = None if shown is None else probe_changes(scenario.model, scenario.lags, scenario.tolerance)
    if probes is not None and shown is not None and null is not None:
        se = noise_level(est)
        resp = statistic_response(
            lambda x, refit: record_statistics(scenario.model, x, h0, se, refit)[1],
            probes[0],
            shown,
            probes[1],
            probes[2],
        )
        stats = replace(stats, response=resp)
    absent = diagnose.absent_channels(est.h, h0, noise_level(est))
    b_sig = None if b_est is None else model_signatures(scenario.model, b_est.h, h0, noise_level(b_est))
    return sig, b_sig, diagnose_record(scenario, est.h, sig, stats, absent, null, b_sig), stats


def diagnose_record(scenario: Scenario, h, sig, stats, absent, null, baseline_sig=None) -> diagnose.Diagnosis:
    """The diagnosis of one estimate ``h`` of ``scenario``, from its signatures ``sig``, verdict
    statistics ``stats`` (:func:`record_statistics`) and absent-channel tests ``absent``, against the
    floor ``null`` (or, with None, the levels I of ``baseline_sig``): the scenario's tolerance and
    thresholds, as every run applies them."""
    return diagnose_signatures(
        scenario.model,
        scenario.lags,
        sig,
        baseline_sig,
        tolerance=scenario.tolerance,
        thresholds=scenario.thresholds,
        absent_tests=absent,
        h=h,
        null=null,
        statistics=stats,
    )


@contextmanager
def _timed(t: dict[str, float], key: str) -> Iterator[None]:
    """Add the wall time of the ``with`` block to ``t[key]``."""
    t0 = time.perf_counter()
    try:
        yield
    finally:
        t[key] += time.perf_counter() - t0


def run_scenario(
    scenario: Scenario,
    *,
    seed: Seed | None = None,
    method: str | None = None,
    baseline_seed: Seed | None = None,
    baseline: tuple | None = None,
    record: sim.ClosedLoopResult | None = None,
    null: diagnose.NullSpread | bool | None = True,
    floor_cache: FloorCache | None = None,
    executor: Executor | None = None,
    on_floor: Callable[[str], object] | None = None,
) -> RunResult:
    """Simulate, identify and diagnose ``scenario``.

    Parameters
    ----------
    seed, method : optional
        Override the scenario's seed and identification method.
    baseline_seed : int, optional
        Seed of the nominal baseline run (default: the same seed, as in the paper).
    baseline : (ClosedLoopResult, estimate), optional
        A nominal run already computed (``mpm reproduce`` shares one across tables).
    record : ClosedLoopResult, optional
        The monitored record, when already simulated (to score another method on it).
    null : NullSpread, True or None
        The measured noise floor: one already computed (a Monte Carlo study shares one across
        its runs), True (default) to compute it here from ``scenario.null_runs`` nominal
        records (:func:`null_spread`, seeded from ``seed``), or None for the paper's levels I.
    floor_cache : FloorCache, optional
        With ``null=True``: read the floor from this cache when it holds it (the floor does not
        depend on the mismatch or the diagnosis settings; :func:`.digest.floor_parts`), store it
        there when measured.  None: always measured, never stored.
    executor : concurrent.futures.Executor, optional
        With ``null=True``: measure the floor's records there (started first, so they overlap the
        run's own records); the floor is the same as without.
    on_floor : callable, optional
        Called with one line saying that a floor is being measured (never when it is read from
        ``floor_cache``), once the run waits for its records: on a plant's first run they are most
        of the run's time.  What it returns, if callable, is called once per record collected.
    """
    seed = scenario.seed if seed is None else seed
    method = scenario.method if method is None else method
    t = dict.fromkeys(("simulate", "identify", "baseline", "null", "diagnose"), 0.0)
    mapped_tolerance(scenario.model, scenario.lags, scenario.tolerance)  # one it refuses: before any work
    with _timed(t, "null"):
        job = start_floor(scenario, seed, method, null, floor_cache, executor, on_floor)
    with _timed(t, "simulate"):
        h0 = scenario.model.markov(scenario.lags)
        rec = simulate_record(scenario, seed) if record is None else record
    with _timed(t, "null"):
        # the floor's held hyperparameters, if it holds them: this run's records are the same estimator
        held = holds(scenario, method)
        hold = job.hold() if job is not None else floor_estimator_hold(null) if held else None
    with _timed(t, "identify"):
        est = estimate_markov(scenario, rec, method, hold, probes=_probes(scenario, hold))
        _warn(est.warnings)
    with _timed(t, "baseline"):
        b_rec, b_est, b_seed = _baseline(scenario, seed, baseline_seed, baseline, method, hold)
    with _timed(t, "null"):
        null, origin = job.result() if job is not None else given_floor(null)
    with _timed(t, "diagnose"):
        sig, b_sig, diag, stats = _diagnosis(scenario, est, h0, b_est, null)
    return RunResult(
        scenario=scenario,
        seed=seed,
        method=method,
        h0=h0,
        record=rec,
        estimate=est,
        signatures=sig,
        diagnosis=diag,
        baseline_record=b_rec,
        baseline_estimate=b_est,
        baseline_signatures=b_sig,
        timings=t,
        baseline_seed=b_seed,
        statistics=stats,
        floor_origin=origin,
    )
