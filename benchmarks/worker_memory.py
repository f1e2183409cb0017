"""Memory of a Dask worker over a study: resident size and results held, every few runs.

    python benchmarks/worker_memory.py [SCENARIO] [--runs 60] [--every 10]

Starts a one-worker ``LocalCluster`` with the settings ``mpm montecarlo --local-cluster``
uses, submits the runs of one study as ``run_study`` does, and prints, every ``--every``
records, the worker's resident set size (from ``/proc``) and how many results it holds
(``len(worker.data)``).  Bounded memory means the results held stay near zero (the study
lets go of each future once its record is out) and the RSS levels off after the first runs
(caches, allocator arenas) instead of growing with the run count.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import dask
import distributed

from mpm_testbed.scenarios.montecarlo import study
from mpm_testbed.scenarios.montecarlo.executors import QUIET_DASK, worker_environ

ROOT = Path(__file__).resolve().parents[1]


def _rss_mb() -> float:
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _held(dask_worker) -> int:
    return len(dask_worker.data)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "tests" / "data" / "mc_small.toml"))
    ap.add_argument("--runs", type=int, default=60)
    ap.add_argument("--every", type=int, default=10)
    args = ap.parse_args()
    path = str(Path(args.scenario).resolve())
    scn = study.load_variant(path)
    with (
        worker_environ(),
        dask.config.set(QUIET_DASK),
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        ex = client.get_executor(pure=False)
        (addr,) = client.scheduler_info()["workers"]

        def sample(done: int) -> None:
            rss = client.run(_rss_mb)[addr]
            held = client.run(_held)[addr]
            print(f"{done:6d} runs  worker RSS {rss:8.1f} MB  results held {held:4d}", flush=True)

        sample(0)
        t0 = time.perf_counter()
        recs = study._execute(ex, list(range(args.runs)), path, scn.seed, scn.method, None)
        for done, rec in enumerate(recs, 1):
            if rec.error is not None:
                print(f"run {rec.run}: {rec.error}")
            if done % args.every == 0 or done == args.runs:
                sample(done)
        print(f"{args.runs} runs of {scn.name} ({scn.method}) in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
