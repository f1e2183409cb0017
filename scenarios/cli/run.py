"""``mpm run``: simulate, identify and diagnose one scenario; print the table, write JSON and figures."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path
from typing import Any

from .argtypes import (
    add_fail_on_mismatch,
    add_method_and_seed,
    add_null_runs,
    add_report,
    add_save_markov,
    check_markov_path,
    mismatch_exit,
    nonneg_int,
    require_matplotlib,
    save_markov,
)
from .output import Output, add_output_arguments

__all__ = ["COMMANDS", "add_parser", "run"]

COMMANDS = {"run"}


def add_parser(subparsers) -> None:
    r = subparsers.add_parser("run", help="simulate, identify and diagnose one scenario")
    r.add_argument("scenario", help="scenario TOML file, or the name of a packaged one (mpm list)")
    add_method_and_seed(r)
    r.add_argument(
        "--baseline-seed",
        type=nonneg_int,
        metavar="N",
        help="seed of an independent nominal baseline record (default: the run's own seed, which"
        " replays the same setpoints, disturbance and noise)",
    )
    add_null_runs(r)
    add_floor_arguments(r)
    add_output_arguments(r)
    r.add_argument("--plot", metavar="DIR", help="write figures into DIR")
    add_report(r)
    add_fail_on_mismatch(r)
    add_save_markov(r)


def add_floor_arguments(r) -> None:
    """``--floor-cache DIR`` / ``--no-floor-cache`` and ``--workers N`` of the measured noise floor."""
    cache = r.add_mutually_exclusive_group()
    cache.add_argument(
        "--floor-cache",
        metavar="DIR",
        help="where measured noise floors are kept and reused (they do not depend on the mismatch;"
        " default $MPM_FLOOR_CACHE, else $XDG_CACHE_HOME/mpm-testbed/floors or ~/.cache/mpm-testbed/floors)",
    )
    cache.add_argument(
        "--no-floor-cache", action="store_true", help="measure the noise floor, neither read nor keep it"
    )
    r.add_argument(
        "--workers",
        type=nonneg_int,
        default=None,
        metavar="N",
        help="worker processes measuring the noise floor's records (default the CPU count, started only"
        " when the floor is measured; 0: in this process); the floor is the same for any N",
    )


def floor_cache(args):
    """The :class:`FloorCache` the arguments ask for (None: ``--no-floor-cache``, or the default
    directory cannot be written, which is then said on stderr); a bad ``--floor-cache`` is a
    one-line error before any work."""
    from ..floor_cache import FloorCache, default_cache_dir
    from ..report.files import check_output_dir

    if args.no_floor_cache:
        return None
    if args.floor_cache is not None:
        check_output_dir(args.floor_cache, "--floor-cache")
        return FloorCache(args.floor_cache)
    try:
        check_output_dir(default_cache_dir(), "floor cache")
    except ValueError as exc:
        print(f"mpm: warning: {exc}; the noise floor is not cached (--floor-cache DIR)", file=sys.stderr)
        return None
    return FloorCache(default_cache_dir())


class _FloorNotice:
    """``on_floor`` of ``mpm run``: the line saying a floor is measured, on stderr (standard output may
    be the JSON document), then on a terminal a bar counting the floor's ``total`` records."""

    def __init__(self, total: int) -> None:
        self.total = total
        self.bar: Any = None

    def __call__(self, line: str):
        print(f"mpm: {line} ...", file=sys.stderr, flush=True)
        if not sys.stderr.isatty():
            return None
        from tqdm import tqdm

        bar = tqdm(total=self.total, desc="noise floor", unit="record", leave=False, dynamic_ncols=True)
        self.bar = bar
        return bar.update

    def close(self) -> None:
        """Take the bar off the terminal (after the floor, or an error while it was measured)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def run(args) -> int:
    from ..montecarlo.executors import open_executor, single_blas_thread_here
    from ..packaged import resolve_scenario
    from ..report.files import check_output_dir
    from ..report.plots import plot_markov, plot_signals
    from ..report.tables import render
    from ..run import run_scenario
    from ..schema import load_scenario

    require_matplotlib(args)
    out = Output(args)
    if args.plot:
        check_output_dir(args.plot, "--plot")
    scn = load_scenario(resolve_scenario(args.scenario)).with_overrides(seed=args.seed, method=args.method)
    if args.save_markov:
        check_markov_path(args.save_markov)
    if args.null_runs is not None:
        scn = scn.with_overrides(null_runs=args.null_runs)
    cache = floor_cache(args)
    # this process computes its records in one BLAS thread too, so the run's bits do not depend on
    # --workers (the workers start only if the floor is measured, and overlap the run's own records)
    notice = _FloorNotice(scn.null_runs)
    try:
        with open_executor(args.workers) as ex, single_blas_thread_here():
            res = run_scenario(
                scn, baseline_seed=args.baseline_seed, floor_cache=cache, executor=ex, on_floor=notice
            )
    finally:
        notice.close()
    doc = res.to_json()
    for w in doc["estimate_warnings"] + list(res.floor_origin.notes if res.floor_origin else ()):
        print(f"mpm: warning: {w}", file=sys.stderr)
    out.table(render(doc, out.format))
    out.say(conclusions_line(doc["conclusions"]))
    out.say(f"baseline: {doc['baseline_description']}")
    for line in textwrap.wrap(f"noise floor: {res.noise_floor_description()}", 118, subsequent_indent="  "):
        out.say(line)
    for name, ch in doc["channels"].items():
        if ch.get("reason"):
            for line in textwrap.wrap(
                f"{name}: {ch['reason']}", 118, initial_indent="  ", subsequent_indent="    "
            ):
                out.say(line)
    out.json(doc)
    if args.save_markov:
        save_markov(res.estimate, args.save_markov)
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
    if args.report:
        from ..report.build import run_report
        from ..report.document import write_report

        out.say(f"wrote {write_report(args.report, run_report(res, doc))}")
    out.release()  # files first: a closed or full standard output must not cost the results
    return mismatch_exit(args, doc)


def conclusions_line(concl: dict[str, list[str]]) -> str:
    """``conclusions: p12: time_constant, delay; ...`` or ``conclusions: no mismatch``."""
    return "conclusions: " + ("; ".join(f"{c}: {', '.join(v)}" for c, v in concl.items()) or "no mismatch")
