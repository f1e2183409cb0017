"""Small shared validators that turn bad input into one-line :class:`DiagnoseError`\\ s."""

from __future__ import annotations

import numpy as np

from .errors import DiagnoseError


def channel_name(i: int, j: int) -> str:
    """The channel name of 0-based output ``i`` and input ``j``: ``p12``, ``p10_3``, ``p3_12``.

    The paper's ``p{i}{j}`` while both 1-based indices are below 10, an underscore between them
    beyond, so that no name reads two ways.  This is a copy of ``mpm_testbed.sim.channel_name``
    (diagnose takes arrays and never imports the simulator); a test checks the two agree.
    """
    a, b = int(i) + 1, int(j) + 1
    return f"p{a}{b}" if a < 10 and b < 10 else f"p{a}_{b}"


def markov_array(name: str, value, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a finite float ``(lags, outputs, inputs)`` array (a copy), or raise."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise DiagnoseError(
            f"{name}: expected a numeric (lags, outputs, inputs) array, got {value!r}"
        ) from None
    if a.ndim != 3:
        raise DiagnoseError(
            f"{name}: expected a (lags, outputs, inputs) array, got shape {a.shape};"
            " a single channel is h[:, None, None]"
        )
    if shape is not None and a.shape != shape:
        raise DiagnoseError(f"{name}: has shape {a.shape}, expected {shape} to match h0")
    if a.shape[0] < 2 or a.shape[1] == 0 or a.shape[2] == 0:
        raise DiagnoseError(f"{name}: has shape {a.shape}; give at least 2 lags and one channel")
    if not np.all(np.isfinite(a)):
        k, i, j = np.argwhere(~np.isfinite(a))[0]
        raise DiagnoseError(
            f"{name}[{k}] of {channel_name(i, j)} is {a[k, i, j]}; all entries must be finite"
        )
    return a


def channel_matrix(name: str, value, shape: tuple[int, int] | None = None, *, allow_nan: bool = False):
    """``value`` as a float ``(outputs, inputs)`` array (a copy, read-only), or raise."""
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise DiagnoseError(f"{name}: expected a numeric (outputs, inputs) matrix, got {value!r}") from None
    if a.ndim != 2:
        raise DiagnoseError(f"{name}: expected an (outputs, inputs) matrix, got shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise DiagnoseError(f"{name}: has shape {a.shape}, expected {shape}")
    bad = np.isinf(a) if allow_nan else ~np.isfinite(a)
    if np.any(bad):
        i, j = np.argwhere(bad)[0]
        raise DiagnoseError(f"{name} of {channel_name(i, j)} is {a[i, j]}; it must be finite")
    a.setflags(write=False)
    return a


def real_number(name: str, value, *, low: float, high: float, low_open: bool, high_open: bool) -> float:
    """``value`` as a float in the stated interval, or raise naming the field."""
    ok = not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))
    v = float(value) if ok else float("nan")
    inside = (
        ok
        and np.isfinite(v)
        and (v > low if low_open else v >= low)
        and (v < high if high_open else v <= high)
    )
    if not inside:
        lo = "(" if low_open else "["
        hi = ")" if high_open else "]"
        raise DiagnoseError(f"{name} = {value!r}; it must be a number in {lo}{low:g}, {high:g}{hi}")
    return v


def finite_or_none(x: float) -> float | None:
    """``x`` as a float, or None where it is not finite (JSON has no NaN)."""
    return float(x) if np.isfinite(x) else None
