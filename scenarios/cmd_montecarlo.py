"""``mpm montecarlo`` and ``mpm thresholds``: Monte Carlo studies from the command line."""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
from pathlib import Path

from .argtypes import fraction, whole_number

__all__ = ["COMMANDS", "add_parser", "run"]

COMMANDS = {"montecarlo", "thresholds"}


_pos_int = whole_number(1)
_nonneg_int = whole_number(0)
_fraction = fraction


def _setting(text: str) -> tuple[str, float | int]:
    key, eq, val = text.partition("=")
    if not eq:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. gain=0.1), got {text!r}")
    try:
        num: float | int = int(val) if key.strip() == "delay" else float(val)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{key}: expected a number, got {val!r}") from None
    return key.strip(), num


def _sizes(text: str) -> tuple[float, ...]:
    try:
        out = tuple(float(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not out or any(s <= 0 for s in out):
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers > 0, got {text!r}")
    return out


def _common(sp, out_default: str) -> None:
    sp.add_argument("scenarios", nargs="+", metavar="SCENARIO", help="scenario TOML file(s)")
    sp.add_argument("--runs", type=_pos_int, required=True, help="runs per scenario")
    ex = sp.add_mutually_exclusive_group()
    ex.add_argument(
        "--workers", type=_nonneg_int, help="worker processes (default: CPU count; 0 runs in this process)"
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
        "--method", help="subspace, varx, kernel or package.module:function (default: the scenario's)"
    )
    sp.add_argument("--seed", type=_nonneg_int, help="root seed (default: the scenario's)")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parser(subparsers) -> None:
    mc = subparsers.add_parser("montecarlo", help="detection and false-alarm rates over N noisy runs")
    _common(mc, "mpm-montecarlo")
    mc.add_argument(
        "--significance",
        type=_setting,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="smallest injected change that counts: gain=0.1, time_constant=0.2, delay=1 (the defaults)",
    )
    mc.add_argument("--check", metavar="GOLDEN.json", help="exit 1 if a rate fell below the golden file's")
    mc.add_argument("--save-golden", metavar="PATH", help="write a golden file of minimum rates")
    mc.add_argument("--z", type=float, default=2.0, help="margin of --save-golden in binomial s.d. (2)")

    th = subparsers.add_parser(
        "thresholds", help="calibrate thresholds on nominal runs; power and ROC curves"
    )
    _common(th, "mpm-thresholds")
    th.add_argument("--false-alarm", type=_fraction, default=0.01, help="wanted false-alarm rate (0.01)")
    th.add_argument(
        "--tolerance",
        type=_setting,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="tolerance for the calibration and power curves, e.g. gain=0.02 (default: the scenario's)",
    )
    th.add_argument("--gain-sizes", type=_sizes, default=(0.02, 0.05, 0.1, 0.2, 0.5), help="relative")
    th.add_argument("--tc-sizes", type=_sizes, default=(0.05, 0.1, 0.2, 0.5), help="relative")
    th.add_argument("--delay-sizes", type=_sizes, default=(1, 2), help="whole samples")
    th.add_argument("--power", type=_fraction, default=0.95, help="power of the smallest change (0.95)")


def _pin_here() -> None:
    # The mpm process computes runs itself with --workers 0; one BLAS thread there
    # gives the bits of a pinned worker (and is faster on shared cores).
    if "numpy" not in sys.modules:
        from .mc_exec import BLAS_VARIABLES

        os.environ.update(dict.fromkeys(BLAS_VARIABLES, "1"))


def _executor(args):
    from .errors import ScenarioError
    from .mc_exec import open_executor

    if args.local_cluster and args.scheduler:
        raise ScenarioError("give either --scheduler ADDRESS or --local-cluster, not both")
    return open_executor(args.workers, scheduler=args.scheduler, local_cluster=args.local_cluster)


def _record_path(out: str, name: str, method: str, tag: str = "") -> Path:
    safe = re.sub(r"[^\w.-]+", "_", f"{name}{tag}.{method}")
    return Path(out) / "records" / f"{safe}.jsonl"


def _study(args, ex, path, *, mismatch=None, tag="", method=None):
    from .montecarlo import load_variant, run_study

    scn = load_variant(str(Path(path).resolve()), mismatch).with_overrides(
        seed=args.seed, method=method or args.method
    )
    return run_study(
        path,
        args.runs,
        executor=ex,
        out=_record_path(args.out, scn.name, scn.method, tag),
        resume=args.resume,
        seed=args.seed,
        method=method or args.method,
        mismatch=mismatch,
        progress=not args.no_progress,
    )


def _report_errors(study) -> None:
    errs = study.errors
    if errs:
        first = errs[0]
        print(f"{study.scenario.name}: {len(errs)} failed; run {first['run']}: {first['error']}")


def _montecarlo(args) -> int:
    from .golden import check_golden, golden_doc, read_golden, save_golden
    from .mc_rates import format_rates, study_rates
    from .mc_truth import Significance, expected_verdicts
    from .report import write_json

    sig = Significance.from_dict(dict(args.significance))
    golden = read_golden(args.check) if args.check else None
    rates, summary = {}, {}
    method = None
    with _executor(args) as ex:
        for path in args.scenarios:
            st = _study(args, ex, path)
            method = st.method
            r = study_rates(st.records, expected_verdicts(st.scenario, sig))
            rates[st.scenario.name] = r
            timing = [x["timings"]["total"] for x in st.records if x["error"] is None]
            summary[st.scenario.name] = {
                "scenario": st.scenario.name,
                "method": st.method,
                "root_seed": st.root_seed,
                "records": str(st.path),
                "computed": st.computed,
                "elapsed": st.elapsed,
                "mean_run_seconds": sum(timing) / len(timing) if timing else None,
                "rates": r,
            }
            print()
            print(format_rates(st.scenario.name, r, st.method))
            print(f"({st.computed} runs computed in {st.elapsed:.1f} s; records {st.path})")
            _report_errors(st)
    write_json(Path(args.out) / "summary.json", {"significance": sig.as_dict(), "studies": summary})
    if args.save_golden:
        save_golden(args.save_golden, golden_doc(rates, method=method, z=args.z))
        print(f"wrote golden file {args.save_golden}")
    if golden is not None:
        bad = check_golden(golden, rates)
        if bad:
            print(f"REGRESSION against {args.check}:")
            for line in bad:
                print(f"  {line}")
            return 1
        print(f"no regression against {args.check}")
    return 0


def _terminate(signum, frame):
    raise KeyboardInterrupt  # a SIGTERM closes the pool like Ctrl-C (no orphaned workers)


def run(args) -> int:
    _pin_here()
    try:
        old = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: leave signals alone
        old = None
    try:
        if args.command == "montecarlo":
            return _montecarlo(args)
        from .cmd_thresholds import thresholds

        return thresholds(args, _executor, _study, _report_errors)
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
