"""Seeded random MIMO FOPTD plants with the excitation that goes with them.

:func:`random_plant` draws a plant of any size (square or not) whose channels
span the cases a mismatch detector must handle: strong and *weak* channels
(a per-sample contribution below the measurement noise), fast and slow ones,
short and long dead times, a share of *absent* channels (gain 0) and a gain
matrix from well- to ill-conditioned.  It also returns the setpoint amplitudes,
an unmeasured disturbance and the MPC horizon that keep the closed loop
excited and inside the default input bounds, so that a generated plant is a
complete test case.

Each channel's size is set by its per-sample signal-to-noise ratio
``snr = max_k |h_k| * input_scale / noise_std`` (``max_k |h_k| = |K| (1 -
e^{-Ts/T})``, the first Markov coefficient): strong channels draw it
log-uniformly in ``snr``, weak ones in ``weak_snr`` (below 1: one sample of
the channel's response is smaller than the noise), absent ones have gain 0.
Gain signs are random.  Time constants are log-uniform in ``time_constant``
and delays uniform whole samples in ``delay``, independently per channel.
The strong gains are then pulled toward the gain matrix's rank-one part
until its condition number is nearest a target drawn log-uniformly in
``condition`` (the draw is repeated until it lands inside the range and
every strong channel keeps ``snr >= 1``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._validate import show
from .errors import ModelError
from .foptd import FOPTDModel
from .signals import as_generator

__all__ = ["GeneratedPlant", "random_plant"]

# Largest side of a generated plant: beyond the 20-80 outputs of industrial MPCs, so a typo cannot ask
# for millions of channels (names are unambiguous at any size: p{i}{j} below 10, p{i}_{j} beyond).
_MAX_SIDE = 100
# Points of the mixing weight searched for the wanted condition number.
_MIX_GRID = np.linspace(0.0, 0.995, 200)


@dataclass(frozen=True, eq=False)
class GeneratedPlant:
    """A random plant and the excitation designed for it.

    Attributes
    ----------
    model : FOPTDModel
        The plant (and nominal control model), ``(outputs, inputs)``.
    disturbance : FOPTDModel
        An unmeasured disturbance block ``(outputs, 1)``.
    disturbance_amplitude : float
        Amplitude of the disturbance's random steps.
    setpoint_amplitude : (outputs,) ndarray
        Amplitudes of the setpoints' random steps, scaled so that the steady
        inputs they need have an RMS of about ``input_scale``.
    noise_std : float
        Standard deviation of the white measurement noise the weak channels are measured against.
    input_scale : float
        The input RMS the excitation was designed for.
    snr : (outputs, inputs) ndarray
        Per-sample signal-to-noise ratio of each channel,
        ``max_k |h_k| * input_scale / noise_std`` (0 for absent channels).
    weak, absent : (outputs, inputs) ndarray of bool
        Channels drawn weak (``snr < 1``) and absent (gain 0).
    condition : float
        2-norm condition number of the gain matrix.
    prediction_horizon : int
        An MPC prediction horizon covering the slowest channel: the largest
        delay plus 1.5 time constants over the present channels, in samples (>= 10).
    lags : int
        Markov parameters that cover 3 time constants past the dead time of
        every channel (at least 80).
    """

    model: FOPTDModel
    disturbance: FOPTDModel
    disturbance_amplitude: float
    setpoint_amplitude: NDArray[np.float64]
    noise_std: float
    input_scale: float
    snr: NDArray[np.float64]
    weak: NDArray[np.bool_]
    absent: NDArray[np.bool_]
    condition: float
    prediction_horizon: int
    lags: int


def _side(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= _MAX_SIDE:
        raise ModelError(f"{name} = {show(v)}; give a whole number from 1 to {_MAX_SIDE}")
    return int(v)


def _range(name: str, v, *, low: float, positive: bool = True) -> tuple[float, float]:
    """A ``(lo, hi)`` pair with ``low <= lo <= hi`` (``lo > low`` when ``positive``)."""
    try:
        lo, hi = (float(x) for x in v)
        if any(isinstance(x, bool) for x in v):
            raise TypeError
    except (TypeError, ValueError):
        raise ModelError(f"{name} = {show(v)}; give a range [low, high] of two numbers") from None
    bad_low = lo <= low if positive else lo < low
    if not (math.isfinite(lo) and math.isfinite(hi)) or bad_low or lo > hi:
        rel = ">" if positive else ">="
        raise ModelError(f"{name} = {show(list(v))}; give finite low <= high with low {rel} {low:g}")
    return lo, hi


def _share(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 1:
        raise ModelError(f"{name} = {show(v)}; give a fraction in [0, 1)")
    return float(v)


def _positive(name: str, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < math.inf):
        raise ModelError(f"{name} = {show(v)}; give a finite number > 0")
    return float(v)


def _loguniform(rng: np.random.Generator, lo: float, hi: float, size=None):
    return np.exp(rng.uniform(math.log(lo), math.log(hi), size))


def _masks(rng: np.random.Generator, ny: int, nu: int, n_absent: int, n_weak: int):
    """Absent and weak masks; every row and column keeps at least one strong channel."""
    strong = np.zeros((ny, nu), dtype=bool)
    rows, cols = rng.permutation(ny), rng.permutation(nu)
    for k in range(max(ny, nu)):
        strong[rows[k % ny], cols[k % nu]] = True
    free = rng.permutation(np.flatnonzero(~strong.ravel()))
    absent = np.zeros(ny * nu, dtype=bool)
    weak = np.zeros(ny * nu, dtype=bool)
    absent[free[:n_absent]] = True
    weak[free[n_absent : n_absent + n_weak]] = True
    return absent.reshape(ny, nu), weak.reshape(ny, nu)


def _condition(k: np.ndarray) -> float:
    s = np.linalg.svd(k, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else math.inf


def _conditioned(k: np.ndarray, strong: np.ndarray, target: float) -> tuple[np.ndarray, float]:
    """Pull the strong gains toward the matrix's rank-one part until the condition number is nearest
    ``target`` (in log); an ill-conditioned plant is one whose inputs act in nearly one direction."""
    u, s, vt = np.linalg.svd(k)
    rank1 = s[0] * np.outer(u[:, 0], vt[0])
    best, best_err, best_c = k, math.inf, _condition(k)
    for w in _MIX_GRID:
        kw = np.where(strong, (1 - w) * k + w * rank1, k)
        c = _condition(kw)
        err = abs(math.log(c / target)) if math.isfinite(c) else math.inf
        if err < best_err:
            best, best_err, best_c = kw, err, c
    return best, best_c


def random_plant(
    outputs: int,
    inputs: int,
    rng: np.random.Generator | int,
    *,
    snr: tuple[float, float] = (3.0, 30.0),
    weak_share: float = 0.2,
    weak_snr: tuple[float, float] = (0.3, 1.0),
    absent_share: float = 0.1,
    time_constant: tuple[float, float] = (3.0, 25.0),
    delay: tuple[int, int] = (0, 8),
    condition: tuple[float, float] = (1.0, 20.0),
    noise_std: float = 0.03,
    input_scale: float = 0.3,
    sample_time: float = 1.0,
    max_tries: int = 200,
) -> GeneratedPlant:
    """A random MIMO FOPTD plant with its excitation, reproducible from ``rng``.

    How channels, gains and the condition number are drawn: see the :mod:`sim.generate` docstring.

    Parameters
    ----------
    outputs, inputs : int
        Plant size, 1 to 9 each (square or not).
    rng : numpy.random.Generator or int
        The only source of randomness (an int is a seed).
    snr, weak_snr : (2,) tuple of float
        Ranges of the per-sample signal-to-noise ratio of strong and weak channels.
    weak_share, absent_share : float
        Shares of the channels drawn weak and absent, in [0, 1); every row and
        column keeps at least one strong channel.
    time_constant : (2,) tuple of float
        Range of time constants, > 0, in the units of ``sample_time``.
    delay : (2,) tuple of int
        Range of dead times in whole samples, >= 0.
    condition : (2,) tuple of float
        Range of the gain matrix's condition number, >= 1.
    noise_std, input_scale, sample_time : float
        Measurement noise, designed input RMS and sample time (> 0).
    max_tries : int
        Draws before giving up on the ``condition`` range.

    Returns
    -------
    GeneratedPlant

    Raises
    ------
    ModelError
        One line naming the argument: an impossible size, range or share, or a
        ``condition`` range no draw reached.

    Examples
    --------
    >>> p = random_plant(3, 5, 7)
    >>> p.model.shape, bool(p.absent.any() and p.weak.any())
    ((3, 5), True)
    """
    ny, nu = _side("outputs", outputs), _side("inputs", inputs)
    g = as_generator(rng)
    s = _settings(
        snr, weak_share, weak_snr, absent_share, time_constant, delay, condition, noise_std, input_scale,
        sample_time, max_tries,
    )  # fmt: skip
    n_absent, n_weak = _counts(ny, nu, s.weak_share, s.absent_share)
    for _ in range(s.tries):
        plant = _draw(g, ny, nu, n_absent, n_weak, s.snr, s.weak_snr, s.time_constant)
        if plant is None:
            continue
        absent, weak, tc, k, c = _condition_gains(g, plant, s.condition, s.noise / s.scale, s.ts)
        if k is None:
            continue
        dl = g.integers(s.delay[0], s.delay[1] + 1, size=(ny, nu)) * s.ts
        return _excite(g, k, tc, dl, s.ts, absent, weak, c, s.noise, s.scale, s.time_constant, s.delay)
    raise ModelError(
        f"condition = {show(list(s.condition))}: no {ny}x{nu} plant in {s.tries} draws reached it;"
        " widen the range or lower absent_share"
    )


@dataclass(frozen=True)
class _Settings:
    """The checked arguments of :func:`random_plant` (ranges as ``(low, high)`` floats)."""

    snr: tuple[float, float]
    weak_snr: tuple[float, float]
    time_constant: tuple[float, float]
    delay: tuple[int, int]
    condition: tuple[float, float]
    weak_share: float
    absent_share: float
    noise: float
    scale: float
    ts: float
    tries: int


def _settings(
    snr, weak_share, weak_snr, absent_share, time_constant, delay, condition, noise_std, input_scale,
    sample_time, max_tries,
) -> _Settings:  # fmt: skip
    """:func:`random_plant`'s keyword arguments checked, or a :class:`ModelError` naming the first bad one."""
    snr_r = _range("snr", snr, low=1.0, positive=False)
    wk_lo, wk_hi = _range("weak_snr", weak_snr, low=0.0)
    if wk_hi > 1.0:
        raise ModelError(f"weak_snr = {show(list(weak_snr))}; a weak channel has snr <= 1, give high <= 1")
    t_r = _range("time_constant", time_constant, low=0.0)
    d_lo, d_hi = _range("delay", delay, low=0.0, positive=False)
    if d_lo != int(d_lo) or d_hi != int(d_hi):
        raise ModelError(f"delay = {show(list(delay))}; give whole samples")
    c_r = _range("condition", condition, low=1.0, positive=False)
    ws, ab = _share("weak_share", weak_share), _share("absent_share", absent_share)
    noise, scale = _positive("noise_std", noise_std), _positive("input_scale", input_scale)
    ts = _positive("sample_time", sample_time)
    tries = int(_positive("max_tries", max_tries))
    return _Settings(snr_r, (wk_lo, wk_hi), t_r, (int(d_lo), int(d_hi)), c_r, ws, ab, noise, scale, ts, tries)


