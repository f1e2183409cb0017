"""Exact zero-order-hold discretisation of one channel, and the MIMO realisation of a channel matrix.

Every channel, whatever its type, becomes a :class:`Discrete` channel

    G(z) = z^-d c (zI - a)^-1 b  +  Σ_{m=1..L} taps[m-1] z^-m

a strictly proper state-space part behind ``d`` whole samples of delay, plus
direct taps on the delayed input (a finite impulse response).  Step-response
channels are all taps; a continuous channel with direct feed-through (a
lead-lag with one lag) puts its feed-through on the tap at lag ``d + 1``:
the output is sampled just before the input moves (the project's timing:
``y_k`` is measured before ``u_k`` is chosen), so the jump is seen one sample
later.  Sampled step responses then equal the continuous ones at ``t = k Ts``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

__all__ = ["Discrete", "zoh", "tf_to_ss", "realise_channels"]


@dataclass(frozen=True, eq=False)
class Discrete:
    """One discrete channel ``z^-d c (zI - a)^-1 b + Σ taps[m-1] z^-m``.

    Attributes
    ----------
    delay : int
        ``d``, whole samples in front of the state-space part.
    a : (n, n) ndarray
    b, c : (n,) ndarray
    taps : (L,) ndarray
        Coefficient of ``z^-m`` at index ``m - 1`` (lags counted from 1, delay included).
    """

    delay: int
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    taps: np.ndarray

    @property
    def n_states(self) -> int:
        return self.a.shape[0]

    def markov(self, lags: int) -> np.ndarray:
        """``h[m-1]``, m = 1..lags, shape ``(lags,)``."""
        h = np.zeros(lags)
        nt = min(lags, self.taps.size)
        h[:nt] = self.taps[:nt]
        if self.n_states:
            v = self.b.copy()
            for m in range(self.delay, lags):
                h[m] += self.c @ v
                v = self.a @ v
        return h

    def register_length(self) -> int:
        """Samples of past input this channel reads (its share of the input's shift register)."""
        return max(self.delay if self.n_states else 0, self.taps.size)


def tf_to_ss(num, den) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Controllable canonical ``(a, b, c, d)`` of the proper SISO ``num(s)/den(s)`` (highest power first).

    Unlike ``scipy.signal.tf2ss`` it does not warn about (and trim) tiny
    leading numerator coefficients: a lead of 1e-170 is a valid parameter.
    """
    den = np.asarray(den, float)
    num = np.asarray(num, float)
    n = den.size - 1
    num = np.concatenate([np.zeros(n + 1 - num.size), num]) / den[0]
    den = den / den[0]
    d = float(num[0])
    a = np.zeros((n, n))
    if n:
        a[0] = -den[1:]
        a[1:, :-1] = np.eye(n - 1)
    b = np.zeros(n)
    if n:
        b[0] = 1.0
    c = num[1:] - d * den[1:]
    return a, b, c, d


def zoh(a, b, c, d: float, ts: float, delay: int) -> Discrete:
    """Exact ZOH of the continuous SISO ``(a, b, c, d)`` behind ``delay`` whole samples.

    ``[[ad, bd], [0, 1]] = expm([[a, b], [0, 0]] Ts)`` (as ``control.c2d(..., 'zoh')``
    and ``scipy.signal.cont2discrete``); the feed-through ``d`` goes to the tap
    at lag ``delay + 1`` (see the module docstring).
    """
    a = np.atleast_2d(np.asarray(a, float))
    n = a.shape[0]
    b = np.asarray(b, float).reshape(n)
    c = np.asarray(c, float).reshape(n)
    if n:
        m = np.zeros((n + 1, n + 1))
        m[:n, :n] = a
        m[:n, n] = b
        e = expm(m * ts)
        ad, bd = e[:n, :n], e[:n, n]
    else:
        ad, bd = np.zeros((0, 0)), np.zeros(0)
    taps = np.zeros(delay + 1 if d != 0 else 0)
    if d != 0:
        taps[delay] = d
    return Discrete(delay=delay, a=ad, b=bd, c=c, taps=taps)


def input_registers(reg_len: list[int], channel_states: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``A``, ``B`` of the per-input delay registers, with room for ``channel_states`` more states.

    Input ``j``'s register holds its last ``reg_len[j]`` values (``u_{k-1-p}`` at position ``p``),
    registers first in input order; ``reg_start[j]`` is where input ``j``'s begins and
    ``reg_start[-1]`` where the channels' states begin.
    """
    reg_start = np.concatenate([[0], np.cumsum(reg_len)]).astype(int)
    n = int(reg_start[-1]) + channel_states
    A = np.zeros((n, n))
    B = np.zeros((n, len(reg_len)))
    for j, length in enumerate(reg_len):
        s = reg_start[j]
        if length:
            B[s, j] = 1.0
            for m in range(1, length):
                A[s + m, s + m - 1] = 1.0
    return A, B, reg_start


def realise_channels(grid, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C)`` of a matrix of :class:`Discrete` channels (``None`` = absent), D = 0.

    One shift register per input, as long as the longest stretch of past input
    any of its channels reads, is shared by the input's channels; register
    position ``p`` holds ``u_{k-1-p}``.  Each channel's states follow, in
    row-major channel order, fed from the register at its delay; taps are
    output weights on the register.  For first-order channels without taps this
    is exactly :func:`sim.realise` of the corresponding FOPTD matrix.

    Returns
    -------
    A : (states, states) ndarray
    B : (states, inputs) ndarray
    C : (outputs, states) ndarray
    """
    ny, nu = shape
    reg_len = [
        max((grid[i][j].register_length() for i in range(ny) if grid[i][j]), default=0) for j in range(nu)
    ]
    chans = [(i, j) for i in range(ny) for j in range(nu) if grid[i][j] is not None]
    A, B, reg_start = input_registers(reg_len, sum(grid[i][j].n_states for i, j in chans))
    n, n_reg = A.shape[0], int(reg_start[-1])
    C = np.zeros((ny, n))
    row = n_reg
    for i, j in chans:
        ch = grid[i][j]
        k = ch.n_states
        if k:
            sl = slice(row, row + k)
            A[sl, sl] = ch.a
            if ch.delay == 0:
                B[sl, j] = ch.b
            else:
                A[sl, reg_start[j] + ch.delay - 1] = ch.b
            C[i, sl] = ch.c
            row += k
        nt = ch.taps.size
        if nt:
            C[i, reg_start[j] : reg_start[j] + nt] += ch.taps
    return A, B, C
