"""Benchmark: Markov-parameter accuracy and speed of the `identify` estimators.

Wood–Berry nominal case (no mismatch, Eq. 20) under the project's MPC with
default settings, 3000 samples, measurement noise 0.032, random-step setpoints
(amplitude 1, dwell 30-90), feed-flow disturbance F (random steps 0.1, dwell
50-200) through the disturbance block; seeds 0..19 by ``default_rng(seed)``.

Prints, per estimator, mean and max η0 per channel (Eq. 18:
η = Σ|h - h0| / Σ|h0| against the true Markov parameters, 80 lags) and the
seconds per estimate (mean and best).  Targets: best estimator mean
η0 <= 0.05 in every channel; <= 0.2 s for subspace and VARX, <= 1 s for the
kernel method on a 2-core machine; for Monte Carlo studies ~0.04-0.06 s for
the default kernel (fir, DC).  The paper's single nominal run (Table 1):
0.079, 0.075, 0.219, 0.128.

BLAS runs single-threaded unless OPENBLAS_NUM_THREADS / OMP_NUM_THREADS are
set: on the shared 2-core machine threaded BLAS oversubscribes and the timings
become meaningless.  The script re-executes itself with glibc's malloc thresholds
of a Monte Carlo worker (``scenarios.montecarlo.executors.WORKER_MALLOC``) unless they are set,
so its seconds per estimate are what a study's workers see (~10 % less than with
glibc's defaults).

``--no-disturbance`` drops F (measurement noise only); ``--only kernel`` runs only the
estimators whose label starts with "kernel" (repeatable; any label prefix).

    python benchmarks/identification.py [--seeds 20] [--samples 3000] [--controller mpc|pi] [--no-disturbance]
                                        [--only LABEL-PREFIX ...]
"""

from __future__ import annotations

import os
import sys

from mpm_testbed.scenarios.montecarlo.executors import (  # stdlib only: numpy is not loaded yet
    BLAS_VARIABLES,
    WORKER_MALLOC,
)

for _var in BLAS_VARIABLES:
    os.environ.setdefault(_var, "1")

if __name__ == "__main__" and any(k not in os.environ for k in WORKER_MALLOC):
    # glibc reads these when a process starts: run again as a study's worker would
    os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **WORKER_MALLOC})

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from mpm_testbed import identify, sim  # noqa: E402

PAPER = (0.0793, 0.0747, 0.2188, 0.1277)
LAGS = 80

ESTIMATORS = [
    ("subspace (diagonal)", "subspace", {}),
    ("subspace (column)", "subspace", {"readout": "column"}),
    ("varx", "varx", {}),
    ("kernel (fir, DC)", "kernel", {}),
    ("kernel (fir, TC)", "kernel", {"kernel": "tc"}),
    ("kernel (varx, TC)", "kernel", {"structure": "varx", "kernel": "tc"}),
]


class PI:
    """Decoupled velocity-form PI, BLT tuning for Wood–Berry (Luyben 1986); fallback controller."""

    def __init__(self, kc=(0.375, -0.075), ti=(8.29, 23.6)):
        self.kc = np.asarray(kc, float)
        self.ki = self.kc / np.asarray(ti, float)
        self.e = np.zeros(2)
        self.u = np.zeros(2)

    def step(self, y, r):
        e = r - y
        self.u = self.u + self.kc * (e - self.e) + self.ki * e
        self.e = e
        return self.u.copy()


def make_controller(kind: str):
    if kind == "pi":
        return PI(), None
    from mpm_testbed import mpc

    ctrl = mpc.MPC(sim.wood_berry())
    s = mpc.MPCSettings()
    return ctrl, (np.broadcast_to(s.u_min, (2,)).tolist(), np.broadcast_to(s.u_max, (2,)).tolist())


def record(seed: int, n: int, controller: str, disturbance: bool = True):
    rng = np.random.default_rng(seed)
    r = sim.random_steps(n, amplitude=[1.0, 1.0], dwell=(30, 90), rng=rng)
    F = sim.random_steps(n, 0.1, (50, 200), rng, channels=1) * float(disturbance)
    ctrl, limits = make_controller(controller)
    res = sim.closed_loop(
        sim.wood_berry(),
        ctrl,
        r,
        disturbance_model=sim.wood_berry_disturbance(),
        disturbance=F,
        noise_std=0.032,
        rng=rng,
    )
    return res, limits


def eta(h: np.ndarray, h0: np.ndarray) -> np.ndarray:
    """Eq. (18) per channel, flattened p11, p12, p21, p22."""
    return (np.abs(h - h0).sum(axis=0) / np.abs(h0).sum(axis=0)).ravel()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--controller", choices=("mpc", "pi"), default="mpc")
    ap.add_argument("--no-disturbance", action="store_true", help="no feed-flow disturbance F")
    ap.add_argument(
        "--only",
        action="append",
        metavar="PREFIX",
        help="run only estimators whose label starts with PREFIX (e.g. 'kernel', 'kernel (fir, DC)')",
    )
    args = ap.parse_args(argv)
    chosen = [e for e in ESTIMATORS if not args.only or any(e[0].startswith(p) for p in args.only)]
    if not chosen:
        labels = [e[0] for e in ESTIMATORS]
        ap.error(f"--only {args.only}: no estimator label starts with that; labels: {labels}")
    h0 = sim.wood_berry().markov(LAGS)
    t0 = time.perf_counter()
    recs = [record(s, args.samples, args.controller, not args.no_disturbance) for s in range(args.seeds)]
    t_sim = time.perf_counter() - t0
    sat = [identify.varx(res.r, res.u, res.y, lags=LAGS, u_limits=lim).saturation for res, lim in recs]
    print(
        f"Wood-Berry nominal, controller={args.controller}, {args.samples} samples, noise 0.032,"
        f" F {'off' if args.no_disturbance else 'on'},"
        f" {args.seeds} seeds, lags {LAGS}; BLAS threads {os.environ['OPENBLAS_NUM_THREADS']},"
        f" malloc {', '.join(f'{k}={os.environ.get(k)}' for k in WORKER_MALLOC)};"
        f" simulation {t_sim:.1f} s"
    )
    if sat[0] is not None:
        print(f"input-bound share per record: mean {np.mean(sat):.3f}, max {np.max(sat):.3f}")
    print(
        f"{'estimator':22s} {'':4s} {'p11':>7s} {'p12':>7s} {'p21':>7s} {'p22':>7s}   s/estimate (mean, best)"
    )
    print(f"{'paper Table 1':22s} {'':4s} " + " ".join(f"{v:7.3f}" for v in PAPER))
    for label, method, kw in chosen:
        etas, times, notes = [], [], set()
        for res, lim in recs:
            est = identify.estimate(method, res.r, res.u, res.y, lags=LAGS, u_limits=lim, **kw)
            etas.append(eta(est.h, h0))
            times.append(est.elapsed)
            notes.update(est.warnings)
        etas = np.array(etas)
        print(
            f"{label:22s} mean "
            + " ".join(f"{v:7.3f}" for v in etas.mean(axis=0))
            + f"   {np.mean(times):.3f}, {np.min(times):.3f}"
        )
        print(f"{'':22s} max  " + " ".join(f"{v:7.3f}" for v in etas.max(axis=0)))
        for note in sorted(notes):
            print(f"{'':22s} warning: {note}")


if __name__ == "__main__":
    main()
