"""Informative segments of a recorded setpoint history.

The paper (Section 4) mines routine operation data and uses the stretches
"that have enough changes".  Here a segment is a NaN-free stretch of rows,
trimmed to ``lags`` samples before its first and after its last setpoint
change (and split at quiet stretches longer than ``max_quiet`` when asked).
"""

from __future__ import annotations

import numpy as np

__all__ = ["informative_segments"]


def _changes(x: np.ndarray) -> np.ndarray:
    """Per-sample flag (length ``len(x) - 1``) of a setpoint change, as identify counts them."""
    scale = np.maximum(np.max(np.abs(x), axis=0), 1e-300)
    return np.abs(np.diff(x, axis=0)) > 1e-9 * scale


def informative_segments(
    r: np.ndarray, valid: np.ndarray, *, lags: int, max_quiet: int = 0
) -> list[tuple[int, int, np.ndarray]]:
    """Candidate segments ``(start, stop, changes per setpoint)`` (0-based, ``stop`` exclusive).

    Parameters
    ----------
    r : (samples, setpoints) ndarray
    valid : (samples,) ndarray of bool
        Rows without gaps.
    lags : int
        Margin kept before the first and after the last change of each segment.
    max_quiet : int
        Split where no setpoint moves for more than this many samples (0: never).
    """
    out: list[tuple[int, int, np.ndarray]] = []
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        return out
    breaks = np.flatnonzero(np.diff(idx) > 1)
    for run in np.split(idx, breaks + 1):
        a, b = int(run[0]), int(run[-1]) + 1
        ch = np.flatnonzero(np.any(_changes(r[a:b]), axis=1)) + a + 1  # sample where the new value starts
        if ch.size == 0:
            out.append((a, b, np.zeros(r.shape[1], dtype=int)))
            continue
        groups = [ch]
        if max_quiet > 0:
            groups = np.split(ch, np.flatnonzero(np.diff(ch) > max_quiet) + 1)
        for g in groups:
            s, e = max(a, int(g[0]) - lags), min(b, int(g[-1]) + lags)
            out.append((s, e, np.sum(_changes(r[s:e]), axis=0)))
    return out
