"""python-control and scipy.signal in and out: any model to ``control.StateSpace`` / ``scipy.signal.dlti``,
and any ``control`` transfer function or state space to a :class:`sim.ChannelModel`.

No slycot is needed: MIMO systems are taken apart channel by channel (SISO
subsystems), and exports are built from this package's own realisation.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from ._channel_model import ChannelModel
from ._channels import LTI
from ._discrete import tf_to_ss
from ._model import Model, as_model
from ._validate import show
from .errors import ModelError
from .names import channel_name

__all__ = ["from_control", "to_control", "to_dlti"]

_DEFAULT_LABEL = re.compile(r"^[uy]\[\d+\]$")  # python-control's default signal names


def to_control(model: Model):
    """``model`` as a discrete ``control.StateSpace`` ``(A, B, C, 0)`` with ``dt = sample_time``.

    The realisation is :meth:`state_space` of the model (for an FOPTD matrix:
    :func:`sim.realise`), with the model's signal names.
    """
    import control

    model = as_model("model", model)
    A, B, C = model.state_space()
    D = np.zeros((model.n_outputs, model.n_inputs))
    return control.ss(
        A, B, C, D, model.sample_time, inputs=list(model.input_names), outputs=list(model.output_names)
    )


def to_dlti(model: Model):
    """``model`` as a discrete ``scipy.signal.dlti`` state space ``(A, B, C, 0)``, ``dt = sample_time``."""
    from scipy.signal import dlti

    model = as_model("model", model)
    A, B, C = model.state_space()
    return dlti(A, B, C, np.zeros((model.n_outputs, model.n_inputs)), dt=model.sample_time)


def from_control(
    sys: Any,
    *,
    sample_time: float | None = None,
    delay_samples: Any = 0,
    input_names=None,
    output_names=None,
) -> ChannelModel:
    """A :class:`ChannelModel` from a SISO or MIMO ``control.TransferFunction`` or ``control.StateSpace``.

    Parameters
    ----------
    sys : control.TransferFunction or control.StateSpace
        Continuous (``dt = 0``): discretised exactly by ZOH at ``sample_time``.
        Discrete: ``dt`` must equal ``sample_time`` (which defaults to ``dt``), and
        the system must be strictly proper (``y_k`` is measured before ``u_k``).
    sample_time : float, optional
        Required for a continuous system or one with ``dt = True``.
    delay_samples : int or (outputs, inputs) array_like of int
        Dead time of each channel in whole samples, added in front of it.
    input_names, output_names : sequence of str, optional
        Default: the system's own signal names, unless they are python-control's defaults.

    Returns
    -------
    ChannelModel
        One :class:`sim.channels.LTI` channel per nonzero input–output pair.

    Raises
    ------
    ModelError
        Not a control system, missing or mismatched sample time, improper or
        non-finite channels, fractional or negative delays, or a discrete
        channel with direct feed-through; the message names the channel.

    Examples
    --------
    >>> import control
    >>> g = control.tf([[[2.0], [1.0]]], [[[5.0, 1.0], [1.0, 0.0]]])  # 2/(5s+1) and 1/s
    >>> m = from_control(g, sample_time=1.0, delay_samples=[[1, 0]])
    >>> m.markov(3)[:, 0, 0].round(4).tolist(), m.integrating.tolist()
    ([0.0, 0.3625, 0.2968], [[False, True]])
    """
    import control

    if not isinstance(sys, control.TransferFunction | control.StateSpace):
        raise ModelError(
            f"sys: expected a control.TransferFunction or control.StateSpace, got {type(sys).__name__}"
        )
    ts, dt = _timebase(sys, sample_time)
    ny, nu = sys.noutputs, sys.ninputs
    delays = _delays(delay_samples, (ny, nu))
    entries = []
    for i in range(ny):
        row: list[LTI | None] = []
        for j in range(nu):
            name = channel_name(i, j)
            try:
                a, b, c, d = _siso(sys, i, j, name)
                if d == 0 and (not np.any(b) or not np.any(c)):
                    row.append(None)
                    continue
                row.append(LTI(a, b, c, d, delay=float(delays[i, j]) * ts, dt=dt))
            except ModelError as exc:
                msg = str(exc)
                raise ModelError(msg if msg.startswith(name) else f"{name}: {msg}") from None
        entries.append(row)
    names_in = input_names if input_names is not None else _labels(sys.input_labels)
    names_out = output_names if output_names is not None else _labels(sys.output_labels)
    return ChannelModel(entries, ts, names_in, names_out)


def _timebase(sys, sample_time) -> tuple[float, float | None]:
    """``(model sample time, channel dt or None for continuous)``."""
    dt = sys.dt
    if dt is None:
        raise ModelError(
            "sys: its timebase is unspecified (dt = None); give it dt = 0 (continuous) or dt = Ts"
        )
    if sample_time is not None:
        if isinstance(sample_time, bool) or not isinstance(sample_time, int | float | np.number):
            raise ModelError(f"sample_time: expected a number > 0, got {show(sample_time)}")
        if not np.isfinite(sample_time) or sample_time <= 0:
            raise ModelError(f"sample_time = {sample_time!r}; it must be a finite number > 0")
    if dt is True:  # discrete, sample time unspecified
        if sample_time is None:
            raise ModelError("sample_time: the system is discrete with dt = True; give sample_time=...")
        return float(sample_time), float(sample_time)
    if dt == 0:
        if sample_time is None:
            raise ModelError(
                "sample_time: the system is continuous; give sample_time=... to discretise it (ZOH)"
            )
        return float(sample_time), None
    if sample_time is not None and abs(float(sample_time) - dt) > 1e-12 * dt:
        raise ModelError(
            f"sample_time = {sample_time:g} differs from the system's dt = {dt:g}; omit sample_time or use dt"
        )
    return float(dt), float(dt)


def _delays(value, shape) -> np.ndarray:
    try:
        a = np.broadcast_to(np.array(value, dtype=float), shape)
    except (TypeError, ValueError):
        raise ModelError(
            f"delay_samples: expected a whole number or an {shape} matrix, got {show(value)}"
        ) from None
    for i, j in np.argwhere(~np.isfinite(a) | (a != np.rint(a)) | (a < 0)):
        raise ModelError(
            f"delay_samples of {channel_name(i, j)} = {a[i, j]:g}; it must be a whole number of samples >= 0"
        )
    return a.astype(int)


def _siso(sys, i: int, j: int, name: str):
    """``(a, b, c, d)`` of the channel from input ``j`` to output ``i``."""
    import control

    if isinstance(sys, control.StateSpace):
        a, b, c, d = (np.asarray(m, float) for m in (sys.A, sys.B[:, j], sys.C[i], sys.D[i, j]))
        for nm, v in (("A", a), ("B", b), ("C", c), ("D", d)):
            if not np.all(np.isfinite(v)):
                raise ModelError(f"{name}: the state space's {nm} has non-finite entries; all must be finite")
        return a, b, c, float(d)
    num = np.trim_zeros(np.atleast_1d(np.asarray(sys.num[i][j], float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(sys.den[i][j], float)), "f")
    if not np.all(np.isfinite(num)) or not np.all(np.isfinite(den)) or den.size == 0:
        raise ModelError(f"{name}: transfer function with non-finite or zero denominator coefficients")
    if num.size == 0:
        return np.zeros((0, 0)), np.zeros(0), np.zeros(0), 0.0
    if num.size > den.size:
        raise ModelError(
            f"{name}: improper transfer function (numerator degree {num.size - 1} > denominator degree"
            f" {den.size - 1}); a physical channel needs a proper one: add poles or drop the extra zeros"
        )
    return tf_to_ss(num, den)


def _labels(labels) -> tuple[str, ...] | None:
    labels = list(labels)
    return None if all(_DEFAULT_LABEL.match(s) for s in labels) else tuple(labels)
