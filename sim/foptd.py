"""The FOPTD model matrix: ``K e^{-θs} / (T s + 1)`` per input–output channel.

This is the control model P0 (and, perturbed, the plant P) of the paper's
Section 2, Eq. (1), exactly discretised with a zero-order hold.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import show
from .errors import ModelError
from .names import NamedChannels, channel_name

__all__ = ["FOPTDModel"]

# A relative delay change may miss a whole sample by this much and still be
# accepted (the paper prints 33.33 % for 3 -> 4 min: +0.9999 samples).
DELAY_SNAP_SAMPLES = 0.01
# Delays given in time units must be whole samples to this relative precision.
_WHOLE_TOL = 1e-9


def sample_time_value(value: float) -> float:
    try:
        if isinstance(value, bool):  # float(True) == 1.0 would pass silently
            raise TypeError
        ts = float(value)
    except (TypeError, ValueError, OverflowError):
        raise ModelError(f"sample_time: expected a number > 0, got {show(value)}") from None
    if not np.isfinite(ts) or ts <= 0:
        raise ModelError(f"sample_time = {show(value)}; it must be a finite number > 0")
    return ts


def _matrix(name: str, value: ArrayLike, shape: tuple[int, int] | None) -> NDArray[np.float64]:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ModelError(f"{name}: expected a numeric (outputs, inputs) matrix, got {show(value)}") from None
    if a.ndim == 1 and shape is not None and shape[0] == 1:
        a = a[None, :]
    if a.ndim != 2:
        raise ModelError(f"{name}: expected an (outputs, inputs) matrix, got shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise ModelError(f"{name}: has shape {a.shape}, expected {shape} to match gain")
    if not np.all(np.isfinite(a)):
        i, j = np.argwhere(~np.isfinite(a))[0]
        raise ModelError(f"{name} of {channel_name(i, j)} is {a[i, j]}; all entries must be finite")
    a.setflags(write=False)
    return a


def signal_names(name: str, value: Sequence[str] | None, n: int, default: str) -> tuple[str, ...]:
    if value is None:
        return tuple(f"{default}{k + 1}" for k in range(n))
    if isinstance(value, str):  # tuple("RS") would silently split a string into letters
        raise ModelError(f"{name}: expected a list of {n} names, got the single string {show(value)}")
    try:
        names = tuple(value)
    except TypeError:
        raise ModelError(f"{name}: expected a list of {n} names, got {show(value)}") from None
    if len(names) != n or not all(isinstance(s, str) and s for s in names):
        raise ModelError(f"{name}: expected {n} non-empty strings, got {list(names)!r}")
    if len(set(names)) != n:
        raise ModelError(f"{name}: names must be unique, got {list(names)!r}")
    return names


@dataclass(frozen=True, eq=False, init=False)
class FOPTDModel(NamedChannels):
    """A MIMO matrix of first-order-plus-time-delay channels.

    Parameters
    ----------
    gain : (outputs, inputs) array_like
        Steady-state gains K.  A gain of exactly 0 means "no channel": its time
        constant is then ignored (it may be 0) and its delay counts as 0 samples
        (it must still be finite, >= 0 and whole).
    time_constant : (outputs, inputs) array_like
        Time constants T, in the units of ``sample_time``; > 0 wherever K != 0.
    delay : (outputs, inputs) array_like
        Dead times θ in the units of ``sample_time``; >= 0 and a whole number of
        samples (never rounded silently).
    sample_time : float
        Sample time Ts > 0 (the paper: 1 min).
    input_names, output_names : sequence of str, optional
        Signal names; default ``u1, u2, ...`` and ``y1, y2, ...``.

    Raises
    ------
    ModelError
        Naming the field and channel, for any inconsistent or impossible value.

    Examples
    --------
    >>> m = FOPTDModel([[2.0]], [[5.0]], [[1.0]], sample_time=1.0)
    >>> m.markov(3)[:, 0, 0].round(4).tolist()
    [0.0, 0.3625, 0.2968]
    """

    gain: NDArray[np.float64]
    time_constant: NDArray[np.float64]
    delay: NDArray[np.float64]
    sample_time: float
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    delay_samples: NDArray[np.int_] = field(init=False, repr=False)

    def __init__(
        self,
        gain: ArrayLike,
        time_constant: ArrayLike,
        delay: ArrayLike,
        sample_time: float = 1.0,
        input_names: Sequence[str] | None = None,
        output_names: Sequence[str] | None = None,
    ) -> None:
        set_ = object.__setattr__
        set_(self, "sample_time", sample_time_value(sample_time))
        k = _matrix("gain", gain, None)
        if k.size == 0:
            raise ModelError("gain: the model needs at least one output and one input")
        set_(self, "gain", k)
        set_(self, "time_constant", _matrix("time_constant", time_constant, k.shape))
        set_(self, "delay", _matrix("delay", delay, k.shape))
        set_(self, "delay_samples", self._check_channels())
        set_(self, "input_names", signal_names("input_names", input_names, k.shape[1], "u"))
        set_(self, "output_names", signal_names("output_names", output_names, k.shape[0], "y"))

    def _check_channels(self) -> NDArray[np.int_]:
        """Check the time constants and delays of the present channels; return the delays in samples."""
        k, t, d, ts = self.gain, self.time_constant, self.delay, self.sample_time
        active = k != 0
        for i, j in np.argwhere(active & (t <= 0)):
            raise ModelError(
                f"time_constant of {channel_name(i, j)} = {t[i, j]}; it must be > 0"
                " (use gain 0 for an absent channel)"
            )
        for i, j in np.argwhere(d < 0):
            raise ModelError(f"delay of {channel_name(i, j)} = {d[i, j]}; it must be >= 0")
        ds = d / ts
        whole = np.rint(ds)
        for i, j in np.argwhere(np.abs(ds - whole) > _WHOLE_TOL * np.maximum(1.0, whole)):
            raise ModelError(
                f"delay of {channel_name(i, j)} = {d[i, j]:g} is not a whole number of samples"
                f" (sample_time = {ts:g}); use a multiple of the sample time"
            )
        whole = np.where(active, whole, 0).astype(int)
        whole.setflags(write=False)
        return whole

    # ------------------------------------------------------------------ shape
    @property
    def n_outputs(self) -> int:
        return self.gain.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.gain.shape[1]

    @property
    def shape(self) -> tuple[int, int]:
        """``(outputs, inputs)``."""
        return self.gain.shape

    def channel_label(self, i: int, j: int) -> str:
        """Human label such as ``"p12 (S -> yT)"``."""
        return f"{channel_name(i, j)} ({self.input_names[j]} -> {self.output_names[i]})"

    # --------------------------------------------------------- discretisation
    @property
    def pole(self) -> NDArray[np.float64]:
        """Discrete pole ``a = exp(-Ts/T)`` per channel, ``(outputs, inputs)`` (0 where K = 0)."""
        with np.errstate(divide="ignore"):
            a = np.exp(-self.sample_time / np.where(self.gain != 0, self.time_constant, np.inf))
        return np.where(self.gain != 0, a, 0.0)

    def markov(self, lags: int) -> NDArray[np.float64]:
        """Exact zero-order-hold Markov parameters.

        ``h[k-1, i, j] = K (1 - a) a^(k - θ - 1)`` for ``k >= θ + 1`` and 0 before,
        with ``a = exp(-Ts/T)`` and θ in samples.  The paper's Eq. (7) writes
        ``K/T`` in place of ``K (1 - a)``; that is only the small-``Ts/T``
        approximation, so the exact form is used here.

        Parameters
        ----------
        lags : int
            Number N of Markov parameters, k = 1..N.

        Returns
        -------
        h : (lags, outputs, inputs) ndarray
        """
        n = lag_count(lags)
        a = self.pole
        k = np.arange(1, n + 1)[:, None, None]
        e = k - self.delay_samples[None] - 1
        h = np.where(e >= 0, self.gain * (1.0 - a) * a ** np.maximum(e, 0), 0.0)
        return h

    def step_response(self, lags: int) -> NDArray[np.float64]:
        """Step response samples ``s[k-1, i, j] = Σ_{m<=k} h[m-1, i, j]``, k = 1..N.

        Returns
        -------
        s : (lags, outputs, inputs) ndarray
            Equal to ``K (1 - a^(k-θ))`` for ``k >= θ + 1``.
        """
        n = lag_count(lags)
        a = self.pole
        k = np.arange(1, n + 1)[:, None, None]
        e = k - self.delay_samples[None]
        return np.where(e >= 1, self.gain * (1.0 - a ** np.maximum(e, 0)), 0.0)

    @property
    def steady_state_gain(self) -> NDArray[np.float64]:
        """``(outputs, inputs)`` steady-state gain matrix (= K)."""
        return np.array(self.gain)

    # ------------------------------------------------------------ perturbing
    def perturbed(
        self,
        *,
        gain: ArrayLike = 0.0,
        time_constant: ArrayLike = 0.0,
        delay: ArrayLike = 0.0,
        delay_samples: ArrayLike = 0,
    ) -> FOPTDModel:
        """A new model with relative parameter changes per channel.

        Parameters
        ----------
        gain, time_constant : float or (outputs, inputs) array_like
            Relative changes: 0.20 means +20 %, as in the paper's tables.
        delay : float or (outputs, inputs) array_like
            Relative delay change.  The result must land within
            ``DELAY_SNAP_SAMPLES`` (0.01) of a whole number of samples, where it
            is snapped (the paper's 33.33 % of 3 min is +1 sample).  A nonzero
            relative change of a zero delay is an error (it could only be a no-op).
        delay_samples : int or (outputs, inputs) array_like
            Delay changes given directly in whole samples, added after ``delay``.

        Raises
        ------
        ModelError
            A change would make a time constant <= 0 or a delay negative or
            fractional, naming the channel.
        """
        shp = self.shape
        g = relative_change("gain change", gain, shp)
        tc = relative_change("time_constant change", time_constant, shp)
        dr = relative_change("delay change", delay, shp)
        dsh = relative_change("delay_samples change", delay_samples, shp)
        for i, j in np.argwhere(dsh != np.rint(dsh)):
            raise ModelError(
                f"delay_samples change of {channel_name(i, j)} = {dsh[i, j]:g}; it must be a whole number"
            )
        for i, j in np.argwhere(tc <= -1):
            raise ModelError(
                f"time_constant change of {channel_name(i, j)} = {tc[i, j]:+.0%} would make T <= 0;"
                " relative changes must be > -100 %"
            )
        new_t = self.time_constant * (1.0 + tc)
        for i, j in np.argwhere((dr != 0) & (self.delay_samples == 0) & (self.gain != 0)):
            raise ModelError(
                f"delay change of {channel_name(i, j)} = {dr[i, j]:+.4g} is relative, but its delay is 0;"
                " give the change in samples (delay_samples) instead"
            )
        ds = self.delay_samples * (1.0 + dr)
        snapped = np.rint(ds)
        for i, j in np.argwhere(np.abs(ds - snapped) > DELAY_SNAP_SAMPLES):
            raise ModelError(
                f"delay change of {channel_name(i, j)} = {dr[i, j]:+.4g} gives {ds[i, j]:.4g} samples,"
                " not a whole number; give delay changes in samples (delay_samples) instead"
            )
        new_ds = snapped + np.rint(dsh)
        for i, j in np.argwhere((new_ds < 0) & (self.gain != 0)):
            raise ModelError(
                f"delay change of {channel_name(i, j)} makes the delay {new_ds[i, j]:g} samples;"
                " it must be >= 0"
            )
        return FOPTDModel(
            gain=self.gain * (1.0 + g),
            time_constant=new_t,
            delay=np.maximum(new_ds, 0) * self.sample_time,
            sample_time=self.sample_time,
            input_names=self.input_names,
            output_names=self.output_names,
        )

    # ------------------------------------------------------------ simulating
    def simulate(self, u: ArrayLike) -> NDArray[np.float64]:
        """Response to ``u`` from rest: ``y[k] = Σ_{m>=1} h_m u[k-m]``.

        Parameters
        ----------
        u : (samples, inputs) array_like

        Returns
        -------
        y : (samples, outputs) ndarray
            ``y[k]`` depends on ``u[0..k-1]`` only (strictly proper).
        """
        from scipy.signal import lfilter

        from ._validate import as_signal

        ua = as_signal("u", u, self.n_inputs)
        y = np.zeros((ua.shape[0], self.n_outputs))
        a = self.pole
        for i in range(self.n_outputs):
            for j in range(self.n_inputs):
                if self.gain[i, j] == 0:
                    continue
                d = int(self.delay_samples[i, j])
                b = np.zeros(d + 2)
                b[d + 1] = self.gain[i, j] * (1.0 - a[i, j])
                y[:, i] += lfilter(b, [1.0, -a[i, j]], ua[:, j])
        return y

    def to_control(self) -> Any:
        """The same plant as a discrete ``control.StateSpace`` (dt = Ts).

        Built from SISO ``control.c2d`` (zero-order hold) pieces times
        ``z^-θ``, joined with ``control.append`` and wired by static input and
        output maps, so no slycot is needed.
        """
        from ._control import to_control

        return to_control(self)

    def state_space(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Minimal-delay-line discrete realisation ``(A, B, C)`` (see :mod:`sim.plant`)."""
        from .plant import realise

        return realise(self)

    def __repr__(self) -> str:  # compact, readable in tracebacks and notebooks
        return (
            f"FOPTDModel({self.n_outputs}x{self.n_inputs}, Ts={self.sample_time:g}, "
            f"inputs={list(self.input_names)}, outputs={list(self.output_names)})"
        )


def lag_count(lags: int) -> int:
    if isinstance(lags, bool) or not isinstance(lags, (int, np.integer)) or lags < 1:
        raise ModelError(f"lags = {show(lags)}; it must be a whole number >= 1")
    return int(lags)


def relative_change(name: str, value: ArrayLike, shape: tuple[int, int]) -> NDArray[np.float64]:
    try:
        a = np.array(value, dtype=float)
        a = np.broadcast_to(a, shape).copy()
    except (TypeError, ValueError, OverflowError):
        raise ModelError(f"{name}: expected a number or an {shape} matrix, got {show(value)}") from None
    if not np.all(np.isfinite(a)):
        raise ModelError(f"{name}: must be finite, got {a.tolist()}")
    return a
