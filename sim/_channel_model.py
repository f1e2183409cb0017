"""A MIMO model whose channels may each be of a different type.

:class:`ChannelModel` holds an ``(outputs, inputs)`` matrix of channel objects
(:mod:`sim.channels`) and offers everything the rest of the project uses from
:class:`sim.FOPTDModel`: it meets the :class:`Model` protocol of :mod:`sim._model`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._channels import CHANNEL_KINDS, Channel, StepResponse
from ._discrete import Discrete, realise_channels
from ._validate import as_signal, show
from .errors import ModelError
from .foptd import (
    DELAY_SNAP_SAMPLES,
    lag_count,
    relative_change,
    sample_time_value,
    signal_names,
)
from .names import NamedChannels, channel_name

__all__ = ["ChannelModel", "from_markov"]


@dataclass(frozen=True, eq=False, init=False)
class ChannelModel(NamedChannels):
    """A MIMO model matrix of channels of any type from :mod:`sim.channels`.

    Parameters
    ----------
    entries : (outputs, inputs) nested sequence
        One entry per channel: a :class:`sim.channels.Channel`, a mapping
        ``{"kind": "soptd", "gain": ..., ...}`` (kinds: ``sim.CHANNEL_KINDS``),
        or ``0``/``None`` for no channel.
    sample_time : float
        Ts > 0; every delay must be a whole number of samples of it.
    input_names, output_names : sequence of str, optional
        Default ``u1, u2, ...`` and ``y1, y2, ...``.

    Raises
    ------
    ModelError
        One line naming the channel ``p{i}{j}``, the field and the fix.

    Examples
    --------
    >>> from mpm_testbed.sim import ChannelModel, Integrating, LeadLag
    >>> m = ChannelModel([[Integrating(0.5, delay=1.0), LeadLag(2.0, -3.0, 5.0, 2.0)]])
    >>> m.markov(3)[:, 0, 0].tolist()
    [0.0, 0.5, 0.5]
    """

    entries: tuple[tuple[Channel | None, ...], ...]
    sample_time: float
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    _discrete: tuple[tuple[Discrete | None, ...], ...] = field(init=False, repr=False)

    def __init__(
        self,
        entries: Any,
        sample_time: float = 1.0,
        input_names: Sequence[str] | None = None,
        output_names: Sequence[str] | None = None,
    ) -> None:
        set_ = object.__setattr__
        ts = sample_time_value(sample_time)
        set_(self, "sample_time", ts)
        rows = entries
        if (
            isinstance(rows, Channel | Mapping)
            or not _is_seq(rows)
            or not rows
            or not all(map(_is_seq, rows))
        ):
            raise ModelError("entries: expected an (outputs, inputs) nested list of channels")
        nu = len(rows[0])
        if nu == 0 or any(len(r) != nu for r in rows):
            raise ModelError(
                f"entries: rows have lengths {[len(r) for r in rows]}; every row needs the same >= 1"
            )
        grid = []
        disc = []
        for i, row in enumerate(rows):
            g_row: list[Channel | None] = []
            d_row: list[Discrete | None] = []
            for j, e in enumerate(row):
                ch = _channel(channel_name(i, j), e)
                g_row.append(ch)
                if ch is None or ch.is_zero:
                    d_row.append(None)
                    continue
                try:
                    d_row.append(ch.discrete(ts))
                except ModelError as exc:
                    raise ModelError(f"{channel_name(i, j)} ({ch.kind}): {exc}") from None
            grid.append(tuple(g_row))
            disc.append(tuple(d_row))
        set_(self, "entries", tuple(grid))
        set_(self, "_discrete", tuple(disc))
        set_(self, "input_names", signal_names("input_names", input_names, nu, "u"))
        set_(self, "output_names", signal_names("output_names", output_names, len(grid), "y"))

    # ------------------------------------------------------------------ shape
    @property
    def shape(self) -> tuple[int, int]:
        """``(outputs, inputs)``."""
        return len(self.entries), len(self.entries[0])

    @property
    def n_outputs(self) -> int:
        return self.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.shape[1]

    def channel(self, i: int, j: int) -> Channel | None:
        """The channel object from 0-based input ``j`` to output ``i`` (None when absent)."""
        return self.entries[i][j]

    def channel_label(self, i: int, j: int) -> str:
        """Human label such as ``"p12 (S -> yT)"``."""
        return f"{channel_name(i, j)} ({self.input_names[j]} -> {self.output_names[i]})"

    def _map(self, fn, dtype=float) -> np.ndarray:
        ny, nu = self.shape
        return np.array([[fn(i, j) for j in range(nu)] for i in range(ny)], dtype=dtype)

    def _each(self, fn: Callable[[Channel], Any], absent: Any, dtype: Any = float) -> np.ndarray:
        """``(outputs, inputs)`` of ``fn(channel)`` for present channels, ``absent`` elsewhere."""
        return self._map(lambda i, j: absent if (c := self._live(i, j)) is None else fn(c), dtype)

    def _live(self, i: int, j: int) -> Channel | None:
        """The channel at ``(i, j)`` when it is present and not identically zero, else None."""
        return self.entries[i][j] if self._discrete[i][j] is not None else None

    @property
    def kinds(self) -> np.ndarray:
        """``(outputs, inputs)`` channel kinds (``""`` where absent)."""
        return self._each(lambda c: c.kind, "", object)

    @property
    def active(self) -> np.ndarray:
        """``(outputs, inputs)`` bool: channels present and not identically zero."""
        return self._map(lambda i, j: self._discrete[i][j] is not None, bool)

    @property
    def integrating(self) -> np.ndarray:
        """``(outputs, inputs)`` bool: channels with a pole at s = 0 (z = 1)."""
        return self._each(lambda c: c.integrating, False, bool)

    @property
    def delay_samples(self) -> np.ndarray:
        """``(outputs, inputs)`` whole-sample dead times (0 for absent channels)."""
        ts = self.sample_time
        return self._each(lambda c: c.delay_samples(ts), 0, int)

    @property
    def steady_state_gain(self) -> np.ndarray:
        """``(outputs, inputs)`` final values of the unit step responses.

        ``±inf`` (the sign of the ramp) for an integrating channel, whose step
        response has no final value; 0 for absent channels.
        """
        return self._each(lambda c: c.steady_state_gain, 0.0)

    # ------------------------------------------------------------ responses
    def markov(self, lags: int) -> np.ndarray:
        """Exact ZOH Markov parameters ``h`` of shape ``(lags, outputs, inputs)``."""
        n = lag_count(lags)
        h = np.zeros((n, *self.shape))
        for i, row in enumerate(self._discrete):
            for j, ch in enumerate(row):
                if ch is not None:
                    h[:, i, j] = ch.markov(n)
        return h

    def step_response(self, lags: int) -> np.ndarray:
        """Step response ``s[k-1] = Σ_{m<=k} h[m-1]``, shape ``(lags, outputs, inputs)``."""
        return np.cumsum(self.markov(lags), axis=0)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Discrete realisation ``(A, B, C)`` (D = 0) with one shared delay register per input.

        See :func:`sim._discrete.realise_channels`; step-response channels are taps on the register.
        """
        return realise_channels(self._discrete, self.shape)

    def simulate(self, u) -> np.ndarray:
        """Response to ``u`` ``(samples, inputs)`` from rest, ``(samples, outputs)``; ``y[k]`` uses ``u[:k]``.

        Same numbers as stepping :meth:`state_space` (to rounding).
        """
        from scipy.signal import lfilter, ss2tf

        u = as_signal("u", u, self.n_inputs)
        y = np.zeros((u.shape[0], self.n_outputs))
        for i, row in enumerate(self._discrete):
            for j, ch in enumerate(row):
                if ch is None:
                    continue
                if ch.taps.size:
                    y[:, i] += lfilter(np.r_[0.0, ch.taps], [1.0], u[:, j])
                if ch.n_states:
                    num, den = ss2tf(ch.a, ch.b[:, None], ch.c[None, :], np.zeros((1, 1)))
                    y[:, i] += lfilter(np.r_[np.zeros(ch.delay), num[0]], den, u[:, j])
        return y

    def to_control(self):
        """The model as a discrete ``control.StateSpace`` (dt = Ts), built without slycot."""
        from ._convert import to_control

        return to_control(self)

    def to_dlti(self):
        """The model as a discrete ``scipy.signal.dlti`` state space (dt = Ts)."""
        from ._convert import to_dlti

        return to_dlti(self)

    # ------------------------------------------------------------ perturbing
    def perturbed(self, *, delay=0.0, delay_samples=0, **changes) -> ChannelModel:
        """A new model with relative parameter changes and whole-sample delay changes per channel.

        Parameters
        ----------
        delay : float or (outputs, inputs) array_like
            Relative delay change, snapped to whole samples within 0.01 sample as
            :meth:`sim.FOPTDModel.perturbed` does.
        delay_samples : int or (outputs, inputs) array_like
            Delay changes in whole samples.
        **changes : float or (outputs, inputs) array_like
            Relative change of any parameter by name (``gain``, ``time_constant``,
            ``time_constant2``, ``lead``, ``natural_frequency``, ``damping``).  A
            number applies to every channel that has the parameter; a matrix
            entry that is nonzero on a channel without it is an error.

        Raises
        ------
        ModelError
            Naming the channel, for an unknown parameter or an impossible result.
        """
        shp = self.shape
        mats = {k: relative_change(f"{k} change", v, shp) for k, v in changes.items()}
        scalar = {k: np.ndim(v) == 0 for k, v in changes.items()}
        dr = relative_change("delay change", delay, shp)
        dsh = relative_change("delay_samples change", delay_samples, shp)
        known = {p for c in CHANNEL_KINDS.values() for p in c.parameters}
        for k in mats:
            if k not in known:
                raise ModelError(
                    f"{k}: no channel type has this parameter; use one of {', '.join(sorted(known))}"
                )
        ds0 = self.delay_samples
        ts = self.sample_time
        out = []
        for i, row in enumerate(self.entries):
            new_row = []
            for j, entry in enumerate(row):
                name = channel_name(i, j)
                ch = self._live(i, j)
                if ch is None:
                    new_row.append(entry)
                    continue
                ch_changes = {}
                for k, m in mats.items():
                    if k in ch.parameters:
                        ch_changes[k] = float(m[i, j])
                    elif m[i, j] != 0 and not scalar[k]:
                        raise ModelError(
                            f"{k} change of {name} = {m[i, j]:+.4g}, but a {ch.kind} channel has no {k};"
                            f" its parameters are {', '.join(ch.parameters)}"
                        )
                shift = _delay_shift(name, dr[i, j], dsh[i, j], int(ds0[i, j]))
                try:
                    new = ch.perturbed(**ch_changes)
                    new_row.append(new.shifted(shift, ts) if shift else new)
                except ModelError as exc:
                    raise ModelError(f"{name} ({ch.kind}): {exc}") from None
            out.append(new_row)
        return ChannelModel(out, self.sample_time, self.input_names, self.output_names)

    def __repr__(self) -> str:
        kinds = sorted({k for k in self.kinds.ravel() if k})
        return (
            f"ChannelModel({self.n_outputs}x{self.n_inputs}, Ts={self.sample_time:g}, kinds={kinds}, "
            f"inputs={list(self.input_names)}, outputs={list(self.output_names)})"
        )


