"""One scenario, end to end: simulate the closed loop, identify, diagnose.

Random streams: a root seed ``s`` gives independent streams,
``SeedSequence(s, spawn_key=(0,))`` for the setpoints, ``(1,)`` for the
disturbance signal, ``(2,)`` for the measurement noise and ``(3,)`` for the
dither of an ``[excitation]`` table (drawn only when there is one, so the
other streams are those of a scenario without it).  The nominal
baseline of ``mpm run`` uses the same seed by default, so (as in the paper, where
one Fig. 2 serves every table) baseline and monitored runs see the same
setpoints, disturbance and noise and differ only by the mismatch; this flatters
detection, and a nominal scenario then compares a record with itself.  A
``baseline_seed`` gives an independent nominal record instead, as a baseline
recorded at another time would be (and as every Monte Carlo run uses).

The noise floor.  With ``[diagnosis] null_runs = B`` (default 30) the verdicts are
tested against the spread of their statistics over B further nominal records
(:func:`null_spread`; seeds ``SeedSequence(s, spawn_key=(NULL_KEY, k))``, k < B),
which holds the chance of any false alarm in a run at ``thresholds.false_alarm``
and gives every channel its detectability (see :mod:`diagnose.null`).  The floor does
not depend on the mismatch: :func:`run_scenario` reads it from a
:class:`.floor_cache.FloorCache` when given one that holds it (and stores it there
otherwise), and measures its records on an ``executor`` when given one, each record in
one BLAS thread wherever it runs, so the floor is the same bits on any number of workers.
"""

from __future__ import annotations

import time
import warnings
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from mpm_testbed import diagnose, identify, sim
from mpm_testbed._warnings import EstimateWarning, FloorCacheWarning
from mpm_testbed.mpc import MPC

from .errors import ScenarioError
from .floor_cache import FloorCache, FloorOrigin, floor_key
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


Seed = int | np.random.SeedSequence
# spawn-key prefix of the nominal records that measure the noise floor (Monte Carlo runs use keys below)
NULL_KEY = 2_000_000


def _rng(seed: Seed, stream: int) -> np.random.Generator:
    """Stream ``stream`` of ``seed``: ``SeedSequence(entropy, spawn_key=(*spawn_key, stream))``."""
    if isinstance(seed, np.random.SeedSequence):
        ss = np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, stream))
    else:
        ss = np.random.SeedSequence(seed, spawn_key=(stream,))
    return np.random.default_rng(ss)


def simulate_record(
    scenario: Scenario, seed: Seed | None = None, *, plant: sim.FOPTDModel | sim.ChannelModel | None = None
) -> sim.ClosedLoopResult:
    """The closed-loop record of ``scenario`` (its plant, or ``plant``) under MPC on the control model.

    ``seed`` is an int root seed or a ``numpy.random.SeedSequence`` (a Monte Carlo run's).
    An ``[excitation]`` dither is added to the MPC's moves before the plant and the sum clipped
    to the MPC's input bounds (``sim.closed_loop``'s ``dither`` and ``u_limits``).
    """
    seed = scenario.seed if seed is None else seed
    n, ny = scenario.samples, scenario.model.n_outputs
    r = scenario.setpoints.generate(n, ny, _rng(seed, 0))
    d = None
    if scenario.disturbance_model is not None:
        signal = scenario.disturbance_signal
        assert signal is not None  # a [disturbance] table always has its signal (schema)
        d = signal.generate(n, scenario.disturbance_model.n_inputs, _rng(seed, 1))
    ctrl = MPC(scenario.model, scenario.mpc)
    dither: dict[str, Any] = {}
    if scenario.excitation is not None:
        nu = scenario.model.n_inputs
        dither = dict(
            dither=scenario.excitation.generate(n, nu, _rng(seed, 3)),
            u_limits=(scenario.mpc.u_min, scenario.mpc.u_max),
        )
    return sim.closed_loop(
        scenario.plant if plant is None else plant,
        ctrl,
        r,
        disturbance_model=scenario.disturbance_model,
        disturbance=d,
        noise_std=scenario.noise_std,
        rng=_rng(seed, 2),
        **dither,
    )


