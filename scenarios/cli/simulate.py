"""``mpm simulate``: write a scenario's closed-loop record as CSV."""

from __future__ import annotations

import csv
import io

from .argtypes import nonneg_int

__all__ = ["COMMANDS", "add_parser", "run"]

COMMANDS = {"simulate"}


def add_parser(subparsers) -> None:
    s = subparsers.add_parser("simulate", help="write a scenario's closed-loop record as CSV")
    s.add_argument("scenario", help="scenario TOML file")
    s.add_argument("--out", metavar="CSV", required=True, help="output CSV file")
    s.add_argument("--seed", type=nonneg_int, help="root seed (default: the scenario's)")


def run(args) -> int:
    from ..report.files import atomic_write, check_output_file
    from ..run import simulate_record
    from ..schema import load_scenario

    check_output_file(args.out, "--out")
    scn = load_scenario(args.scenario).with_overrides(seed=args.seed)
    rec = simulate_record(scn)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        ["time"]
        + [f"r_{n}" for n in rec.output_names]
        + [f"u_{n}" for n in rec.input_names]
        + [f"y_{n}" for n in rec.output_names]
    )
    for k in range(rec.n_samples):
        w.writerow([repr(float(rec.t[k]))] + [repr(float(v)) for v in (*rec.r[k], *rec.u[k], *rec.y[k])])
    atomic_write(args.out, buf.getvalue())
    print(f"wrote {rec.n_samples} samples to {args.out}")
    return 0