def _counts(ny: int, nu: int, ws: float, ab: float) -> tuple[int, int]:
    """Numbers of absent and weak channels, or a :class:`ModelError` if too few strong ones remain."""
    n = ny * nu
    n_absent, n_weak = round(ab * n), round(ws * n)
    if n - n_absent - n_weak < max(ny, nu):
        raise ModelError(
            f"weak_share + absent_share = {ws + ab:g} leaves {n - n_absent - n_weak} strong channels"
            f" in a {ny}x{nu} plant; every row and column needs one, so at least {max(ny, nu)}:"
            " lower the shares"
        )
    return n_absent, n_weak


def _draw(g, ny, nu, n_absent, n_weak, snr, weak_snr, tc_range):
    """Masks, time constants and the strong/weak per-sample sizes of one draw."""
    absent, weak = _masks(g, ny, nu, n_absent, n_weak)
    tc = _loguniform(g, tc_range[0], tc_range[1], size=(ny, nu))
    weak_level = _loguniform(g, weak_snr[0], weak_snr[1], size=(ny, nu))
    level = np.where(weak, weak_level, _loguniform(g, snr[0], snr[1], size=(ny, nu)))
    level = np.where(absent, 0.0, level)
    sign = g.choice([-1.0, 1.0], size=(ny, nu))
    return absent, weak, tc, sign * level


