"""Argument types for the ``mpm`` sub-commands: each turns a bad value into argparse's one-line error."""

from __future__ import annotations

import argparse
from collections.abc import Callable

__all__ = [
    "add_fail_on_mismatch",
    "add_report",
    "add_save_markov",
    "require_matplotlib",
    "add_method_and_seed",
    "fraction",
    "mismatch_exit",
    "nonneg_int",
    "pos_int",
    "positive_number",
    "setting",
    "sizes",
    "whole_number",
    "whole_sizes",
]


def whole_number(minimum: int) -> Callable[[str], int]:
    """A parser for whole numbers ``>= minimum``."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = None
        if v is None or v < minimum:
            raise argparse.ArgumentTypeError(f"expected a whole number >= {minimum}, got {text!r}")
        return v

    return parse


def fraction(text: str) -> float:
    """A number strictly between 0 and 1."""
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not 0 < v < 1:
        raise argparse.ArgumentTypeError(f"expected a number between 0 and 1, got {text!r}")
    return v


nonneg_int = whole_number(0)
pos_int = whole_number(1)


def setting(text: str) -> tuple[str, float | int]:
    """``KEY=VALUE`` with a numeric value (whole for ``delay``), e.g. ``gain=0.1``."""
    key, eq, val = text.partition("=")
    if not eq:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE (e.g. gain=0.1), got {text!r}")
    try:
        num: float | int = int(val) if key.strip() == "delay" else float(val)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{key}: expected a number, got {val!r}") from None
    return key.strip(), num


def sizes(text: str) -> tuple[float, ...]:
    """Comma-separated positive numbers, e.g. ``0.05,0.1,0.2``."""
    try:
        out = tuple(float(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not out or not all(0 < s < float("inf") for s in out):
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers > 0, got {text!r}")
    return out


def whole_sizes(text: str) -> tuple[int, ...]:
    """Comma-separated whole numbers >= 1, e.g. ``1,2`` (delay changes in samples: never truncated)."""
    out = []
    for s in (s.strip() for s in text.split(",")):
        if not s:
            continue
        try:
            v = int(s)
        except ValueError:
            v = 0
        if v < 1:
            raise argparse.ArgumentTypeError(
                f"expected comma-separated whole numbers of samples >= 1, got {text!r}"
            )
        out.append(v)
    if not out:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated whole numbers of samples >= 1, got {text!r}"
        )
    return tuple(out)


def positive_number(text: str) -> float:
    """A finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def add_method_and_seed(sp: argparse.ArgumentParser) -> None:
    """The ``--method`` and ``--seed`` overrides of the scenario's settings."""
    sp.add_argument(
        "--method",
        help="identification method: subspace, varx, kernel, foptd, or package.module:function "
        "(default: the scenario's)",
    )
    sp.add_argument("--seed", type=nonneg_int, help="root seed (default: the scenario's)")


def add_null_runs(sp: argparse.ArgumentParser) -> None:
    """``--null-runs N``: nominal records measuring the noise floor (the scenario's ``null_runs``)."""
    sp.add_argument(
        "--null-runs",
        type=nonneg_int,
        metavar="N",
        help="independent nominal records that measure the noise floor of the verdicts (default: the"
        " scenario's [diagnosis] null_runs, 30; 0: the paper's levels I, false alarms not held per run)",
    )


def add_fail_on_mismatch(sp: argparse.ArgumentParser) -> None:
    """``--fail-on-mismatch``: exit 3 when any channel is flagged (0 when none is)."""
    sp.add_argument(
        "--fail-on-mismatch",
        action="store_true",
        help="exit with code 3 when any channel is flagged (0: none; 2: a user mistake; 1: a failure)",
    )


def mismatch_exit(args, doc) -> int:
    """The exit code of a finished run or diagnosis under ``--fail-on-mismatch``."""
    flagged = any(c.get("mismatch") for c in doc["channels"].values())
    return 3 if getattr(args, "fail_on_mismatch", False) and flagged else 0


def add_report(sp: argparse.ArgumentParser) -> None:
    """``--report DIR``: a self-contained HTML report and the same in Markdown."""
    sp.add_argument(
        "--report",
        metavar="DIR",
        help="write DIR/report.html (self-contained, figures embedded) and DIR/report.md (needs matplotlib)",
    )


def require_matplotlib(args) -> None:
    """Refuse ``--plot``/``--report`` before any work when matplotlib is missing or the
    report directory cannot be written."""
    from ..errors import ScenarioError
    from ..report.plots import have_matplotlib

    for flag in ("plot", "report"):
        if getattr(args, flag, None) and not have_matplotlib():
            raise ScenarioError(f"--{flag} needs matplotlib: pip install 'mpm-testbed[plot]'")
    if getattr(args, "report", None):
        from ..report.files import check_output_dir

        check_output_dir(args.report, "--report")


MARKOV_SUFFIXES = (".npz", ".csv", ".mat")


def add_save_markov(sp: argparse.ArgumentParser) -> None:
    """``--save-markov FILE``: the identified Markov parameters, checked by :func:`check_markov_path`."""
    sp.add_argument(
        "--save-markov",
        metavar="FILE",
        help="write the identified Markov parameters and standard errors (.npz, .csv or .mat)",
    )


def check_markov_path(path: str) -> None:
    """Refuse a ``--save-markov`` file name before any work is done (a one-line error)."""
    from pathlib import Path

    from ..errors import ScenarioError

    if Path(path).suffix.lower() not in MARKOV_SUFFIXES:
        raise ScenarioError(f"--save-markov {path}: the file must end in .npz, .csv or .mat")


def save_markov(estimate, path: str) -> None:
    """``estimate.save(path)`` with its errors as the CLI's one-line errors."""
    from ..errors import ScenarioError

    try:
        estimate.save(path)
    except ValueError as exc:
        raise ScenarioError(f"--save-markov {exc}") from None
