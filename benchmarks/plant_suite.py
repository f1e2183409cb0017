"""Monte Carlo on the plant suite (scenarios/suite/): does detection hold on plants other than Wood-Berry?

    python benchmarks/plant_suite.py [--runs 10] [--large-runs 4] [--max-side 5] [--workers 2]

Per plant it runs the nominal and the mismatch scenario (independent nominal baseline per run, as every
Monte Carlo study) through scenarios.montecarlo.run_study and prints: the share of nominal runs with no
flag on any channel, the detection rate of every injected change with the right verdict (all four
verdicts of the channel as expected), the share of mismatch runs flagging an unchanged channel, the
share of channels called inconclusive, and the mean cost per run.  Plants larger than 4x4 get
--large-runs runs; plants with a side above --max-side are skipped (the default estimator takes minutes
per estimate on 8x8).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from mpm_testbed.scenarios.generated import generated_plant
from mpm_testbed.scenarios.montecarlo import load_suite, load_variant, open_executor, plant_summary, run_study
from mpm_testbed.scenarios.toml_io import read_toml
from mpm_testbed.sim import parse_channel

SUITE = Path(__file__).resolve().parent.parent / "scenarios" / "suite" / "suite.toml"


def _pct(x: float) -> str:
    return "  n/a" if x != x else f"{100 * x:5.1f}%"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default=str(SUITE))
    ap.add_argument("--runs", type=int, default=10, help="runs per variant, plants up to 4x4")
    ap.add_argument("--large-runs", type=int, default=4, help="runs per variant, larger plants")
    ap.add_argument("--max-side", type=int, default=5, help="skip plants with more outputs or inputs")
    ap.add_argument("--only", nargs="*", help="plant names to run (default all)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--method", help="identification method for every plant (default: each scenario's)")
    ap.add_argument("--json", help="write the summaries here")
    args = ap.parse_args(argv)
    plants = load_suite(args.suite)
    out = {}
    t_all = time.perf_counter()
    with open_executor(args.workers) as ex:
        for p in plants:
            if args.only and p.name not in args.only:
                continue
            ny, nu = load_variant(str(p.nominal)).model.shape
            if max(ny, nu) > args.max_side:
                print(f"{p.name} ({ny}x{nu}): skipped (--max-side {args.max_side})")
                continue
            runs = args.runs if ny * nu <= 16 else args.large_runs
            nom = run_study(p.nominal, runs, executor=ex, method=args.method)
            mis = run_study(p.mismatch, runs, executor=ex, method=args.method)
            s = plant_summary(nom, mis)
            out[p.name] = s
            _print(p.name, ny, nu, runs, s, _snr(p.nominal))
    print(f"total {time.perf_counter() - t_all:.0f} s")
    _calibration(out)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=str))
    return 0


def _calibration(out) -> None:
    """The suite-wide check of the detectability figures: detection among changes called resolvable."""
    res = [d for s in out.values() for d in s["changes"].values() if d.get("resolvable")]
    unres = [d for s in out.values() for d in s["changes"].values() if not d.get("resolvable")]
    rate = sum(d["rate"] for d in res) / len(res) if res else float("nan")
    worst = min((d["rate"] for d in res), default=float("nan"))
    print(
        f"calibration: {len(res)} injected changes called resolvable (figure <= size): mean detection"
        f" {_pct(rate)}, lowest {_pct(worst)}; {len(unres)} not resolvable"
        f" (mean detection {_pct(sum(d['rate'] for d in unres) / len(unres) if unres else float('nan'))})"
    )
    incs = [s["inconclusive"] for s in out.values() if s["inconclusive"] == s["inconclusive"]]
    if incs:
        print(f"inconclusive channel verdicts, mean over plants: {_pct(sum(incs) / len(incs))}")


def _snr(path: Path):
    """Per-sample signal-to-noise ratio of each channel of a generated plant (None for matrices)."""
    doc = read_toml(path)
    return None if "plant" not in doc else generated_plant(str(path), doc["plant"]).snr


def _print(name, ny, nu, runs, s, snr) -> None:
    err = s["errors"]
    head = (
        f"{name} ({ny}x{nu}, {runs} runs/variant): nominal clean {_pct(s['clean'])}; "
        f"mismatch runs flagging an unchanged channel {_pct(s['false_alarm_mismatch'])}; "
        f"inconclusive {_pct(s['inconclusive'])}; cost {s['cost']:.2f} s/run"
    )
    if err["nominal"] or err["mismatch"]:
        head += f"; errors {err['nominal']}+{err['mismatch']}: {s['first_error']}"
    print(head)
    for c, d in s["changes"].items():
        e = d["expected"]
        what = ", ".join(f"{v}={e[v]}" for v in ("delay", "time_constant", "gain") if e[v] != "unchanged")
        i, j = parse_channel(c, snr.shape) if snr is not None else (0, 0)
        tag = "" if snr is None else f"snr {snr[i, j]:5.1f}{' (weak)' if snr[i, j] < 1 else ''}"
        fig = d.get("figure")
        res = "resolvable" if d.get("resolvable") else "not resolvable"
        cal = "" if fig is None else f"  ({d['parameter']} figure {fig:.3g} vs {d['size']:g}: {res})"
        print(f"    {c} {tag:13s}: {what:45s} detected {_pct(d['rate'])}{cal}")
    sys.stdout.flush()


if __name__ == "__main__":
    sys.exit(main())
