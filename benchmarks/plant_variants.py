"""Changes the plant suite's mismatch files do not make, on one suite plant: verdicts per run.

    python benchmarks/plant_variants.py [SCENARIO] [--runs 20] [--variants nominal,appear,weak,delay]

- ``nominal``: the plant unchanged (every flag is a false alarm);
- ``appear``: two channels absent from the model appear in the plant (the first absent channel of each
  of the first two outputs that have one, at half their output's median gain (the second with its
  sign flipped), its median time constant and delay; none where the model has no absent channel);
- ``weak``: the two weakest present channels (gain relative to their output's largest) get 10 times
  their gain;
- ``delay``: the first three channels with a dead time of at least 3 samples and at least their
  output's median gain get a dead time 2 samples shorter.

Each run is the plant's nominal scenario with that plant, seeds as a Monte Carlo study's run k, tested
against the scenario's measured floor; printed per variant: the changed channels, how often each flag
was raised, and the runs that flagged a channel nobody changed.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import time
from pathlib import Path

import numpy as np

from mpm_testbed import sim
from mpm_testbed.scenarios.montecarlo import load_variant
from mpm_testbed.scenarios.montecarlo.executors import single_blas_thread_here
from mpm_testbed.scenarios.run import null_spread, run_scenario
from mpm_testbed.sim.names import channel_name

ROOT = Path(__file__).resolve().parents[1]


def variant(scn, kind: str):
    """``(scenario with the changed plant, names of the changed channels)``."""
    m = scn.model
    K, T, d = (np.array(a, dtype=float) for a in (m.gain, m.time_constant, m.delay))
    ts, changed = m.sample_time, []
    if kind == "nominal":
        pass
    elif kind == "appear":
        absent = [(i, j) for i, j in np.ndindex(*K.shape) if K[i, j] == 0 and np.any(K[i] != 0)]
        firsts = [a for n, a in enumerate(absent) if n == 0 or a[0] != absent[n - 1][0]]  # one per output
        for (i, j), sign in zip(firsts[:2], (1.0, -1.0), strict=False):  # one or two
            on = K[i] != 0
            K[i, j] = sign * 0.5 * np.median(np.abs(K[i, on]))
            T[i, j], d[i, j] = np.median(T[i, on]), np.round(np.median(d[i, on]) / ts) * ts
            changed.append((i, j))
    elif kind == "weak":
        rel = np.where(K != 0, np.abs(K) / np.abs(K).max(axis=1, keepdims=True), np.inf)
        for f in np.argsort(rel.ravel())[:2]:
            i, j = divmod(int(f), K.shape[1])
            K[i, j] *= 10.0
            changed.append((i, j))
    elif kind == "delay":
        strong = [
            (i, j)
            for i, j in np.ndindex(*K.shape)
            if d[i, j] >= 3 * ts and abs(K[i, j]) >= np.median(np.abs(K[i][K[i] != 0]))
        ]
        for i, j in strong[:3]:
            d[i, j] -= 2 * ts
            changed.append((i, j))
    else:
        raise SystemExit(f"--variants: unknown variant {kind!r}; use nominal, appear, weak or delay")
    names = [channel_name(i, j) for i, j in changed]
    return dataclasses.replace(scn, plant=sim.FOPTDModel(K, T, d, ts)), names


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(ROOT / "scenarios" / "suite" / "s15_10x10.toml"))
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--variants", default="nominal,appear,weak,delay")
    args = ap.parse_args(argv)
    scn = load_variant(str(Path(args.scenario).resolve()))
    kinds = [variant(scn, k) for k in args.variants.split(",")]
    t0 = time.perf_counter()
    with single_blas_thread_here():
        floor = null_spread(scn)
        print(
            f"# {scn.name}, method {scn.method}:"
            f" floor of {scn.null_runs} records in {time.perf_counter() - t0:.0f} s"
        )
        for kind, (vs, names) in zip(args.variants.split(","), kinds, strict=True):
            if not names and kind != "nominal":
                print(f"{kind}: no channel of this plant qualifies; skipped")
                continue
            flags, wrong = collections.Counter(), []
            for k in range(args.runs):
                seed = np.random.SeedSequence(scn.seed, spawn_key=(k,))
                base = np.random.SeedSequence(scn.seed, spawn_key=(k, 1_000_000))
                res = run_scenario(vs, seed=seed, baseline_seed=base, null=floor)
                got = res.diagnosis.conclusions()
                flags.update(f"{c} {'+'.join(p)}" for c, p in got.items())
                if set(got) - set(names):
                    wrong.append(k)
            print(
                f"{kind}: changed {', '.join(names)}; {args.runs} runs; flags {dict(flags)};"
                f" runs flagging an unchanged channel {len(wrong)} {wrong}"
            )
    print(f"total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
