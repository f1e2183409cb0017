"""The measured noise floor of a scenario: its verdict statistics over nominal records.

With ``[diagnosis] null_runs = B`` (default 30) the verdicts are tested against the
spread of their statistics over B further nominal records (:func:`null_spread`; seeds
``SeedSequence(s, spawn_key=(NULL_KEY, k))``, k < B), which holds the chance of any
false alarm in a run at ``thresholds.false_alarm`` and gives every channel its
detectability (see :mod:`diagnose.null`).  The floor does not depend on the mismatch:
:func:`.run.run_scenario` reads it from a :class:`.floor_cache.FloorCache` when given one
that holds it (and stores it there otherwise, :class:`FloorJob`), and measures its records
on an ``executor`` when given one, each record in one BLAS thread wherever it runs, so the
floor is the same bits on any number of workers.

Held hyperparameters.  Where the estimator can hold them (:func:`holds`: the kernel
estimator's per-output route, which a scenario naming no method gets past 64
channels), every record of the floor and every record judged against it is estimated
at the hyperparameters tuned on the floor's first record (:func:`floor_hold`), so the
floor measures the spread of one estimator over the data.  Each record's own
marginal-likelihood search moves them, and at 10x10 now and then far (a decay from 0.6
to 0.8 that frees a strong channel's tail): statistics with tails a 30-record floor
does not see, false alarms, and changes named after the wrong parameter.  The channels
the control model lacks are tuned on every record (the hold's ``free``): the first
record saw no response there, and a prior held at its noise would shrink one that
appears to nothing and let the output's other channels take it up; and a channel whose
dead time a record clearly shortens is tuned on that record (``identify.kernel``'s option
``hold``).  The hold travels with the floor (``NullSpread.estimator``), into its cache
file and a study's runs.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from concurrent.futures import Executor, Future

import numpy as np

from mpm_testbed import diagnose, identify
from mpm_testbed._warnings import FloorCacheWarning

from .errors import ScenarioError
from .floor_cache import FloorCache, FloorOrigin, floor_key
from .record import Seed, estimate_markov, noise_level, record_statistics, simulate_record
from .schema import Scenario

__all__ = [
    "NULL_KEY",
    "FloorJob",
    "floor_estimator",
    "floor_estimator_hold",
    "floor_hold",
    "given_floor",
    "holds",
    "null_draw",
    "null_seed",
    "null_spread",
    "start_floor",
]

# spawn-key prefix of the nominal records that measure the noise floor (Monte Carlo runs use keys below)
NULL_KEY = 2_000_000


def null_seed(seed: Seed, k: int) -> np.random.SeedSequence:
    """Seed of nominal record ``k`` of the noise floor of a run or study with root ``seed``."""
    entropy = seed.entropy if isinstance(seed, np.random.SeedSequence) else seed
    return np.random.SeedSequence(entropy, spawn_key=(NULL_KEY, k))


def holds(scenario: Scenario, method: str) -> bool:
    """Whether ``method`` on ``scenario`` holds its hyperparameters across the floor's records and
    the records judged against it (see the module doc)."""
    m = scenario.model
    opts = scenario.identification_options if method == scenario.method else {}
    return identify.holds(method, m.n_outputs, m.n_inputs, scenario.lags, **opts)


def floor_hold(scenario: Scenario, seed: Seed, method: str) -> dict:
    """The hyperparameters of the floor of root ``seed``: tuned on its first nominal record, with the
    channels the control model lacks ``free`` (tuned on every record; see the module doc)."""
    rec = simulate_record(scenario, null_seed(seed, 0), plant=scenario.model)
    hold = dict(estimate_markov(scenario, rec, method).info["hold"])
    absent = np.all(scenario.model.markov(scenario.lags) == 0, axis=0)
    hold["free"] = (np.asarray(hold["free"], dtype=bool) | absent).tolist()
    return hold


def null_draw(scenario: Scenario, seed: Seed, method: str, hold=None) -> diagnose.VerdictStatistics:
    """The verdict statistics of one independent nominal record (the control model as the plant),
    estimated with the floor's ``hold`` (:func:`floor_hold`) when it has one."""
    h0 = scenario.model.markov(scenario.lags)
    rec = simulate_record(scenario, seed, plant=scenario.model)
    est = estimate_markov(scenario, rec, method, hold)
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
    hold = _hold_here(_submit_hold(scenario, seed, method, executor), scenario, seed, method)
    futures = _submit(scenario, seed, method, runs, executor, hold)
    return _spread_of(_collect(futures, scenario, seed, method, runs, hold), hold)


def _submit_hold(scenario: Scenario, seed: Seed, method: str, executor: Executor | None):
    """The future of the floor's hold on ``executor`` (None without one or without a hold)."""
    if executor is None or not holds(scenario, method):
        return None
    return executor.submit(floor_hold, scenario, seed, method)


def _hold_here(future: Future | None, scenario: Scenario, seed: Seed, method: str) -> dict | None:
    """The floor's hold: from ``future``, or computed here in one BLAS thread; None without one."""
    if future is not None:
        return future.result()
    if not holds(scenario, method):
        return None
    from .montecarlo.executors import single_blas_thread_here

    with single_blas_thread_here():
        return floor_hold(scenario, seed, method)


def _submit(scenario: Scenario, seed: Seed, method: str, runs: int, executor: Executor | None, hold=None):
    """The futures of the floor's ``runs`` records on ``executor`` (None without one: computed later)."""
    if executor is None:
        return None
    return [executor.submit(null_draw, scenario, null_seed(seed, k), method, hold) for k in range(runs)]


