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
"""

from __future__ import annotations

import warnings
from concurrent.futures import Executor, Future

import numpy as np

from mpm_testbed import diagnose
from mpm_testbed._warnings import FloorCacheWarning

from .errors import ScenarioError
from .floor_cache import FloorCache, FloorOrigin, floor_key
from .record import Seed, estimate_markov, noise_level, record_statistics, simulate_record
from .schema import Scenario

__all__ = ["NULL_KEY", "FloorJob", "given_floor", "null_draw", "null_seed", "null_spread", "start_floor"]

# spawn-key prefix of the nominal records that measure the noise floor (Monte Carlo runs use keys below)
NULL_KEY = 2_000_000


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


class FloorJob:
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


def start_floor(scenario: Scenario, seed: Seed, method: str, null, cache, executor) -> FloorJob | None:
    """The job of obtaining the floor when ``run_scenario`` must (``null=True``, ``null_runs > 0``)."""
    return FloorJob(scenario, seed, method, cache, executor) if null is True and scenario.null_runs else None


def given_floor(null) -> tuple[diagnose.NullSpread | None, FloorOrigin | None]:
    """A floor passed to ``run_scenario``, or none (``null_runs = 0``, ``null=None``: levels I)."""
    if isinstance(null, diagnose.NullSpread):
        return null, FloorOrigin("given")
    return None, None
