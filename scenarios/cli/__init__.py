"""The ``mpm`` command line: one module per command, each parsing its arguments, calling the
library and printing.

Every user mistake (missing file, bad TOML, unknown key, bad value, bad flag)
ends with exit code 2 and one line on stderr, never a traceback.  Importing this
package loads no numpy: :func:`main` sets the BLAS thread count first.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from importlib.metadata import PackageNotFoundError, version

__all__ = ["UsageError", "build_parser", "main"]

# Each has ``COMMANDS`` (the names it handles), ``add_parser(subparsers)`` and ``run(args) -> int``;
# ``mpm --help`` lists them in this order.
_COMMAND_MODULES: tuple[str, ...] = ("run", "reproduce", "simulate", "diagnose", "montecarlo", "thresholds")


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

    from ..errors import ScenarioError

    errs = [ScenarioError, sim.SimError, UsageError]
    for mod, name in ((mpc, "MPCError"), (identify, "IdentifyError"), (diagnose, "DiagnoseError")):
        if hasattr(mod, name):
            errs.append(getattr(mod, name))
    return tuple(errs)


def _commands():
    return [importlib.import_module(f"{__name__}.{m}") for m in _COMMAND_MODULES]


def build_parser() -> argparse.ArgumentParser:
    """The ``mpm`` argument parser with every command's sub-parser."""
    p = _Parser(
        prog="mpm",
        description="Model-plant mismatch detection and isolation for MPC (Wang, Song & Xie, ADCHEM 2012).",
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for mod in _commands():
        mod.add_parser(sub)
    return p


# The regressions here are a few hundred columns wide: one BLAS thread is fastest, and several
# threads per process on a small machine thrash.  Set before numpy loads; the user's setting wins.


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``mpm``; returns the exit code."""
    from ..montecarlo.executors import BLAS_VARIABLES  # stdlib only: numpy is not loaded yet

    for var in BLAS_VARIABLES:
        os.environ.setdefault(var, "1")
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_help()
            return 0
        return next(m for m in _commands() if args.command in m.COMMANDS).run(args)
    except _user_errors() as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"mpm: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mpm: interrupted", file=sys.stderr)
        return 130