def _collect(
    futures: list[Future] | None, scenario: Scenario, seed: Seed, method: str, runs: int, hold=None, tick=None
):
    """The floor's records, in order: from ``futures``, or computed here in one BLAS thread (the bits
    a pinned worker computes); ``tick()`` (when given) after each."""

    def counted(draw):
        if tick is not None:
            tick()
        return draw

    if futures is not None:
        try:
            return [counted(f.result()) for f in futures]
        finally:
            for f in futures:
                f.cancel()
    from .montecarlo.executors import single_blas_thread_here

    with single_blas_thread_here():
        return [counted(null_draw(scenario, null_seed(seed, k), method, hold)) for k in range(runs)]


def _spread_of(draws: list[diagnose.VerdictStatistics], hold=None) -> diagnose.NullSpread:
    """The spread of ``draws`` (estimated with ``hold``) as its JSON form reads back (infinities as
    NaN), so a floor computed here and one read from a file or a study's record give the same verdicts."""
    spread = diagnose.NullSpread.from_statistics(draws, floor_estimator(hold))
    return diagnose.NullSpread.from_dict(spread.to_dict())


def floor_estimator(hold: dict | None) -> dict | None:
    """The ``NullSpread.estimator`` of a floor whose records were estimated with ``hold``."""
    return None if hold is None else {"hold": hold}


def floor_estimator_hold(null) -> dict | None:
    """The hold a floor's records were estimated with (None: none, or no measured floor)."""
    if not isinstance(null, diagnose.NullSpread) or not null.estimator:
        return None
    return null.estimator.get("hold")


def _measuring(scenario: Scenario, cache: FloorCache | None, executor: Executor | None) -> str:
    """The line :class:`FloorJob` gives ``notify`` before it measures a floor."""
    where = "on worker processes" if executor is not None else "in this process"
    kept = (
        f"kept in {cache.directory} for later runs of this plant, settings and seed, whatever their mismatch"
        if cache is not None
        else "not kept (no floor cache)"
    )
    return f"measuring the noise floor: {scenario.null_runs} nominal records {where}; {kept}"


class FloorJob:
    """The noise floor of one run being obtained: read from ``cache``, or measured (on ``executor``,
    started at once so it overlaps the run's own records) and then stored in ``cache``.

    ``notify`` (when given) is called with one line saying that the floor is being measured, once,
    when the run starts waiting for the floor's records: after the floor's hold (an estimate of its
    first record) or, without one, after the run's own records and estimates - so a scenario the
    estimator refuses fails with its error alone, not after a promise of work.  On a plant's first
    run the floor is most of the run's time; a user should not wait on it unawares.  What ``notify``
    returns, if callable, is called once per record of the floor as it is collected (in order: a
    progress count)."""

    def __init__(
        self,
        scenario: Scenario,
        seed: Seed,
        method: str,
        cache: FloorCache | None,
        executor: Executor | None,
        notify: Callable[[str], object] | None = None,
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
        self.executor = executor
        self._notify = notify
        self._tick: Callable[[], object] | None = None
        self._hold: dict | None = None
        self._hold_future: Future | None = None
        self._holds = self.null is None and holds(scenario, method)
        if self.null is None and self._holds:  # the records wait for the hold (hold())
            self._hold_future = _submit_hold(scenario, seed, method, executor)
        elif self.null is None:
            self.futures = _submit(scenario, seed, method, scenario.null_runs, executor)

    def hold(self) -> dict | None:
        """The hold the run's own records are estimated with (None: the floor holds none).  Computing
        the floor's hold, here or from its worker, starts its other records."""
        if self.null is not None:
            return floor_estimator_hold(self.null)
        if self._holds and self._hold is None:
            self._hold = _hold_here(self._hold_future, self.scenario, self.seed, self.method)
            scn = self.scenario
            self.futures = _submit(scn, self.seed, self.method, scn.null_runs, self.executor, self._hold)
            self._announce()
        return self._hold

    def _announce(self) -> None:
        """Say once, through ``notify``, that the floor is being measured."""
        if self._notify is not None:
            tick = self._notify(_measuring(self.scenario, self.cache, self.executor))
            self._tick = tick if callable(tick) else None
            self._notify = None

    def result(self) -> tuple[diagnose.NullSpread, FloorOrigin]:
        if self.null is not None and self.cache is not None:
            return self.null, FloorOrigin("loaded", str(self.cache.path(self.key)), tuple(self.notes))
        scn = self.scenario
        hold = self.hold()
        self._announce()
        draws = _collect(self.futures, scn, self.seed, self.method, scn.null_runs, hold, self._tick)
        null, path = _spread_of(draws, hold), None
        if self.cache is not None:
            about = {"scenario": scn.name, "method": self.method, "null_runs": scn.null_runs}
            try:
                path = str(self.cache.store(self.key, self.parts, null, about))
            except ScenarioError as exc:
                why = f"noise floor not cached: {exc}"
                warnings.warn(why, FloorCacheWarning, stacklevel=3)
                self.notes.append(why)
        return null, FloorOrigin("computed", path, tuple(self.notes))


def start_floor(scenario: Scenario, seed: Seed, method: str, null, cache, executor, notify=None):
    """The :class:`FloorJob` of obtaining the floor when ``run_scenario`` must (``null=True``,
    ``null_runs > 0``), else None; ``notify`` as :class:`FloorJob`'s."""
    if null is not True or not scenario.null_runs:
        return None
    return FloorJob(scenario, seed, method, cache, executor, notify)


def given_floor(null) -> tuple[diagnose.NullSpread | None, FloorOrigin | None]:
    """A floor passed to ``run_scenario``, or none (``null_runs = 0``, ``null=None``: levels I)."""
    if isinstance(null, diagnose.NullSpread):
        return null, FloorOrigin("given")
    return None, None
