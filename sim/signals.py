"""Deterministic-by-seed excitation signals: setpoint schedules and disturbances.

Every generator returns a float ``(samples, channels)`` array and draws its
randomness only from the ``numpy.random.Generator`` it is given.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import max_len_seq

from ._validate import as_signal, count, per_channel, show
from .errors import SignalError

__all__ = ["random_steps", "piecewise_constant", "prbs", "white", "given", "as_generator"]


def as_generator(rng: object) -> np.random.Generator:
    """Accept a ``Generator`` or an integer seed; anything else is an error."""
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and rng >= 0:
        return np.random.default_rng(int(rng))
    raise SignalError(f"rng: expected a numpy.random.Generator or a seed >= 0, got {show(rng)}")


def _n_samples(n: int) -> int:
    return count("n_samples", n)


def _n_channels(channels: int | None, value: ArrayLike) -> int:
    return int(np.size(value)) if channels is None else count("channels", channels)


def _dwell(dwell: Sequence[int]) -> tuple[int, int]:
    ok = not isinstance(dwell, str)  # "12" would otherwise unpack as (1, 2)
    try:
        lo, hi = (int(v) for v in dwell)
        ok = ok and all(float(v) == int(v) for v in dwell)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok or lo < 1 or hi < lo:
        raise SignalError(f"dwell = {show(dwell)}; give [min, max] whole samples with 1 <= min <= max")
    return lo, hi


def random_steps(
    n_samples: int,
    amplitude: ArrayLike,
    dwell: Sequence[int],
    rng: np.random.Generator | int,
    *,
    channels: int | None = None,
) -> NDArray[np.float64]:
    """Independent random steps per channel.

    Each channel holds 0 for a first dwell, then jumps to levels drawn
    uniformly in ``[-amplitude, amplitude]``, each held for a whole number of
    samples drawn uniformly from ``[dwell[0], dwell[1]]``.

    Parameters
    ----------
    n_samples : int
    amplitude : float or (channels,) array_like
        Largest excursion per channel (>= 0).
    dwell : (2,) sequence of int
        Range of hold times, in samples.
    rng : numpy.random.Generator or int
    channels : int, optional
        Number of channels when ``amplitude`` is a scalar (default 1).

    Returns
    -------
    r : (n_samples, channels) ndarray
    """
    n = _n_samples(n_samples)
    nch = _n_channels(channels, amplitude)
    amp = per_channel("amplitude", amplitude, nch)
    lo, hi = _dwell(dwell)
    g = as_generator(rng)
    out = np.zeros((n, nch))
    for c in range(nch):
        k = int(g.integers(lo, hi + 1))
        while k < n:
            hold = int(g.integers(lo, hi + 1))
            out[k : k + hold, c] = g.uniform(-amp[c], amp[c])
            k += hold
    return out


def piecewise_constant(n_samples: int, steps: Iterable[tuple[int, ArrayLike]]) -> NDArray[np.float64]:
    """An explicit schedule: ``steps`` is a list of ``(start_sample, values)`` pairs.

    Before the first start the signal is 0; each ``values`` (a number or a list
    per channel) holds from its start sample until the next start.  Starts at
    or beyond ``n_samples`` have no effect (a schedule may outlast a record).

    Returns
    -------
    r : (n_samples, channels) ndarray
    """
    n = _n_samples(n_samples)
    try:
        pairs = [(s, np.atleast_1d(np.asarray(v, dtype=float))) for s, v in steps]
    except (TypeError, ValueError, OverflowError):
        raise SignalError("steps: expected a list of [start_sample, values] pairs") from None
    if not pairs:
        raise SignalError("steps: give at least one [start_sample, values] pair")
    nch = pairs[0][1].size
    out = np.zeros((n, nch))
    prev = -1
    for idx, (s, v) in enumerate(pairs):
        whole = isinstance(s, (int, np.integer)) or (
            isinstance(s, (float, np.floating)) and float(s).is_integer()
        )
        if isinstance(s, bool) or not whole or s < 0 or s <= prev:
            raise SignalError(
                f"steps[{idx}]: start sample {show(s)} must be a whole number >= 0, after the previous start"
            )
        if v.size != nch or not np.all(np.isfinite(v)):
            raise SignalError(f"steps[{idx}]: expected {nch} finite values, got {v.tolist()}")
        out[int(s) :] = v
        prev = s
    return out


def prbs(
    n_samples: int,
    amplitude: ArrayLike,
    clock: int,
    rng: np.random.Generator | int,
    *,
    channels: int | None = None,
) -> NDArray[np.float64]:
    """Maximum-length pseudo-random binary sequences, ``±amplitude``.

    Each channel is the same m-sequence (``scipy.signal.max_len_seq``, long
    enough not to repeat within the record) held ``clock`` samples per bit and
    circularly shifted: a random offset for the first channel, the others
    spread evenly around the period, so no two channels share (or nearly
    share) a shift and they stay nearly uncorrelated.

    Parameters
    ----------
    n_samples : int
    amplitude : float or (channels,) array_like
        Level per channel (>= 0); the signal is ``±amplitude``.
    clock : int
        Samples per bit (>= 1).
    rng : numpy.random.Generator or int
    channels : int, optional
        Number of channels when ``amplitude`` is a scalar (default 1).

    Returns
    -------
    r : (n_samples, channels) ndarray
    """
    n = _n_samples(n_samples)
    nch = _n_channels(channels, amplitude)
    amp = per_channel("amplitude", amplitude, nch)
    if isinstance(clock, bool) or not isinstance(clock, (int, np.integer)) or clock < 1:
        raise SignalError(f"clock = {show(clock)}; it must be a whole number of samples >= 1")
    g = as_generator(rng)
    bits_needed = -(-n // int(clock))
    # Long enough not to repeat within the record, and to give every channel its own shift.
    nbits = max(2, int(np.ceil(np.log2(max(bits_needed, nch) + 1))))
    seq = max_len_seq(nbits)[0].astype(float) * 2.0 - 1.0
    first = int(g.integers(seq.size))
    out = np.empty((n, nch))
    for c in range(nch):
        shifted = np.roll(seq, -((first + (c * seq.size) // nch) % seq.size))
        reps = np.tile(shifted, -(-bits_needed // seq.size))[:bits_needed]
        out[:, c] = np.repeat(reps, clock)[:n] * amp[c]
    return out


def white(
    n_samples: int, std: ArrayLike, rng: np.random.Generator | int, *, channels: int | None = None
) -> NDArray[np.float64]:
    """White Gaussian noise with ``std`` per channel.

    Parameters
    ----------
    n_samples : int
    std : float or (channels,) array_like
        Standard deviation per channel (>= 0), e.g. the paper's 0.032.
    rng : numpy.random.Generator or int
    channels : int, optional
        Number of channels when ``std`` is a scalar (default 1).

    Returns
    -------
    v : (n_samples, channels) ndarray
    """
    n = _n_samples(n_samples)
    nch = _n_channels(channels, std)
    s = per_channel("std", std, nch)
    return as_generator(rng).standard_normal((n, nch)) * s


def given(name: str, x: ArrayLike, n_channels: int, n_samples: int) -> NDArray[np.float64]:
    """A signal supplied as data, checked for shape and finiteness (a copy; ``x`` is untouched).

    Returns
    -------
    x : (n_samples, n_channels) ndarray
    """
    return as_signal(name, x, n_channels, n_samples=n_samples)