def from_markov(h, *, sample_time: float = 1.0, input_names=None, output_names=None) -> ChannelModel:
    """A step-response :class:`ChannelModel` from Markov parameters ``h`` ``(lags, outputs, inputs)``.

    Each channel is :class:`sim.channels.StepResponse` of ``cumsum(h)``, e.g. an
    identified ``MarkovEstimate.h`` turned into a DMC-style model.
    """
    try:
        a = np.array(h, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(f"h: expected a numeric (lags, outputs, inputs) array, got {show(h)}") from None
    if a.ndim != 3 or 0 in a.shape:
        raise ModelError(f"h: expected a (lags, outputs, inputs) array, got shape {a.shape}")
    s = np.cumsum(a, axis=0)
    entries = [[StepResponse(s[:, i, j]) for j in range(a.shape[2])] for i in range(a.shape[1])]
    return ChannelModel(entries, sample_time, input_names, output_names)


def _is_seq(x) -> bool:
    return isinstance(x, list | tuple) or (isinstance(x, np.ndarray) and x.ndim >= 1)


def _channel(name: str, e) -> Channel | None:
    if e is None or (isinstance(e, int | float) and not isinstance(e, bool) and e == 0):
        return None
    if isinstance(e, Channel):
        return e
    if isinstance(e, Mapping):
        spec = dict(e)
        kind = spec.pop("kind", None)
        cls = CHANNEL_KINDS.get(kind)
        if cls is None:
            raise ModelError(f"{name}: kind = {show(kind)}; use one of {', '.join(CHANNEL_KINDS)}")
        try:
            return cls(**spec)
        except TypeError as exc:
            raise ModelError(f"{name} ({kind}): {exc}; see sim.{cls.__name__} for its parameters") from None
        except ModelError as exc:
            raise ModelError(f"{name}: {exc}") from None
    raise ModelError(
        f"{name}: expected a channel (e.g. sim.FOPTD(...)), a mapping with 'kind', or 0; got {show(e)}"
    )


def _delay_shift(name: str, rel: float, samples: float, d0: int) -> int:
    if samples != np.rint(samples):
        raise ModelError(f"delay_samples change of {name} = {samples:g}; it must be a whole number")
    if rel == 0:
        return int(samples)
    if d0 == 0:
        raise ModelError(
            f"delay change of {name} = {rel:+.4g} is relative, but its delay is 0;"
            " give the change in samples (delay_samples) instead"
        )
    ds = d0 * (1.0 + rel)
    if abs(ds - round(ds)) > DELAY_SNAP_SAMPLES:
        raise ModelError(
            f"delay change of {name} = {rel:+.4g} gives {ds:.4g} samples, not a whole number;"
            " give delay changes in samples (delay_samples) instead"
        )
    return round(ds) - d0 + int(samples)
