"""Declared parameter checks for the tables of scenario and model files.

A table's settings are declared once, as a mapping from key to a check, and
:func:`check_table` applies it: unknown keys, missing required keys and bad
values are one-line :class:`ScenarioError` s naming the key.  A check is any
callable ``check(where, value) -> value``; :class:`Number`, :class:`Numbers`
and :class:`Whole` cover the numeric settings.  TOML's ``true``/``false`` is
never a number here, although Python (and numpy) would read it as 1/0.

Examples
--------
>>> checks = {"std": Numbers(Number(low=0.0)), "clock": Whole(low=1)}
>>> check_table("[noise]", {"std": 0.1}, checks)
{'std': array(0.1)}
>>> check_table("[noise]", {"std": True}, checks)
Traceback (most recent call last):
...
mpm_testbed.scenarios.errors.ScenarioError: [noise] std = true; give a number, not true/false
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ScenarioError
from .toml_io import check_keys, show

__all__ = ["Check", "Number", "Numbers", "Whole", "check_table", "no_bools", "size_limit"]

Check = Callable[[str, Any], Any]

# The largest array a scenario may make the testbed allocate.  The biggest arrays of a sane scenario
# are its records ((samples, channels), at most 10 million samples) and the MPC's prediction
# matrices; a file asking for more is a typo (a delay in seconds given as samples, an extra zero),
# better refused with the size it would need than answered with a MemoryError after minutes.
MAX_ARRAY_BYTES = 2**30


def _interval(low: float, high: float, low_open: bool, high_open: bool) -> str:
    parts = []
    if low > -math.inf:
        parts.append(f"{'>' if low_open else '>='} {low:g}")
    if high < math.inf:
        parts.append(f"{'<' if high_open else '<='} {high:g}")
    return " and ".join(parts)


@dataclass(frozen=True)
class Number:
    """A finite real number (int or float, never a bool) within ``[low, high]``.

    ``low_open`` / ``high_open`` exclude an end; ``hint`` is added to the message (e.g. "0.1 = 10 %").
    """

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    hint: str = ""

    def __call__(self, where: str, value: Any) -> float:
        if isinstance(value, bool):
            raise ScenarioError(f"{where} = {str(value).lower()}; give a number, not true/false")
        ok = isinstance(value, (int, float)) and math.isfinite(value)
        if ok:
            v = float(value)
            ok = (v > self.low if self.low_open else v >= self.low) and (
                v < self.high if self.high_open else v <= self.high
            )
        if not ok:
            rule = _interval(self.low, self.high, self.low_open, self.high_open)
            what = f"a finite number {rule}" if rule else "a finite number"
            hint = f" ({self.hint})" if self.hint else ""
            raise ScenarioError(f"{where} = {show(value)}; give {what}{hint}")
        return float(value)


@dataclass(frozen=True)
class Whole:
    """A whole number (a TOML integer, never a bool) within ``[low, high]``."""

    low: int = 0
    high: int | None = None
    unit: str = ""

    def __call__(self, where: str, value: Any) -> int:
        if isinstance(value, bool):
            raise ScenarioError(f"{where} = {str(value).lower()}; give a whole number, not true/false")
        if not isinstance(value, int) or value < self.low or (self.high is not None and value > self.high):
            rule = f">= {self.low}" if self.high is None else f"from {self.low} to {self.high}"
            unit = f" {self.unit}" if self.unit else ""
            raise ScenarioError(f"{where} = {show(value)}; give a whole number{unit} {rule}")
        return int(value)


@dataclass(frozen=True)
class Numbers:
    """One number or a list of numbers, each passing ``each``; returned as a float ndarray."""

    each: Number

    def __call__(self, where: str, value: Any) -> np.ndarray:
        items = value if isinstance(value, list) else [value]
        if isinstance(value, list) and not value:
            raise ScenarioError(f"{where} = []; give a number or a list of numbers")
        for k, x in enumerate(items):
            if isinstance(x, list):
                raise ScenarioError(f"{where} = {show(value)}; give a number or a flat list of numbers")
            self.each(f"{where}[{k}]" if isinstance(value, list) else where, x)
        return np.array(value, dtype=float)


def no_bools(where: str, value: Any) -> Any:
    """``value`` unchanged, after refusing any ``true``/``false`` inside it (numeric matrices)."""
    if isinstance(value, bool):
        raise ScenarioError(f"{where} = {str(value).lower()}; give a number, not true/false")
    if isinstance(value, list):
        for x in value:
            no_bools(where, x)
    return value


def check_table(
    where: str, table: Any, checks: Mapping[str, Check], *, required: Iterable[str] = ()
) -> dict[str, Any]:
    """``table`` with every value passed through its declared check.

    Raises
    ------
    ScenarioError
        ``table`` is not a table, has a key ``checks`` does not declare, lacks a
        ``required`` key, or a value fails its check.  The message starts with
        ``where`` and names the key.
    """
    t = check_keys(where, table, set(checks))
    for key in required:
        if key not in t:
            raise ScenarioError(f"{where}: missing required key {show(key)}")
    return {k: checks[k](f"{where} {k}", v) for k, v in t.items()}


def size_limit(where: str, what: str, shape: tuple[float, ...]) -> None:
    """Refuse a float64 array of ``shape`` larger than :data:`MAX_ARRAY_BYTES`, naming the size."""
    need = 8.0
    for n in shape:
        need *= float(n)
    if need > MAX_ARRAY_BYTES:
        dims = " x ".join(f"{n:.0f}" for n in shape)
        raise ScenarioError(
            f"{where}: {what} would need a {dims} array ({need / 2**30:.3g} GiB);"
            f" the limit is {MAX_ARRAY_BYTES / 2**30:g} GiB"
        )
