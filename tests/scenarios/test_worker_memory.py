"""What a Monte Carlo worker keeps: a record of plain values per run, bounded caches, no held results.

A run's record is all that flows back from a worker, so it must hold no arrays; the per-process
caches (validated scenarios, mapped tolerances) must stay bounded however many variants a study
(a power sweep) loads; and the study must let go of each future once its record is out, since
a Dask worker keeps a result in memory while a reference to its future lives.
"""

from __future__ import annotations

import gc
import pickle
import weakref
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from mpm_testbed.scenarios import run as run_mod
from mpm_testbed.scenarios.montecarlo import study as study_mod
from mpm_testbed.scenarios.montecarlo.executors import open_executor
from mpm_testbed.scenarios.montecarlo.study import load_variant, run_one
from mpm_testbed.scenarios.tolerance import ParameterChange

SMALL = str((Path(__file__).parents[1] / "data" / "mc_small.toml").resolve())


def test_a_record_holds_plain_values_only():
    with open_executor(0):
        rec = run_one(SMALL, 0, 1)
    assert rec.error is None and len(rec.channels) == 4
    blob = pickle.dumps(rec)
    assert b"numpy" not in blob  # no array and no numpy scalar travels back from a worker
    assert pickle.loads(blob).to_json() == rec.to_json()


def test_validated_scenarios_cache_is_bounded():
    study_mod._VALIDATED.clear()
    for k in range(study_mod._VALIDATED_MAX + 10):
        scn = load_variant(SMALL, {"p11": {"gain": 0.001 * (k + 1)}})
        assert scn.mismatch["gain"][0, 0] == 0.001 * (k + 1)  # never a stale variant
        assert len(study_mod._VALIDATED) <= study_mod._VALIDATED_MAX


def test_mapped_tolerance_cache_is_bounded():
    model = load_variant(SMALL).model
    run_mod._TOLERANCES.clear()
    for k in range(run_mod._TOLERANCES_MAX + 10):
        change = ParameterChange.from_dict({"gain": 0.01 * (k + 1)})
        tol = run_mod.mapped_tolerance(model, 10, change)
        assert tol is run_mod.mapped_tolerance(model, 10, ParameterChange.from_dict({"gain": 0.01 * (k + 1)}))
        assert len(run_mod._TOLERANCES) <= run_mod._TOLERANCES_MAX


class _Tracking(ThreadPoolExecutor):
    """A thread pool that remembers (weakly) the future of each run index."""

    def __init__(self) -> None:
        super().__init__(max_workers=2)
        self.refs: dict[int, weakref.ref] = {}

    def submit(self, fn, /, *args, **kwargs):
        fut = super().submit(fn, *args, **kwargs)
        self.refs[args[1]] = weakref.ref(fut)
        return fut


def _index(path, k, root, method, mismatch, null=None):
    return k


def test_study_lets_go_of_each_future_once_its_record_is_out(monkeypatch):
    monkeypatch.setattr(study_mod, "run_one", _index)
    with _Tracking() as ex:
        records = study_mod._execute(ex, [0, 1, 2, 3], "unused.toml", 1, "varx", None, None)
        first = next(records)
        gc.collect()
        assert ex.refs[first]() is None  # its record is out: nothing holds the future
        rest = list(records)
    assert sorted([first, *rest]) == [0, 1, 2, 3]
