"""The ``mpm`` command line.

Every user mistake (missing file, bad TOML, unknown key, bad value, bad flag)
ends with exit code 2 and one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from .argtypes import whole_number

__all__ = ["main"]


def _version() -> str:
    try:
        return version("mpm-testbed")
    except PackageNotFoundError:  # running from a source tree
        return "0+unknown"


class UsageError(Exception):
    """A command-line usage mistake (exit 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, not usage + message
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


def _user_errors() -> tuple[type[BaseException], ...]:
    from mpm_testbed import diagnose, identify, mpc, sim

    from .errors import ScenarioError

    errs = [ScenarioError, sim.SimError, UsageError]
    for mod, name in ((mpc, "MPCError"), (identify, "IdentifyError"), (diagnose, "DiagnoseError")):
        if hasattr(mod, name):
            errs.append(getattr(mod, name))
    return tuple(errs)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="mpm",
        description="Model-plant mismatch detection and isolation for MPC (Wang, Song & Xie, ADCHEM 2012).",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    def method_arg(sp):
        sp.add_argument(
            "--method",
            help="identification method: subspace, varx, kernel, or package.module:function "
            "(default: the scenario's)",
        )
        sp.add_argument("--seed", type=_nonneg_int, help="root seed (default: the scenario's)")

    r = sub.add_parser("run", help="simulate, identify and diagnose one scenario")
    r.add_argument("scenario", help="scenario TOML file")
    method_arg(r)
    r.add_argument("--json", metavar="PATH", help="write the results as JSON")
    r.add_argument("--plot", metavar="DIR", help="write figures into DIR")

    rp = sub.add_parser("reproduce", help="reproduce the paper's Tables 1-8")
    rp.add_argument("--out", metavar="DIR", default="mpm-out", help="output folder (default ./mpm-out)")
    method_arg(rp)

    s = sub.add_parser("simulate", help="write a scenario's closed-loop record as CSV")
    s.add_argument("scenario", help="scenario TOML file")
    s.add_argument("--out", metavar="CSV", required=True, help="output CSV file")
    s.add_argument("--seed", type=_nonneg_int, help="root seed (default: the scenario's)")
    for mod in _plugins():
        mod.add_parser(sub)
    return p


_nonneg_int = whole_number(0)


def _cmd_run(args) -> int:
    from .plots import plot_markov, plot_signals
    from .report import format_table, write_json
    from .run import run_scenario
    from .schema import load_scenario

    scn = load_scenario(args.scenario).with_overrides(seed=args.seed, method=args.method)
    res = run_scenario(scn)
    doc = res.to_json()
    print(format_table(doc))
    concl = doc["conclusions"]
    print("conclusions: " + ("; ".join(f"{c}: {', '.join(v)}" for c, v in concl.items()) or "no mismatch"))
    if args.json:
        write_json(args.json, doc)
    if args.plot:
        d = Path(args.plot)
        plot_signals(res.record, d / "signals.png")
        est = {f"identified ({res.method})": res.estimate.h}
        plot_markov(
            res.scenario.plant.markov(scn.lags),
            est,
            (scn.model.input_names, scn.model.output_names),
            d / "markov.png",
        )
    return 0


def _cmd_reproduce(args) -> int:
    from .report import format_table
    from .reproduce import reproduce

    res = reproduce(args.out, seed=args.seed, method=args.method, progress=lambda s: print(s, flush=True))
    for k, doc in res.tables.items():
        print()
        print(format_table(doc, doc["paper"], title=f"Table {k}: {doc['title']} ({doc['method']})"))
        print(f"verdicts {'match' if doc['matches_paper'] else 'DO NOT match'} the paper's conclusions")
    n_ok = sum(d["matches_paper"] for d in res.tables.values())
    print()
    print(
        f"{n_ok}/8 tables match the paper's conclusions with {next(iter(res.tables.values()))['method']}; "
        f"{res.paper_method_matches}/8 with the paper's subspace method. "
        f"Wrote {res.out_dir}/ in {res.elapsed:.1f} s."
    )
    return 0 if res.all_match else 1


def _cmd_simulate(args) -> int:
    from .report import atomic_write
    from .run import simulate_record
    from .schema import load_scenario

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


_COMMANDS = {"run": _cmd_run, "reproduce": _cmd_reproduce, "simulate": _cmd_simulate}

# Commands that live in their own modules: each has ``add_parser(subparsers)``
# (registering its sub-parser) and ``run(args) -> int``.
_COMMAND_MODULES: tuple[str, ...] = (
    "mpm_testbed.scenarios.cmd_diagnose",
    "mpm_testbed.scenarios.cmd_montecarlo",
)


def _plugins():
    import importlib

    return [importlib.import_module(m) for m in _COMMAND_MODULES]


# The regressions here are a few hundred columns wide: one BLAS thread is
# fastest, and several threads per process on a small machine thrash (10x
# slower measured on 2 cores).  Set before numpy loads; the user's setting wins.
_BLAS_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``mpm``; returns the exit code."""
    for var in _BLAS_THREAD_VARS:
        os.environ.setdefault(var, "1")
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 0
        if args.command in _COMMANDS:
            return _COMMANDS[args.command](args)
        return next(m for m in _plugins() if args.command in m.COMMANDS).run(args)
    except _user_errors() as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"mpm: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mpm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