def resolve_method(method: str):
    """A built-in estimator name, or ``package.module:function`` (see :func:`identify.resolve`)."""
    return identify.resolve(method)


def estimate_markov(scenario: Scenario, rec: sim.ClosedLoopResult, method: str):
    """Identify ``rec`` with ``method`` under the scenario's lags and input limits.

    The scenario's identification options apply only to its own method.  The external signals
    ``r`` the estimator gets are the setpoints, then the dither of each dithered input
    (``[excitation]``).  Raises ScenarioError when the estimator returns Markov parameters of the
    wrong shape.
    """
    settings = scenario.mpc
    nu = scenario.model.n_inputs
    limits = (
        np.broadcast_to(np.asarray(settings.u_min, dtype=float), (nu,)),
        np.broadcast_to(np.asarray(settings.u_max, dtype=float), (nu,)),
    )
    opts = scenario.identification_options if method == scenario.method else {}
    if method == "foptd":
        opts = {**structure_options(scenario.model), **opts}
    ramps = integrating_outputs(scenario.model)
    y = rec.y
    if ramps.size:
        y = rec.y.copy()
        y[:, ramps] = np.diff(rec.y[:, ramps], axis=0, prepend=rec.y[:1, ramps])
    r = rec.r
    if scenario.excitation is not None and rec.dither is not None:
        r = np.hstack([rec.r, rec.dither[:, list(scenario.excitation.inputs)]])
    est = identify.estimate(method, r, rec.u, y, lags=scenario.lags, u_limits=limits, **opts)
    if ramps.size:
        est = integrated(est, ramps)
    h = np.asarray(est.h)
    if h.shape != (scenario.lags, scenario.model.n_outputs, nu):
        raise ScenarioError(
            f"method {method!r}: h has shape {h.shape},"
            f" expected {(scenario.lags, scenario.model.n_outputs, nu)}"
        )
    return est


def structure_options(model) -> dict[str, np.ndarray]:
    """The control model's channels as the structure :func:`identify.foptd` starts from (time
    constants and delays in samples); the schema admits method "foptd" only for an FOPTD model."""
    ts = model.sample_time
    return {
        "gain": np.asarray(model.gain, dtype=float),
        "time_constant": np.asarray(model.time_constant, dtype=float) / ts,
        "delay": np.asarray(model.delay, dtype=float) / ts,
    }


def integrating_outputs(model) -> np.ndarray:
    """Indices of the outputs with an integrating channel in ``model`` (none for an FOPTD matrix)."""
    if not isinstance(model, sim.ChannelModel):
        return np.zeros(0, dtype=int)
    return np.flatnonzero(np.any(model.integrating & model.active, axis=1))


def integrated(est, outputs: np.ndarray):
    """The estimate of Markov parameters of ``y`` from one of ``Δy_k = y_k - y_{k-1}`` on ``outputs``.

    An integrating channel's impulse response never decays, so N lags of it are a truncation
    that biases every estimator; its differenced response ``h_k - h_{k-1}`` is a pulse, and
    ``h_k = Σ_{m<=k} g_m`` recovers exactly N lags.  The standard errors add in quadrature
    (the coefficients' errors treated as independent: a floor, as everywhere else).
    """
    from dataclasses import replace

    h = np.array(est.h)
    h[:, outputs, :] = np.cumsum(h[:, outputs, :], axis=0)
    se = None
    if est.stderr is not None:
        se = np.array(est.stderr)
        se[:, outputs, :] = np.sqrt(np.cumsum(se[:, outputs, :] ** 2, axis=0))
    info = {**est.info, "differenced_outputs": [int(i) for i in outputs]}
    return replace(est, h=h, stderr=se, info=info)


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
        return out

    def noise_floor_description(self) -> str:
        """The noise floor in words (printed by ``mpm run``)."""
        nf = self.noise_floor()
        if nf is None:
            return "the paper's levels I against the baseline (false alarms not held per run)"
        given = nf.get("critical_values")
        what = f"; critical values given for {', '.join(given)}" if given else ""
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