def _condition_gains(g, draw, cond_range, per_snr, ts):
    """Gains from the per-sample sizes of ``draw`` (:func:`_draw`), conditioned into ``cond_range``;
    ``k`` None if this draw fails."""
    absent, weak, tc, signed_snr = draw
    first = 1.0 - np.exp(-ts / tc)  # first Markov coefficient of a unit-gain channel
    k = signed_snr * per_snr / first
    strong = ~weak & ~absent
    target = float(_loguniform(g, *cond_range))
    kc, c = _conditioned(k, strong, target)
    snr_c = np.abs(kc) * first / per_snr
    if not cond_range[0] <= c <= cond_range[1] or np.any(strong & (snr_c < 1.0)):
        return absent, weak, tc, None, c
    return absent, weak, tc, kc, c


def _excite(g, k, tc, dl, ts, absent, weak, cond, noise, scale, tc_range, d_range) -> GeneratedPlant:
    """The model plus the setpoint amplitudes, disturbance and horizons designed for it."""
    ny, nu = k.shape
    k = np.where(absent, 0.0, k)  # exactly 0, not -0.0, in files written from it
    model = FOPTDModel(
        k,
        np.where(absent, 0.0, tc),
        np.where(absent, 0.0, dl),
        sample_time=ts,
        input_names=tuple(f"u{j + 1}" for j in range(nu)),
        output_names=tuple(f"y{i + 1}" for i in range(ny)),
    )
    # random steps uniform in [-a, a] have variance a^2/3; the steady inputs are K^+ r
    row = np.abs(k).max(axis=1)
    kp = np.linalg.pinv(k)
    u_rms = np.sqrt(np.diag(kp @ np.diag(row**2 / 3.0) @ kp.T)).max()
    amp = row * scale / u_rms
    d_amp = 0.1
    d_gain = g.choice([-1.0, 1.0], size=(ny, 1)) * 0.3 * amp[:, None] / d_amp
    dist = FOPTDModel(
        d_gain,
        _loguniform(g, tc_range[0], tc_range[1], size=(ny, 1)),
        g.integers(d_range[0], d_range[1] + 1, size=(ny, 1)) * ts,
        sample_time=ts,
        input_names=("d1",),
        output_names=model.output_names,
    )
    present = ~absent
    slowest = float((dl[present] / ts + 1.5 * tc[present] / ts).max())
    longest = float((dl[present] / ts + 3.0 * tc[present] / ts).max())
    first = np.where(absent, 0.0, np.abs(k) * (1.0 - np.exp(-ts / np.where(absent, 1.0, tc))))
    for a in (amp, first):
        a.setflags(write=False)
    snr = first * scale / noise
    snr.setflags(write=False)
    weak = weak.copy()
    absent = absent.copy()
    weak.setflags(write=False)
    absent.setflags(write=False)
    return GeneratedPlant(
        model=model,
        disturbance=dist,
        disturbance_amplitude=d_amp,
        setpoint_amplitude=amp,
        noise_std=noise,
        input_scale=scale,
        snr=snr,
        weak=weak,
        absent=absent,
        condition=cond,
        prediction_horizon=max(10, math.ceil(slowest)),
        lags=max(80, math.ceil(longest)),
    )
