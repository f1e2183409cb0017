"""Benchmark: what one noise-floor record costs, by plant size, and how each part grows.

A first ``mpm run`` of a plant measures its noise floor: ``null_runs`` (default 30) nominal
records, each a closed loop and an estimate at the floor's held hyperparameters, after one
estimate that tunes them (the hold).  ``benchmarks/scaling.py`` times whole runs; this script
times the parts, so the floor's cost can be read against a target before it is run:

- ``loop``: the closed loop of one nominal record (plant, MPC, 3000 samples);
- ``tuned``: the estimate that tunes the hold (the floor's first record);
- ``held``: an estimate of another nominal record at the hold (each of the floor's records,
  and the two records of every run judged against it);
- ``floor on 2 cores``: ``tuned + loop + null_runs * (loop + held) / 2``, the floor's CPU
  seconds spread over two workers with nothing lost, a lower bound of a first run's wall time
  on a 2-core machine (the run's own records come on top).

The plants are ``benchmarks/scaling.py``'s (random FOPTD, same seeds), estimated by the kernel
estimator's per-output route at every size (the route that holds hyperparameters; at 64
channels and below the default is ``foptd``, whose floor holds none).  CPU seconds of this
process (one BLAS thread), so other jobs on the machine do not inflate them.  Last, the
exponent ``b`` of a least-squares fit ``CPU s ~ a n^b`` of each part over the sizes given, and
over those from 8 on (where the ``n (n L)^3`` algebra of the per-output route dominates).

    python benchmarks/record_cost.py [--sizes 4 6 8 10 15 20] [--null-runs 30]
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from scaling import scenario_doc  # noqa: E402

from mpm_testbed.scenarios.floor import null_seed  # noqa: E402
from mpm_testbed.scenarios.record import estimate_markov, simulate_record  # noqa: E402
from mpm_testbed.scenarios.schema import scenario_from_dict  # noqa: E402

PARTS = ("loop", "tuned", "held")


def _cpu(f):
    t = time.process_time()
    out = f()
    return out, time.process_time() - t


def measure(n: int, seed: int) -> dict[str, float]:
    """CPU seconds of the parts of one floor record on the ``n x n`` plant of ``scaling.py``."""
    sc = scenario_from_dict(scenario_doc(n, n, seed, "kernel", {"route": "per_output"}))
    rec0 = simulate_record(sc, null_seed(seed, 0), plant=sc.model)
    est0, tuned = _cpu(lambda: estimate_markov(sc, rec0, "kernel"))
    hold = dict(est0.info["hold"])
    rec, loop = _cpu(lambda: simulate_record(sc, null_seed(seed, 1), plant=sc.model))
    _, held = _cpu(lambda: estimate_markov(sc, rec, "kernel", hold=hold))
    return {"loop": loop, "tuned": tuned, "held": held}


def exponent(sizes, values) -> float:
    """``b`` of the least-squares fit ``values ~ a sizes^b`` in log-log."""
    return float(np.polyfit(np.log(sizes), np.log(values), 1)[0])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", nargs="+", type=int, default=[4, 6, 8, 10, 15, 20])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--null-runs", type=int, default=30)
    args = p.parse_args(argv)
    warnings.simplefilter("ignore")  # estimate warnings of weak channels: not what is timed
    print("CPU s of one noise-floor record (kernel, per-output route; 3000 samples, 80 lags)")
    print(f"{'plant':>6} {'loop':>7} {'tuned':>7} {'held':>7} {'floor on 2 cores':>17}")
    rows = []
    for n in args.sizes:
        r = measure(n, args.seed)
        rows.append(r)
        floor = r["tuned"] + r["loop"] + args.null_runs * (r["loop"] + r["held"]) / 2
        print(f"{n:>3}x{n:<2} {r['loop']:7.2f} {r['tuned']:7.2f} {r['held']:7.2f} {floor:17.1f}", flush=True)
    sizes = np.array(args.sizes, dtype=float)
    late = sizes >= 8
    for part in PARTS:
        v = np.array([r[part] for r in rows])
        line = f"fitted exponent of {part} CPU s vs n: {exponent(sizes, v):.2f} over {args.sizes}"
        if late.sum() >= 2 and not late.all():
            line += f", {exponent(sizes[late], v[late]):.2f} from 8 on"
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