def noise_level(est) -> np.ndarray | None:
    se = getattr(est, "stderr", None)
    return None if se is None else np.asarray(se)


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


# channel kinds without a single time constant: a shape change there is "dynamics changed"
DYNAMICS_KINDS = ("lead_lag", "underdamped", "lti", "step_response")


def structure_hints(model, h: np.ndarray | None) -> dict[str, Any]:
    """``dynamics`` and ``dc_change`` for :func:`diagnose.diagnose` from ``model``'s channel types.

    None for an FOPTD matrix (its verdicts are the paper's); for a :class:`sim.ChannelModel` the
    channels of :data:`DYNAMICS_KINDS` and, when the estimate ``h`` is given, its DC-gain change.
    """
    if not isinstance(model, sim.ChannelModel):
        return {}
    out: dict[str, Any] = {"dynamics": np.isin(model.kinds, DYNAMICS_KINDS)}
    if h is not None:
        s0 = model.markov(h.shape[0]).sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            out["dc_change"] = np.where(s0 != 0, np.asarray(h).sum(axis=0) / s0 - 1.0, np.nan)
    return out


def model_signatures(model, h, h0, stderr) -> diagnose.Signatures:
    """:func:`diagnose.signatures` of ``h`` against ``h0``; on a :class:`sim.ChannelModel` the delay
    shift σ of every channel that is not FOPTD comes from :func:`diagnose.shift_by_fit` (its
    first lag above half the peak is on a slope there, where noise moves it)."""
    sig = diagnose.signatures(h, h0, noise_level=stderr)
    if not isinstance(model, sim.ChannelModel):
        return sig
    smooth = model.active & (model.kinds != "foptd")
    if not np.any(smooth):
        return sig
    shift = diagnose.shift_by_fit(h, h0, max_shift=_max_shift(h0))
    sigma = np.where(smooth, shift, sig.sigma)
    return diagnose.Signatures(
        eta=sig.eta,
        sigma=sigma,
        alpha=sig.alpha,
        beta=sig.beta,
        h0_peak=sig.h0_peak,
        lam=sig.lam0 + sigma,
        lam0=sig.lam0,
        lags=sig.lags,
        lag_rule=sig.lag_rule,
    )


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


def record_statistics(model, h, h0, stderr) -> tuple[diagnose.Signatures, diagnose.VerdictStatistics]:
    """The signatures of one estimate ``h`` against ``h0`` and the statistics its verdicts test.

    The delay statistic of a channel the FOPTD refit does not cover (a smooth channel of a
    :class:`sim.ChannelModel`, whose σ comes from :func:`diagnose.shift_by_fit`) is that shift
    refined between samples (:func:`diagnose.fractional_shift`), with the standard error of this
    record's own fit: the whole-sample σ is the same integer on almost every nominal record, so
    its measured spread is 0 and the floor could not tell an estimate tipped by a sample from a
    delay change."""
    sig = model_signatures(model, h, h0, stderr)
    fitted = diagnose.foptd_changes(h, h0)
    if isinstance(model, sim.ChannelModel):
        smooth = model.active & (model.kinds != "foptd") & np.isnan(fitted["delay"])
        if np.any(smooth):
            frac = diagnose.fractional_shift(h, h0, max_shift=_max_shift(h0))
            fitted = {
                **fitted,
                "delay": np.where(smooth, frac.shift, fitted["delay"]),
                "delay_stderr": np.where(smooth, frac.stderr, fitted["delay_stderr"]),
            }
    return sig, diagnose.verdict_statistics(sig, h, fitted, h0)


