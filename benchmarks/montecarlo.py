"""Speed of Monte Carlo studies: a local process pool, and the same runs through a Dask LocalCluster.

Targets: 1000 runs of Table 8 in <= 60 s with 2 local worker processes;
200 runs through a Dask ``LocalCluster`` give identical records with <= 20 % overhead
over the process pool.  Prints what it measures; asserts nothing about time.

    python benchmarks/montecarlo.py [--runs 1000] [--compare-runs 200] [--workers 2]
                                    [--method kernel] [--repeat 1] [--no-dask]

The first timing includes starting the workers (spawned interpreters importing
numpy, scipy and the package; a Dask cluster's scheduler and nannies): that is
what a user waits for.  The second starts the clock at the first submission
(pool workers still spawn lazily then; the Dask cluster is already up).
On a shared machine run it 2-3 times and take the best.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from mpm_testbed.scenarios.montecarlo.executors import open_executor
from mpm_testbed.scenarios.montecarlo.study import run_study, strip_timings

TABLE8 = Path(__file__).resolve().parents[1] / "scenarios" / "paper" / "table8.toml"


def _timed(runs: int, method: str | None, **kw):
    """Best wall time with start-up, best of the study alone (executor already up), and the study."""
    best, best_study, study = float("inf"), float("inf"), None
    for _ in range(kw.pop("repeat", 1)):
        t0 = time.perf_counter()
        with open_executor(**kw) as ex:
            study = run_study(TABLE8, runs, executor=ex, method=method)
        best = min(best, time.perf_counter() - t0)
        best_study = min(best_study, study.elapsed)
    return best, best_study, study


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=1000)
    p.add_argument("--compare-runs", type=int, default=200)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--method", default=None, help="default: the scenario's (kernel)")
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--no-dask", action="store_true")
    a = p.parse_args()

    wall, _, st = _timed(a.runs, a.method, workers=a.workers, repeat=a.repeat)
    per_run = [r["timings"]["total"] for r in st.records if r["error"] is None]
    mean = statistics.fmean(per_run)
    print(f"Table 8, method {st.method}, {a.workers} worker processes (BLAS pinned to 1 thread each)")
    print(f"  {a.runs} runs: {wall:.1f} s wall ({a.runs / wall:.2f} runs/s), {len(st.errors)} failed")
    print(f"  per run (in a worker): mean {mean:.3f} s, median {statistics.median(per_run):.3f} s")
    how = "measured" if a.runs == 1000 else f"projected from {a.runs}"
    print(f"  => 1000 runs: {1000 / a.runs * wall:.0f} s {how} (target <= 60 s)")
    need = 60 * a.workers / 1000
    print(f"  the target needs <= {need:.3f} s per run on {a.workers} workers ({mean / need:.1f}x faster)")
    if a.no_dask:
        return
    m = min(a.compare_runs, a.runs)
    pool_wall, pool_study, pool = _timed(m, a.method, workers=a.workers, repeat=a.repeat)
    dask_wall, dask_study, dk = _timed(m, a.method, workers=a.workers, local_cluster=True, repeat=a.repeat)
    same = [strip_timings(r) for r in pool.records] == [strip_timings(r) for r in dk.records]
    print(f"{m} runs, with start-up: process pool {pool_wall:.1f} s, Dask LocalCluster {dask_wall:.1f} s")
    print(f"  Dask overhead {100 * (dask_wall / pool_wall - 1):+.1f} % (target <= 20 %)")
    print(f"  the study alone (cluster already up): pool {pool_study:.1f} s, Dask {dask_study:.1f} s")
    print(f"  Dask overhead {100 * (dask_study / pool_study - 1):+.1f} %")
    print(f"  records identical (timings aside): {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
