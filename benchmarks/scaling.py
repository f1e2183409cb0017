"""Benchmark: cost and accuracy of the default estimator on random FOPTD plants of growing size.

Per plant size (outputs x inputs), one ``mpm run`` pipeline through the library
(:func:`mpm_testbed.scenarios.run.run_scenario`: the monitored closed loop with a
+60 % time-constant change on channel p11, the nominal baseline loop, both
estimates with the estimator a scenario naming none gets at that size
(``scenarios.methods.default_method``: ``foptd`` up to 64 channels, ``kernel`` beyond), the
diagnosis), 3000 samples,
80 lags, MPC (move weight 0.05, inputs within ±5, moves within ±1: the
defaults suit Wood-Berry's gains of 6-19, these gains of 1-2), measurement noise 0.03, random-step
setpoints (amplitude 1, dwell 30-90).

The random plant (:func:`random_plant`, seeded ``numpy.random.Generator``):
time constants uniform in [5, 30] samples, delays whole in [0, 8] samples, the
"diagonal" gain (input ``i mod inputs`` for output ``i``) uniform in [1, 2] with a
random sign, the others uniform in [-0.6, 0.6] / sqrt(inputs) (diagonally
dominant at every size, so the MPC stays well posed).

Each size runs in a fresh subprocess, so its peak resident memory
(``ru_maxrss``; tracemalloc misses BLAS workspaces) is its own.  Three pipelines per size:
the first ``mpm run`` with the measured noise floor (``--null-runs`` nominal records, default
30, simulated and estimated here, stored in an empty floor cache), the rerun that loads the
floor from that cache (the cost of every later ``mpm run`` of the plant, whatever its
mismatch), and a first run whose floor records run on ``--workers`` processes (default 2; 0
skips it; the benchmark checks that its floor is the same bits).  Printed per size: wall and
CPU seconds per estimate (mean of the cached rerun's two), wall seconds of the three runs and
CPU seconds of this process for the first and the cached one (CPU time is what contention on a
shared machine does not inflate; the workers' CPU is not counted), and peak memory.  Then the
accuracy, of the cached rerun: mean η0 of the nominal estimate against the TRUE plant's Markov
parameters over all channels, over the channels whose response is above the noise (steady-state
|gain| at least 5x the noise std), over the dominant channels and over the channels whose status
with the floor is not ``inconclusive``; whether the +60 % time constant on p11 was found, and how
many other channels the diagnosis flags as mismatched (false alarms: only p11 changed).  Last, the
exponent ``b`` of a least-squares fit ``CPU time per estimate ~ a n^b`` over the square sizes 4..20,
one per estimator that ran (a fit across the switch from ``foptd`` to ``kernel`` would mix two
estimators' costs; CPU time: the exponent should not depend on what else the machine runs).

BLAS runs single-threaded (the 2-core machine is shared) unless
OPENBLAS_NUM_THREADS / OMP_NUM_THREADS are set.

    python benchmarks/scaling.py [--sizes 2 4 6 8 10 15 20 5x20] [--seed 1]
                                 [--method default|kernel|foptd|...] [--route auto|coupled|per_output]
                                 [--null-runs 30] [--workers 2]

A size is ``n`` (n x n) or ``INPUTSxOUTPUTS`` (``5x20``: 5 inputs, 20 outputs).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

SAMPLES = 3000
LAGS = 80
NOISE = 0.03
TC_CHANGE = 0.6
# Move weight and bounds for gains of order 1 (the defaults suit Wood-Berry's gains of 6-19).
MPC = {"move_weight": 0.05, "u_min": -5.0, "u_max": 5.0, "du_max": 1.0}
# A channel is "above the noise" when its steady-state gain is at least this many noise std.
LIVE_GAIN = 5.0
DEFAULT_SIZES = ("2", "4", "6", "8", "10", "15", "20", "5x20")


def random_plant(n_out: int, n_in: int, rng: np.random.Generator) -> dict:
    """A random FOPTD model table (``[model]`` of a scenario): see the module doc."""
    gain = rng.uniform(-0.6, 0.6, (n_out, n_in)) / np.sqrt(n_in)
    for i in range(n_out):
        gain[i, i % n_in] = rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 2.0)
    return {
        "sample_time": 1.0,
        "inputs": [f"u{j + 1}" for j in range(n_in)],
        "outputs": [f"y{i + 1}" for i in range(n_out)],
        "gain": gain.round(4).tolist(),
        "time_constant": rng.uniform(5.0, 30.0, (n_out, n_in)).round(2).tolist(),
        "delay": rng.integers(0, 9, (n_out, n_in)).astype(float).tolist(),
    }


def scenario_doc(n_out: int, n_in: int, seed: int, method: str, options: dict | None = None) -> dict:
    """The scenario of one size: random plant, +60 % time constant on p11, nominal baseline."""
    tc = np.zeros((n_out, n_in))
    tc[0, 0] = TC_CHANGE
    return {
        "name": f"scaling_{n_in}x{n_out}",
        "seed": seed,
        "samples": SAMPLES,
        "model": random_plant(n_out, n_in, np.random.default_rng([seed, n_out, n_in])),
        "noise": {"std": NOISE},
        "setpoints": {"kind": "random_steps", "amplitude": 1.0, "dwell": [30, 90]},
        "mpc": dict(MPC),
        "identification": {
            **({} if method == "default" else {"method": method}),
            "lags": LAGS,
            "options": dict(options or {}),
        },
        "diagnosis": {"baseline": "nominal"},
        "mismatch": {"time_constant": tc.tolist()},
    }


def eta0(h: np.ndarray, h0: np.ndarray) -> np.ndarray:
    """Eq. (18) per channel: ``Σ_k |h_k - h0_k| / Σ_k |h0_k|``, shape (outputs, inputs)."""
    return np.abs(h - h0).sum(axis=0) / np.abs(h0).sum(axis=0)


def child(n_out: int, n_in: int, seed: int, method: str, options: dict, workers: int, null_runs: int) -> dict:
    """One size, in this process: the numbers of one line of the table.

    Three ``mpm run`` pipelines of the same scenario: the first with a measured noise floor
    (``null_runs`` nominal records, here, into an empty floor cache), the rerun that reads the
    floor back from that cache (what every later ``mpm run`` of the plant costs, whatever its
    mismatch), and with ``workers`` > 0 a first run whose floor records run on that many worker
    processes (``--workers``; another empty cache).  The per-estimate figures and the accuracy
    are of the cached rerun (two estimates, the monitored record and the nominal baseline).
    """
    import tempfile

    from mpm_testbed import identify
    from mpm_testbed.scenarios.floor_cache import FloorCache
    from mpm_testbed.scenarios.montecarlo.executors import open_executor
    from mpm_testbed.scenarios.run import run_scenario
    from mpm_testbed.scenarios.schema import scenario_from_dict

    doc = scenario_doc(n_out, n_in, seed, method, options)
    doc["diagnosis"]["null_runs"] = null_runs
    sc = scenario_from_dict(doc)
    tmp = tempfile.TemporaryDirectory(prefix="mpm-scaling-")
    cache = FloorCache(Path(tmp.name) / "floors")
    first = _timed(lambda: run_scenario(sc, floor_cache=cache))[1:] if null_runs else (None, None)
    est_cpu: list[float] = []
    estimate = identify.estimate

    def timed(*args, **kw):  # the pipeline calls identify.estimate once per record
        c = _cpu()
        out = estimate(*args, **kw)
        est_cpu.append(_cpu() - c)
        return out

    identify.estimate = timed
    res, total, cpu = _timed(lambda: run_scenario(sc, floor_cache=cache))
    identify.estimate = estimate
    parallel = None
    if null_runs and workers:
        with open_executor(workers) as ex:
            parallel = _timed(
                lambda: run_scenario(sc, floor_cache=FloorCache(Path(tmp.name) / "w"), executor=ex)
            )
        assert parallel[0].diagnosis.null.to_dict() == res.diagnosis.null.to_dict(), (
            "floor differs on workers"
        )
    tmp.cleanup()
    assert res.floor_origin is None or res.floor_origin.how == "loaded"
    return {
        "size": f"{n_in}x{n_out}",
        "n_out": n_out,
        "n_in": n_in,
        "estimate_s": 0.5 * (res.estimate.elapsed + res.baseline_estimate.elapsed),
        "estimate_cpu_s": float(np.mean(est_cpu)),
        "run_s": total,
        "run_cpu_s": cpu,
        "first_s": first[0],
        "first_cpu_s": first[1],
        "workers_s": None if parallel is None else parallel[1],
        "maxrss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
        **accuracy(sc, res, n_out, n_in),
        "route": _route(res),
    }


def _timed(work):
    """``(result, wall s, CPU s of this process)`` of ``work()``."""
    t0, c0 = time.perf_counter(), _cpu()
    out = work()
    return out, time.perf_counter() - t0, _cpu() - c0


def _route(res) -> str:
    return (
        res.estimate.info.get("route", "coupled") if res.estimate.method == "kernel" else res.estimate.method
    )


def accuracy(sc, res, n_out: int, n_in: int) -> dict:
    """η0 of the nominal estimate against the true plant, the +60 % on p11, and the other flags."""
    h0 = sc.model.markov(LAGS)
    e = eta0(np.asarray(res.baseline_estimate.h), h0)
    live = np.abs(sc.model.gain) >= LIVE_GAIN * NOISE
    dominant = np.zeros(e.shape, dtype=bool)
    dominant[np.arange(n_out), np.arange(n_out) % n_in] = True
    diag = res.diagnosis
    decided = np.zeros(e.shape, dtype=bool)  # channels whose status is not inconclusive
    for name, v in diag.channels.items():
        decided[sc.model.channel_index(name)] = v.as_dict().get("status") != "inconclusive"
    p11 = diag.channels["p11"]
    return {
        "eta0_all": float(e.mean()),
        "eta0_live": float(e[live].mean()),
        "eta0_dominant": float(e[dominant].mean()),
        "eta0_decided": float(e[decided].mean()) if decided.any() else float("nan"),
        "decided": int(decided.sum()),
        "live": int(live.sum()),
        "tc_found": p11.time_constant == "changed",
        # channels other than p11 flagged as mismatched (false alarms: only p11 changed)
        "false_flags": int(sum(v.mismatch for name, v in diag.channels.items() if name != "p11")),
    }


def _cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def _parse_size(s: str) -> tuple[int, int]:
    if "x" in s:
        n_in, n_out = (int(v) for v in s.split("x"))
    else:
        n_in = n_out = int(s)
    return n_out, n_in


def fitted_exponents(rows: list[dict]) -> dict[str, float]:
    """Per estimator (the ``route`` column), ``b`` of ``time ~ a n^b`` (least squares in logs) over
    its square sizes 4 <= n <= 20; estimators with fewer than two such sizes are left out."""
    out = {}
    for route in dict.fromkeys(r["route"] for r in rows):
        pts = [
            (r["n_out"], r["estimate_cpu_s"])
            for r in rows
            if r["route"] == route and r["n_out"] == r["n_in"] and 4 <= r["n_out"] <= 20
        ]
        if len(pts) >= 2:
            n, t = np.log(np.array(pts, dtype=float)).T
            out[route] = float(np.polyfit(n, t, 1)[0])
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", nargs="+", default=list(DEFAULT_SIZES))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument(
        "--method", default="default", help="estimator (default: the one a scenario naming none gets)"
    )
    p.add_argument(
        "--route", choices=("auto", "coupled", "per_output"), help="kernel's stage-2 route (default: auto)"
    )
    p.add_argument("--null-runs", type=int, default=30, help="nominal records of the noise floor (0: none)")
    p.add_argument("--workers", type=int, default=2, help="workers of the --workers first run (0: skip it)")
    p.add_argument("--child", nargs=2, type=int, metavar=("OUTPUTS", "INPUTS"), help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        opts = {"route": a.route} if a.route else {}
        print(json.dumps(child(a.child[0], a.child[1], a.seed, a.method, opts, a.workers, a.null_runs)))
        return
    print(f"cost (wall s unless CPU; {a.null_runs} floor records; first runs into an empty floor cache)")
    print(
        f"{'plant':>6} {'route':>10} {'s/estimate':>10} {'CPU s/est':>9}"
        f" {'first run s':>11} {'first CPU s':>11} {f'--workers {a.workers} s':>12}"
        f" {'cached run s':>12} {'cached CPU s':>12} {'peak GB':>7}"
    )
    rows = []
    for s in a.sizes:
        n_out, n_in = _parse_size(s)
        cmd = [sys.executable, __file__, "--child", str(n_out), str(n_in), "--seed", str(a.seed)]
        cmd += ["--method", a.method] + (["--route", a.route] if a.route else [])
        cmd += ["--null-runs", str(a.null_runs), "--workers", str(a.workers)]
        out = subprocess.run(cmd, capture_output=True, text=True)
        if out.returncode != 0:
            print(f"{s:>6} failed: {out.stderr.strip().splitlines()[-1] if out.stderr else out.returncode}")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(r)
        print(
            f"{r['size']:>6} {r['route']:>10} {r['estimate_s']:10.2f} {r['estimate_cpu_s']:9.2f}"
            f" {_num(r['first_s'], 11)} {_num(r['first_cpu_s'], 11)} {_num(r['workers_s'], 12)}"
            f" {r['run_s']:12.1f} {r['run_cpu_s']:12.1f} {r['maxrss_gb']:7.2f}",
            flush=True,
        )
    for route, b in fitted_exponents(rows).items():
        print(f"fitted exponent of CPU s/estimate vs n over the square sizes 4..20, {route}: {b:.2f}")
    print("\naccuracy (eta0 of the nominal estimate against the true plant; verdicts with the floor)")
    print(
        f"{'plant':>6} {'eta0 all':>8} {'above noise':>11} {'dominant':>8} {'not inconclusive':>16}"
        f" {'channels':>8} {'+60% T p11':>10} {'other flagged':>13}"
    )
    for r in rows:
        print(
            f"{r['size']:>6} {r['eta0_all']:8.3f} {r['eta0_live']:11.3f} {r['eta0_dominant']:8.3f}"
            f" {r['eta0_decided']:16.3f} {r['decided']:>4d}/{r['n_out'] * r['n_in']:<3d}"
            f" {'found' if r['tc_found'] else 'missed':>10} {r['false_flags']:13d}"
        )


def _num(v, width: int) -> str:
    return f"{'-':>{width}}" if v is None else f"{v:{width}.1f}"


if __name__ == "__main__":
    main()