def _max_shift(h0: np.ndarray) -> int:
    """Largest delay shift :func:`diagnose.shift_by_fit` searches: an eighth of the lags, at least 1."""
    return max(1, h0.shape[0] // 8)


def null_seed(seed: Seed, k: int) -> np.random.SeedSequence:
    """Seed of nominal record ``k`` of the noise floor of a run or study with root ``seed``."""
    entropy = seed.entropy if isinstance(seed, np.random.SeedSequence) else seed
    return np.random.SeedSequence(entropy, spawn_key=(NULL_KEY, k))


def null_draw(scenario: Scenario, seed: Seed, method: str) -> diagnose.VerdictStatistics:
    """The verdict statistics of one independent nominal record (the control model as the plant)."""
    h0 = scenario.model.markov(scenario.lags)
    rec = simulate_record(scenario, seed, plant=scenario.model)
    est = estimate_markov(scenario, rec, method)
    return record_statistics(scenario.model, est.h, h0, noise_level(est))[1]


def null_spread(
    scenario: Scenario,
    *,
    seed: Seed | None = None,
    runs: int | None = None,
    method: str | None = None,
    executor: Executor | None = None,
) -> diagnose.NullSpread | None:
    """The measured noise floor of ``scenario``: its verdict statistics over ``runs`` nominal records.

    Parameters
    ----------
    seed : int or SeedSequence, optional
        Root seed (default the scenario's); record k uses :func:`null_seed`.
    runs : int, optional
        Default ``scenario.null_runs``; 0 gives None (no measured floor).
    method : str, optional
        Identification method (default the scenario's): the floor is that of the estimator used.
    executor : concurrent.futures.Executor, optional
        Where the records are simulated and estimated (workers with one BLAS thread, as
        :func:`.montecarlo.executors.open_executor` starts them); None: here, in one BLAS thread.
        The floor is the same on any executor.

    Returns
    -------
    diagnose.NullSpread or None
    """
    seed = scenario.seed if seed is None else seed
    runs = scenario.null_runs if runs is None else runs
    method = scenario.method if method is None else method
    if runs == 0:
        return None
    return _spread_of(_collect(_submit(scenario, seed, method, runs, executor), scenario, seed, method, runs))


def _submit(scenario: Scenario, seed: Seed, method: str, runs: int, executor: Executor | None):
    """The futures of the floor's ``runs`` records on ``executor`` (None without one: computed later)."""
    if executor is None:
        return None
    return [executor.submit(null_draw, scenario, null_seed(seed, k), method) for k in range(runs)]


def _collect(futures: list[Future] | None, scenario: Scenario, seed: Seed, method: str, runs: int):
    """The floor's records, in order: from ``futures``, or computed here in one BLAS thread (the bits
    a pinned worker computes)."""
    if futures is not None:
        try:
            return [f.result() for f in futures]
        finally:
            for f in futures:
                f.cancel()
    from .montecarlo.executors import single_blas_thread_here

    with single_blas_thread_here():
        return [null_draw(scenario, null_seed(seed, k), method) for k in range(runs)]


def _spread_of(draws: list[diagnose.VerdictStatistics]) -> diagnose.NullSpread:
    """The spread of ``draws`` as its JSON form reads back (infinities as NaN), so a floor computed
    here and one read from a file or a study's record give the same verdicts."""
    return diagnose.NullSpread.from_dict(diagnose.NullSpread.from_statistics(draws).to_dict())


class _FloorJob:
    """The noise floor of one run being obtained: read from ``cache``, or measured (on ``executor``,
    started at once so it overlaps the run's own records) and then stored in ``cache``."""

    def __init__(
        self, scenario: Scenario, seed: Seed, method: str, cache: FloorCache | None, executor: Executor | None
    ) -> None:
        self.scenario, self.seed, self.method, self.cache = scenario, seed, method, cache
        self.null: diagnose.NullSpread | None = None
        self.notes: list[str] = []
        self.futures: list[Future] | None = None
        self.key: str = ""
        self.parts: dict[str, str] = {}
        if cache is not None:
            root = seed.entropy if isinstance(seed, np.random.SeedSequence) else seed
            self.key, self.parts = floor_key(scenario, root, method)
            m = scenario.model
            self.null, why = cache.load(
                self.key, self.parts, shape=(m.n_outputs, m.n_inputs), draws=scenario.null_runs
            )
            self.notes += [why] if why else []
        if self.null is None:
            self.futures = _submit(scenario, seed, method, scenario.null_runs, executor)

    def result(self) -> tuple[diagnose.NullSpread, FloorOrigin]:
        if self.null is not None and self.cache is not None:
            return self.null, FloorOrigin("loaded", str(self.cache.path(self.key)), tuple(self.notes))
        scn = self.scenario
        draws = _collect(self.futures, scn, self.seed, self.method, scn.null_runs)
        null, path = _spread_of(draws), None
        if self.cache is not None:
            about = {"scenario": scn.name, "method": self.method, "null_runs": scn.null_runs}
            try:
                path = str(self.cache.store(self.key, self.parts, null, about))
            except ScenarioError as exc:
                why = f"noise floor not cached: {exc}"
                warnings.warn(why, FloorCacheWarning, stacklevel=3)
                self.notes.append(why)
        return null, FloorOrigin("computed", path, tuple(self.notes))


def _warn(reasons, prefix: str = "") -> None:
    """An estimate's reasons for doubt through :mod:`warnings` too (they stay in the result)."""
    for w in reasons:
        warnings.warn(prefix + w, EstimateWarning, stacklevel=3)


def _baseline(scenario: Scenario, seed: Seed, baseline_seed: Seed | None, baseline, method: str):
    """``(record, estimate, seed)`` of the nominal baseline (all None without one)."""
    if scenario.baseline != "nominal":
        return None, None, None
    b_seed = seed if baseline_seed is None else baseline_seed
    if baseline is not None:
        return (*baseline, b_seed)
    b_rec = simulate_record(scenario, b_seed, plant=scenario.model)
    b_est = estimate_markov(scenario, b_rec, method)
    _warn(b_est.warnings, "baseline: ")
    return b_rec, b_est, b_seed


def _start_floor(scenario: Scenario, seed: Seed, method: str, null, cache, executor) -> _FloorJob | None:
    """The job of obtaining the floor when ``run_scenario`` must (``null=True``, ``null_runs > 0``)."""
    return _FloorJob(scenario, seed, method, cache, executor) if null is True and scenario.null_runs else None


def _given_floor(null) -> tuple[diagnose.NullSpread | None, FloorOrigin | None]:
    """A floor passed to ``run_scenario``, or none (``null_runs = 0``, ``null=None``: levels I)."""
    if isinstance(null, diagnose.NullSpread):
        return null, FloorOrigin("given")
    return None, None


def _diagnosis(scenario: Scenario, est, h0: np.ndarray, b_est, null: diagnose.NullSpread | None):
    """``(signatures, baseline signatures, diagnosis, verdict statistics)`` of the estimate ``est``
    (baseline ``b_est``)."""
    sig, stats = record_statistics(scenario.model, est.h, h0, noise_level(est))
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
    """
    seed = scenario.seed if seed is None else seed
    method = scenario.method if method is None else method
    t = {}
    t0 = time.perf_counter()
    job = _start_floor(scenario, seed, method, null, floor_cache, executor)
    t_floor = time.perf_counter() - t0
    t0 = time.perf_counter()
    h0 = scenario.model.markov(scenario.lags)
    rec = simulate_record(scenario, seed) if record is None else record
    t["simulate"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    est = estimate_markov(scenario, rec, method)
    _warn(est.warnings)
    t["identify"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    b_rec, b_est, b_seed = _baseline(scenario, seed, baseline_seed, baseline, method)
    t["baseline"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    null, origin = job.result() if job is not None else _given_floor(null)
    t["null"] = t_floor + time.perf_counter() - t0
    t0 = time.perf_counter()
    sig, b_sig, diag, stats = _diagnosis(scenario, est, h0, b_est, null)
    t["diagnose"] = time.perf_counter() - t0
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
