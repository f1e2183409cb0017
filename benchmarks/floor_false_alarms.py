"""Per-run false alarms of the floor verdicts, measured against several independent noise floors.

    python benchmarks/floor_false_alarms.py SCENARIO [--records 130] [--floor 30] [--workers 2] [--seed 0]

A Monte Carlo study measures one floor (``null_runs`` nominal records) and decides every run against
it, so its nominal clean rate is that of *one* floor draw: a floor whose 30 records happen to miss a
heavy tail flags more, one that caught it flags less.  This draws ``--records`` independent nominal
records of the scenario's control model once (estimates kept), then for each disjoint window of
``--floor`` records builds the floor from it and decides every other record against it, and prints per
floor the runs with any flag (and which channels), and the share of channel verdicts inconclusive.
The mean over floors estimates the per-run false-alarm rate the family-wise level promises to hold.
Records are seeded ``SeedSequence(seed, spawn_key=(3_000_000, k))``, apart from any study's floor.
Where the estimator holds its hyperparameters (``scenarios.floor.holds``: the kernel past 64 channels),
every record is estimated at the hold a study's floor of root ``--seed`` would use
(``scenarios.floor.floor_hold``), as the records of a run and of its floor are.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from mpm_testbed import diagnose
from mpm_testbed.scenarios import run as R
from mpm_testbed.scenarios.floor import floor_hold, holds
from mpm_testbed.scenarios.montecarlo import load_variant

_KEY = 3_000_000


def _record(path: str, seed: int, k: int, hold=None):
    """Estimate ``(h, stderr or None)`` of nominal record ``k`` (the control model as the plant)."""
    scn = load_variant(path)
    rec = R.simulate_record(scn, np.random.SeedSequence(seed, spawn_key=(_KEY, k)), plant=scn.model)
    est = R.estimate_markov(scn, rec, scn.method, hold)
    return np.asarray(est.h), R.noise_level(est)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario")
    ap.add_argument("--records", type=int, default=130)
    ap.add_argument("--floor", type=int, default=30, help="records per floor (the scenario's null_runs)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if not 5 <= args.floor < args.records:
        ap.error(f"--floor {args.floor}: give at least 5 and fewer than --records {args.records}")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # for the workers: one BLAS thread each
    path = str(os.path.abspath(args.scenario))
    scn = load_variant(path)
    t0 = time.perf_counter()
    n = args.records
    hold = floor_hold(scn, args.seed, scn.method) if holds(scn, scn.method) else None
    with ProcessPoolExecutor(max(args.workers, 1)) as ex:
        est = list(ex.map(_record, [path] * n, [args.seed] * n, range(n), [hold] * n))
    drawn = time.perf_counter() - t0
    h0 = scn.model.markov(scn.lags)
    parts = [R.record_statistics(scn.model, h, h0, se) for h, se in est]
    absent = [diagnose.absent_channels(h, h0, se) for h, se in est]
    floors = range(0, n - args.floor + 1, args.floor)
    print(f"# {scn.name}: {n} nominal records ({drawn:.0f} s), floors of {args.floor} at {list(floors)}")
    rates = []
    for a in floors:
        null = diagnose.NullSpread.from_statistics([parts[k][1] for k in range(a, a + args.floor)])
        flagged, inconclusive = [], []
        for k in (k for k in range(n) if not a <= k < a + args.floor):
            sig, stats = parts[k]
            d = R.diagnose_record(scn, est[k][0], sig, stats, absent[k], null)
            if d.mismatched:
                flagged.append(f"{k}:{'+'.join(d.mismatched)}")
            inconclusive.append(len(d.inconclusive) / max(len(d.channels), 1))
        tested = n - args.floor
        rates.append(len(flagged) / tested)
        print(
            f"floor at {a:4d}: {len(flagged):3d} of {tested} runs flagged ({100 * rates[-1]:.1f} %);"
            f" inconclusive {100 * np.mean(inconclusive):.1f} %  {' '.join(flagged)}"
        )
    print(f"mean over {len(rates)} floors: {100 * np.mean(rates):.2f} % of nominal runs flagged")
    return 0


if __name__ == "__main__":
    sys.exit(main())
