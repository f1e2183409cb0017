"""What ``mpm montecarlo`` and ``mpm thresholds`` share: arguments, executor, record files."""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .argtypes import nonneg_int, pos_int

__all__ = [
    "add_study_arguments",
    "cli_study",
    "open_study_executor",
    "pin_blas_here",
    "record_path",
    "report_errors",
    "run_study_command",
    "sigterm_as_interrupt",
]


def add_study_arguments(sp, out_default: str) -> None:
    """The arguments every Monte Carlo command shares: scenarios, runs, where and how to run."""
    sp.add_argument(
        "scenarios",
        nargs="+",
        metavar="SCENARIO",
        help="scenario TOML file(s), or names of packaged ones (mpm list)",
    )
    sp.add_argument("--runs", type=pos_int, required=True, help="runs per scenario")
    ex = sp.add_mutually_exclusive_group()
    ex.add_argument(
        "--workers", type=nonneg_int, help="worker processes (default: CPU count; 0 runs in this process)"
    )
    ex.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786")
    sp.add_argument(
        "--local-cluster", action="store_true", help="start a Dask LocalCluster of --workers processes"
    )
    sp.add_argument(
        "--out", metavar="DIR", default=out_default, help=f"output folder (default ./{out_default})"
    )
    sp.add_argument("--resume", action="store_true", help="complete the record files already in --out")
    sp.add_argument(
        "--method", help="subspace, varx, kernel, foptd or package.module:function (default: the scenario's)"
    )
    sp.add_argument("--seed", type=nonneg_int, help="root seed (default: the scenario's)")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")


def pin_blas_here() -> None:
    """One BLAS thread in this process when it computes runs itself (before numpy loads)."""
    # The mpm process computes runs itself with --workers 0; one BLAS thread there
    # gives the bits of a pinned worker (and is faster on shared cores).
    if "numpy" not in sys.modules:
        from ..montecarlo.executors import BLAS_VARIABLES

        os.environ.update(dict.fromkeys(BLAS_VARIABLES, "1"))


def open_study_executor(args):
    """The executor ``--workers`` / ``--scheduler`` / ``--local-cluster`` ask for (a context manager)."""
    from ..errors import ScenarioError
    from ..montecarlo.executors import open_executor

    if args.local_cluster and args.scheduler:
        raise ScenarioError("give either --scheduler ADDRESS or --local-cluster, not both")
    return open_executor(args.workers, scheduler=args.scheduler, local_cluster=args.local_cluster)


def record_path(out: str, name: str, method: str, tag: str = "") -> Path:
    """``OUT/records/NAME[TAG].METHOD.jsonl``, with unsafe characters replaced."""
    safe = re.sub(r"[^\w.-]+", "_", f"{name}{tag}.{method}")
    return Path(out) / "records" / f"{safe}.jsonl"


def cli_study(args, ex, path, *, mismatch=None, tag="", method=None):
    """Run (or resume) the study of one scenario file as the command-line arguments say."""
    from ..montecarlo.study import load_variant, run_study
    from ..packaged import resolve_scenario

    path = resolve_scenario(path)
    scn = load_variant(str(Path(path).resolve()), mismatch).with_overrides(
        seed=args.seed, method=method or args.method
    )
    return run_study(
        path,
        args.runs,
        executor=ex,
        out=record_path(args.out, scn.name, scn.method, tag),
        resume=args.resume,
        seed=args.seed,
        method=method or args.method,
        mismatch=mismatch,
        progress=not args.no_progress,
        null_runs=getattr(args, "null_runs", None),
    )


def report_errors(study, say=print) -> None:
    """One line (through ``say``) naming how many runs of ``study`` failed and the first error."""
    errs = study.errors
    if errs:
        first = errs[0]
        say(f"{study.scenario.name}: {len(errs)} failed; run {first.run}: {first.error}")


def _terminate(signum, frame):
    raise KeyboardInterrupt  # a SIGTERM closes the pool like Ctrl-C (no orphaned workers)


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block a SIGTERM raises KeyboardInterrupt (in the main thread only)."""
    try:
        old = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: leave signals alone
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def run_study_command(work: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """``work(args)``, the body of a Monte Carlo command, run as every such command must be.

    One BLAS thread in this process (:func:`pin_blas_here`) and a SIGTERM that closes the pool
    like Ctrl-C (:func:`sigterm_as_interrupt`).
    """
    pin_blas_here()
    with sigterm_as_interrupt():
        return work(args)
