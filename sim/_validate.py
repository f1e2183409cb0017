"""Small shared validators that turn bad input into one-line :class:`SimError`\\ s."""

from __future__ import annotations

import reprlib

import numpy as np

from .errors import SignalError


def as_signal(name: str, x, n_channels: int | None = None, *, n_samples: int | None = None):
    """Return ``x`` as a float ``(samples, channels)`` array, or raise :class:`SignalError`.

    A 1-D array is read as a single channel.  The input is never modified.
    """
    try:
        a = np.array(x, dtype=float)  # copy: never alias the caller's array
    except (TypeError, ValueError, OverflowError) as exc:
        raise SignalError(f"{name}: not a numeric array ({exc})") from None
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2:
        raise SignalError(f"{name}: expected a (samples, channels) array, got shape {a.shape}")
    if n_channels is not None and a.shape[1] != n_channels:
        raise SignalError(
            f"{name}: has {a.shape[1]} channels, expected {n_channels} (shape (samples, {n_channels}))"
        )
    if a.shape[0] == 0:
        raise SignalError(f"{name}: has no samples; give at least one row")
    if n_samples is not None and a.shape[0] != n_samples:
        raise SignalError(f"{name}: has {a.shape[0]} samples, expected {n_samples}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise SignalError(
            f"{name}: non-finite value at sample {bad[0]}, channel {bad[1]}; remove NaN/inf first"
        )
    return a


def per_channel(name: str, value, n: int, *, nonnegative: bool = True) -> np.ndarray:
    """Broadcast a scalar or length-``n`` sequence to a float vector of length ``n``."""
    try:
        v = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise SignalError(f"{name}: expected a number or a list of {n} numbers, got {show(value)}") from None
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,):
        raise SignalError(f"{name}: expected a number or a list of {n} numbers, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise SignalError(f"{name}: must be finite, got {v.tolist()}")
    if nonnegative and np.any(v < 0):
        raise SignalError(f"{name}: must be >= 0, got {v.tolist()}")
    return v + 0.0  # -0.0 becomes 0.0: uniform(-a, a) refuses a = -0.0 ("high - low < 0")


def as_vector(name: str, x, n: int) -> np.ndarray:
    """Return ``x`` as a finite float vector of length ``n`` (one sample), or raise :class:`SignalError`."""
    try:
        v = np.array(x, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise SignalError(f"{name}: expected {n} numbers, got {show(x)}") from None
    if v.ndim == 0 and n == 1:
        v = v.reshape(1)
    if v.shape != (n,):
        raise SignalError(f"{name}: expected shape ({n},), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise SignalError(f"{name}: must be finite, got {v.tolist()}")
    return v


def count(name: str, n, *, minimum: int = 1) -> int:
    """A whole number ``>= minimum`` (not a bool), or raise :class:`SignalError`."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < minimum:
        raise SignalError(f"{name} = {show(n)}; it must be a whole number >= {minimum}")
    return int(n)


_SHORT = reprlib.Repr()  # keyword arguments need Python 3.12; set the limits instead
_SHORT.maxlong, _SHORT.maxstring, _SHORT.maxother = 24, 40, 40
_SHORT.maxlist = _SHORT.maxtuple = _SHORT.maxdict = 6
_SHORT.maxlevel = 3


def show(value) -> str:
    """A short ``repr`` for error messages: huge numbers and long lists stay one short line."""
    return _SHORT.repr(value)
