"""The ``mpm`` command line: one module per command, each parsing its arguments, calling the
library and printing.

Every user mistake (missing file, bad TOML, unknown key, bad value, bad flag)
ends with exit code 2 and one line on stderr, never a traceback.  Importing this
package loads no numpy: :func:`main` sets the BLAS thread count first.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import re
import sys
import traceback
import warnings
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

__all__ = ["EXIT_MISMATCH", "UsageError", "ascii_fallback", "build_parser", "main"]

# Exit codes: 0 done (and, with --fail-on-mismatch, nothing flagged), 1 failure, 2 user mistake,
# 3 a channel flagged under --fail-on-mismatch, so a scheduled job can alert on it.
EXIT_MISMATCH = 3

# What the tables and messages print beyond ASCII, spelled in ASCII for a terminal or pipe that
# cannot encode it (a C locale, PYTHONIOENCODING=ascii, a Windows code page).
_ASCII = {
    "→": "->",
    "η": "eta",
    "σ": "sigma",
    "α": "alpha",
    "β": "beta",
    "λ": "lambda",
    "τ": "tau",
    "θ": "theta",
    "Δ": "d",
    "±": "+-",
    "—": "--",
    "–": "-",
    "≥": ">=",
    "≤": "<=",
    "×": "x",
    "’": "'",
    "…": "...",
}
_PAD = re.compile(r"  +")


def _spell_ascii(text: str) -> str:
    """``text`` in ASCII.  A longer spelling eats as many blanks of the next run of padding on its
    line (keeping one), so the columns of a table stay aligned."""
    out = []
    for line in text.split("\n"):
        debt, parts, pos = 0, [], 0
        for m in _PAD.finditer(line):
            seg = line[pos : m.start()]
            spelled = "".join(_ASCII.get(c, c) for c in seg)
            debt += len(spelled) - len(seg)
            eat = min(debt, len(m.group()) - 1)
            debt -= eat
            parts += [spelled, m.group()[eat:]]
            pos = m.end()
        parts.append("".join(_ASCII.get(c, c) for c in line[pos:]))
        out.append("".join(parts))
    return "\n".join(out)


class _AsciiStream:
    """A text stream that spells the characters of :data:`_ASCII` in ASCII before writing."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text: str) -> int:
        out = _spell_ascii(text)
        try:
            return self._stream.write(out)
        except UnicodeEncodeError:
            enc = getattr(self._stream, "encoding", None) or "ascii"
            return self._stream.write(out.encode(enc, errors="replace").decode(enc))

    def __getattr__(self, name):
        return getattr(self._stream, name)


def ascii_fallback(stream):
    """``stream`` itself when its encoding can write the tables' symbols, else an ASCII-spelling wrapper."""
    if stream is None or isinstance(stream, _AsciiStream):
        return stream
    enc = getattr(stream, "encoding", None)
    if not enc:
        return stream
    try:
        "→ησαβ±—".encode(enc)
    except (UnicodeEncodeError, LookupError):
        return _AsciiStream(stream)
    return stream


# Each has ``COMMANDS`` (the names it handles), ``add_parser(subparsers)`` and ``run(args) -> int``;
# ``mpm --help`` lists them in this order.
_COMMAND_MODULES: tuple[str, ...] = (
    "run",
    "reproduce",
    "simulate",
    "diagnose",
    "montecarlo",
    "thresholds",
    "catalog",
    "init",
)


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


# Exit codes: 0 done, 1 a check failed (reproduction, golden file), 2 a user mistake, 130 interrupted,
# 141 (128 + SIGPIPE, what a shell reports for a writer whose pipe closed) when standard output was
# closed by its reader: every file was written before anything was printed, so only printed text is lost.
EXIT_BROKEN_PIPE = 141


def _quiet_stdout() -> None:
    """Point standard output at /dev/null so the interpreter's final flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``mpm``; returns the exit code."""
    try:
        rc = _main(argv)
        sys.stdout.flush()  # inside the try: a closed pipe shows here, not at exit
        return rc
    except KeyboardInterrupt:
        print("mpm: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        _quiet_stdout()
        return EXIT_BROKEN_PIPE
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EIO):  # standard output on a full disk
            _quiet_stdout()
            print(f"mpm: error: cannot write to standard output ({exc.strerror})", file=sys.stderr)
            return 1
        raise


def _numeric_failure(exc: Warning) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" ({Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
    return (
        f"numerical failure: {exc}{where}; a number of the input is too large or not a number"
        " (check its magnitudes)"
    )


def _main(argv: list[str] | None) -> int:
    from ..montecarlo.executors import BLAS_VARIABLES  # stdlib only: numpy is not loaded yet

    for var in BLAS_VARIABLES:
        os.environ.setdefault(var, "1")
    import warnings

    from mpm_testbed._warnings import MPMWarning

    streams = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = ascii_fallback(sys.stdout), ascii_fallback(sys.stderr)
    try:
        with warnings.catch_warnings():
            # the commands print these themselves as "mpm: warning:" lines, from the results
            warnings.simplefilter("ignore", MPMWarning)
            return _dispatch(argv)
    finally:
        sys.stdout, sys.stderr = streams


def _dispatch(argv: list[str] | None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command is None:
            parser.print_usage(sys.stderr)
            print("mpm: error: give a command (see mpm --help)", file=sys.stderr)
            return 2
        from ..errors import FLOATING_POINT_WARNINGS

        with warnings.catch_warnings():
            # inf or NaN out of arithmetic means an input was too large or not a number: refused in
            # one line, not a page of RuntimeWarnings before an error or, worse, a result
            warnings.filterwarnings("error", message=FLOATING_POINT_WARNINGS, category=RuntimeWarning)
            return next(m for m in _commands() if args.command in m.COMMANDS).run(args)
    except RuntimeWarning as exc:
        print(f"mpm: error: {_numeric_failure(exc)}", file=sys.stderr)
        return 2
    except Exception as exc:  # not BaseException: Ctrl-C must not wait for the imports of _user_errors
        if not isinstance(exc, _user_errors()):
            raise
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"mpm: error: {msg}", file=sys.stderr)
        return 2
