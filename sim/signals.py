"""Deterministic-by-seed excitation signals: setpoint schedules and disturbances.

Every generator returns a float ``(samples, channels)`` array and draws its
randomness only from the ``numpy.random.Generator`` it is given.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import max_len_seq

from ._validate import as_signal, per_channel
from .errors import SignalError

__all__ = ["random_steps", "piecewise_constant", "prbs", "white", "as_generator"]


def as_generator(rng) -> np.random.Generator:
    """Accept a ``Generator`` or an integer seed; anything else is an error."""
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and rng >= 0:
        return np.random.default_rng(int(rng))
    raise SignalError(f"rng: expected a numpy.random.Generator or a seed >= 0, got {rng!r}")


def _n_samples(n) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise SignalError(f"n_samples = {n!r}; it must be a whole number >= 1")
    return int(n)


def _dwell(dwell) -> tuple[int, int]:
    try:
        lo, hi = (int(v) for v in dwell)
        ok = all(float(v) == int(v) for v in dwell)
    except (TypeError, ValueError):
        ok = False
    if not ok or lo < 1 or hi < lo:
        raise SignalError(f"dwell = {dwell!r}; give [min, max] whole samples with 1 <= min <= max")
    return lo, hi


def random_steps(n_samples: int, amplitude, dwell, rng, *, channels: int | None = None) -> np.ndarray:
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
    nch = channels if channels is not None else int(np.size(amplitude))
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


def piecewise_constant(n_samples: int, steps) -> np.ndarray:
    """An explicit schedule: ``steps`` is a list of ``(start_sample, values)`` pairs.

    Before the first start the signal is 0; each ``values`` (a number or a list
    per channel) holds from its start sample until the next start.

    Returns
    -------
    r : (n_samples, channels) ndarray
    """
    n = _n_samples(n_samples)
    try:
        steps = [(s, np.atleast_1d(np.asarray(v, dtype=float))) for s, v in steps]
    except (TypeError, ValueError):
        raise SignalError("steps: expected a list of [start_sample, values] pairs") from None
    if not steps:
        raise SignalError("steps: give at least one [start_sample, values] pair")
    nch = steps[0][1].size
    out = np.zeros((n, nch))
    prev = -1
    for idx, (s, v) in enumerate(steps):
        if isinstance(s, bool) or not float(s).is_integer() or s < 0 or s <= prev:
            raise SignalError(
                f"steps[{idx}]: start sample {s!r} must be a whole number >= 0, after the previous start"
            )
        if v.size != nch or not np.all(np.isfinite(v)):
            raise SignalError(f"steps[{idx}]: expected {nch} finite values, got {v.tolist()}")
        out[int(s) :] = v
        prev = s
    return out


def prbs(n_samples: int, amplitude, clock: int, rng, *, channels: int | None = None) -> np.ndarray:
    """Maximum-length pseudo-random binary sequences, ``±amplitude``.

    Each channel is the same m-sequence (``scipy.signal.max_len_seq``, long
    enough not to repeat within the record) held ``clock`` samples per bit,
    circularly shifted by a random offset so channels are nearly uncorrelated.

    Returns
    -------
    r : (n_samples, channels) ndarray
    """
    n = _n_samples(n_samples)
    nch = channels if channels is not None else int(np.size(amplitude))
    amp = per_channel("amplitude", amplitude, nch)
    if isinstance(clock, bool) or not isinstance(clock, (int, np.integer)) or clock < 1:
        raise SignalError(f"clock = {clock!r}; it must be a whole number of samples >= 1")
    g = as_generator(rng)
    bits_needed = -(-n // int(clock))
    nbits = max(2, int(np.ceil(np.log2(bits_needed + 1))))
    seq = max_len_seq(nbits)[0].astype(float) * 2.0 - 1.0
    out = np.empty((n, nch))
    for c in range(nch):
        shifted = np.roll(seq, -int(g.integers(seq.size)))
        reps = np.tile(shifted, -(-bits_needed // seq.size))[:bits_needed]
        out[:, c] = np.repeat(reps, clock)[:n] * amp[c]
    return out


def white(n_samples: int, std, rng, *, channels: int | None = None) -> np.ndarray:
    """White Gaussian noise with ``std`` per channel.

    Returns
    -------
    v : (n_samples, channels) ndarray
    """
    n = _n_samples(n_samples)
    nch = channels if channels is not None else int(np.size(std))
    s = per_channel("std", std, nch)
    return as_generator(rng).standard_normal((n, nch)) * s


def given(name: str, x, n_channels: int, n_samples: int) -> np.ndarray:
    """A signal supplied as data, checked for shape and finiteness."""
    return as_signal(name, x, n_channels, n_samples=n_samples)
