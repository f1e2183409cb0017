"""Running a controller against the plant.

Any object with a method ``step(y_measured, r) -> u`` is a controller.  At
sample ``k`` the loop measures ``y_k`` (plant output + disturbance response +
white noise), asks the controller for ``u_k`` with the setpoint ``r_k``, and
advances the plant (see :mod:`sim.plant` for the timing convention).

The record is taken before the controller sees ``y_k``, and the setpoint rows
it sees come from a private copy, so a controller that filters its arguments
in place cannot corrupt the result.  A controller must return ``inputs``
numbers per sample (no silent broadcasting of a scalar).  The per-sample loop
does one matrix product and a few copies besides the controller, because
``elapsed`` (and the closed-loop benchmark) counts the whole loop.

Dither.  A ``dither`` signal is added to the controller's output after the
controller computed it and before the plant sees it, as an excitation injected
at the actuators: the controller is not told (its own state follows the input
it chose; the plant's response to the dither reaches it as a disturbance in
the measurement).  The sum is clipped to ``u_limits`` so the dither never drives
an input past the bounds the controller respects (a rate bound is the
controller's own and does not limit the dither's steps); the record's ``u`` is the
input the plant received, and ``dither`` the signal as designed (before
clipping: an external signal, independent of the noise, which a clipped one
would not be).

Fast path.  A controller whose law is affine on most steps may offer it as a
:class:`LinearLaw`; the loop then runs controller and plant as one linear
recursion (:mod:`sim._fused_loop`).  Controllers without ``linear_law`` (or
returning ``None``) get the plain loop.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._fused_loop import Dither, LinearLaw, as_input, fused_loop
from ._model import Model, as_model
from ._validate import as_signal, per_channel
from .errors import SignalError
from .plant import realise
from .signals import as_generator

__all__ = ["Controller", "ClosedLoopResult", "closed_loop"]


class Controller(Protocol):
    def step(self, y_measured: NDArray[np.float64], r: NDArray[np.float64]) -> ArrayLike:  # pragma: no cover
        """Return the input ``u_k`` ``(inputs,)`` for measurement ``y_k`` and setpoint ``r_k``."""


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """A closed-loop record.  All series are ``(samples, channels)``.

    Attributes
    ----------
    r : (samples, outputs) ndarray
        Setpoints.
    u : (samples, inputs) ndarray
        The plant inputs: the controller's outputs, plus the dither (clipped to the
        input limits) when there is one.
    y : (samples, outputs) ndarray
        Measured outputs (what the controller and the identification see).
    y_true : (samples, outputs) ndarray
        Noise-free outputs, disturbance response included.
    d : (samples, disturbances) ndarray
        The unmeasured disturbance signal (zero columns when there is none).
    y_disturbance : (samples, outputs) ndarray
        The disturbance's contribution to the outputs.
    noise : (samples, outputs) ndarray
        The measurement noise added to ``y_true``.
    sample_time : float
    input_names, output_names, disturbance_names : tuple of str
    controller_info : dict
        Whatever the controller reports in its ``stats()`` (e.g. solver calls).
    elapsed : float
        Wall-clock seconds of the loop.
    dither : (samples, inputs) ndarray or None
        The dither added to the controller's outputs, as designed (before clipping);
        ``None`` without one.  A measured external signal: identification takes its
        columns as instruments beside the setpoints.
    """

    r: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_true: np.ndarray
    d: np.ndarray
    y_disturbance: np.ndarray
    noise: np.ndarray
    sample_time: float
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    disturbance_names: tuple[str, ...] = ()
    controller_info: dict[str, Any] = field(default_factory=dict)
    elapsed: float = 0.0
    dither: np.ndarray | None = None

    @property
    def n_samples(self) -> int:
        return self.y.shape[0]

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times ``k * Ts``, shape ``(samples,)``."""
        return np.arange(self.n_samples, dtype=float) * self.sample_time


def closed_loop(
    plant: Model,
    controller: Controller,
    setpoints: ArrayLike,
    *,
    disturbance_model: Model | None = None,
    disturbance: ArrayLike | None = None,
    noise_std: ArrayLike = 0.0,
    rng: np.random.Generator | int | None = None,
    dither: ArrayLike | None = None,
    u_limits: tuple[ArrayLike, ArrayLike] | None = None,
) -> ClosedLoopResult:
    """Simulate ``controller`` against ``plant`` over the setpoint schedule.

    Parameters
    ----------
    plant : FOPTDModel or any sim.Model (e.g. sim.ChannelModel)
        The true process P (possibly a perturbed control model).
    controller : object with ``step(y_measured, r) -> u``
        Fresh controller; it is stepped once per sample (or, on the fast
        path, follows its :class:`LinearLaw` between ``step`` calls).
    setpoints : (samples, outputs) array_like
        ``r_k``; the record has as many samples.
    disturbance_model : FOPTDModel or any sim.Model, optional
        Unmeasured-disturbance block D (outputs x disturbances).
    disturbance : (samples, disturbances) array_like, optional
        The disturbance signal (e.g. feed flow F); required with
        ``disturbance_model``.
    noise_std : float or (outputs,) array_like
        Standard deviation of the white measurement noise (paper: 0.032).
    rng : numpy.random.Generator or int, optional
        Required when ``noise_std > 0``.
    dither : (samples, inputs) array_like, optional
        Added to the controller's output before the plant (zero columns for inputs
        not dithered); see the module docstring.
    u_limits : (u_min, u_max), optional
        Each a number or ``inputs`` numbers (``-inf``/``inf`` for no bound): the plant
        input ``controller output + dither`` is clipped to them.  Give the
        controller's own bounds, so the dither cannot push an input past them.
        Without ``dither`` and ``u_limits`` the controller's output goes to the
        plant as it is.

    Returns
    -------
    ClosedLoopResult
    """
    as_model("plant", plant, SignalError)
    if not callable(getattr(controller, "step", None)):
        raise SignalError("controller: needs a step(y_measured, r) -> u method")
    ny = plant.n_outputs
    r = as_signal("setpoints", setpoints, ny)
    n = r.shape[0]
    d, y_dist, d_names = _disturbance(plant, disturbance_model, disturbance, n)
    std = per_channel("noise_std", noise_std, ny)
    if np.any(std > 0):
        noise = as_generator(rng).standard_normal((n, ny)) * std
    else:
        noise = np.zeros((n, ny))
    y_off = y_dist + noise  # what adds to C x in every measurement
    dith = _dither(dither, u_limits, plant.n_inputs, n)

    u_rec, y_rec, elapsed = _run(controller, realise(plant), r, y_off, dith)
    stats = getattr(controller, "stats", None)
    info = dict(stats()) if callable(stats) else {}
    return ClosedLoopResult(
        r=r,
        u=u_rec,
        y=y_rec,
        y_true=y_rec - noise,
        d=d,
        y_disturbance=y_dist,
        noise=noise,
        sample_time=plant.sample_time,
        input_names=plant.input_names,
        output_names=plant.output_names,
        disturbance_names=d_names,
        controller_info=info,
        elapsed=elapsed,
        dither=None if dither is None or dith is None else dith.signal.copy(),
    )


def _run(controller, abc, r: np.ndarray, y_off: np.ndarray, dith: Dither | None):
    """``(u, y, seconds)``: the fused loop when the controller offers its law, else the plain one."""
    r_seen = r.copy()  # the controller gets views of a copy: mutating them cannot corrupt the record
    t0 = time.perf_counter()
    law = _law(controller)
    if law is not None:
        u_rec, y_rec = fused_loop(law, controller, abc, r_seen, y_off, dith)
    else:
        u_rec, y_rec = _plain_loop(controller, abc, r_seen, y_off, dith)
    elapsed = time.perf_counter() - t0
    if not np.all(np.isfinite(u_rec)):
        k = int(np.argwhere(~np.isfinite(u_rec))[0, 0])
        raise SignalError(f"controller: returned a non-finite input at sample {k}")
    return u_rec, y_rec, elapsed


def _dither(signal: ArrayLike | None, limits, nu: int, n: int) -> Dither | None:
    """The checked dither and input limits (``None`` when neither is given)."""
    if signal is None and limits is None:
        return None
    e = np.zeros((n, nu)) if signal is None else as_signal("dither", signal, nu, n_samples=n)
    lo, hi = np.full(nu, -np.inf), np.full(nu, np.inf)
    if limits is not None:
        try:
            lo_given, hi_given = limits
        except (TypeError, ValueError):
            raise SignalError("u_limits: expected a pair (u_min, u_max)") from None
        lo, hi = (_bound(f"u_limits {w}", v, nu) for w, v in (("u_min", lo_given), ("u_max", hi_given)))
        if np.any(lo > hi):
            raise SignalError(f"u_limits: u_min = {lo.tolist()} exceeds u_max = {hi.tolist()}")
    lo.flags.writeable = hi.flags.writeable = e.flags.writeable = False
    return Dither(e, lo, hi)


def _bound(name: str, value, nu: int) -> np.ndarray:
    """A bound: a number or ``nu`` numbers, each finite or ``±inf`` (not NaN)."""
    try:
        v = np.broadcast_to(np.array(value, dtype=float), (nu,)).copy()
    except (TypeError, ValueError, OverflowError):
        raise SignalError(f"{name}: expected a number or {nu} numbers, got {value!r}") from None
    if np.any(np.isnan(v)):
        raise SignalError(f"{name}: has NaN; use -inf/inf for no bound")
    return v


def _disturbance(
    plant: Model, model: Model | None, signal: ArrayLike | None, n: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[str, ...]]:
    """The checked disturbance signal ``(n, disturbances)``, its output response ``(n, outputs)`` and
    the disturbance names (no columns, zeros and ``()`` without a disturbance model)."""
    ny = plant.n_outputs
    if model is None:
        if signal is not None:
            raise SignalError("disturbance: given without a disturbance_model")
        return np.zeros((n, 0)), np.zeros((n, ny)), ()
    as_model("disturbance_model", model, SignalError)
    if model.n_outputs != ny or model.sample_time != plant.sample_time:
        raise SignalError(
            "disturbance_model: must have the plant's outputs and sample time"
            f" ({ny} outputs, Ts = {plant.sample_time:g})"
        )
    if signal is None:
        raise SignalError("disturbance: a disturbance_model needs a disturbance signal")
    d = as_signal("disturbance", signal, model.n_inputs, n_samples=n)
    return d, model.simulate(d), model.input_names


def _plain_loop(controller, abc, r_seen: np.ndarray, y_off: np.ndarray, dith: Dither | None):
    """``(u, y)`` records, stepping the controller on every sample."""
    A, B, C = abc
    (n, ny), ns, nu = r_seen.shape, A.shape[0], B.shape[1]
    # One product per sample advances the state and gives the next noise-free output:
    # [x_{k+1}; C x_{k+1}] = [[A, B], [C A, C B]] [x_k; u_k].
    step_map = np.block([[A, B], [C @ A, C @ B]])
    xu = np.zeros(ns + nu)
    y_off = np.vstack([y_off, np.zeros((1, ny))])  # row n is never measured; it saves a branch
    u_rec = np.empty((n, nu))
    y_rec = np.empty((n, ny))
    step = controller.step
    ndarray, u_shape = np.ndarray, (nu,)
    yk = y_off[0].copy()  # the plant starts at rest: y_0 = C 0 + offsets
    for k in range(n):
        y_rec[k] = yk  # recorded before the controller sees (and might mutate) yk
        uk = step(yk, r_seen[k])
        if type(uk) is not ndarray or uk.shape != u_shape:
            uk = as_input(uk, nu, k)
        if dith is not None:
            uk = np.clip(uk + dith.signal[k], dith.lo, dith.hi)
        u_rec[k] = uk
        xu[ns:] = uk
        w = step_map @ xu
        xu[:ns] = w[:ns]
        yk = w[ns:] + y_off[k + 1]
    return u_rec, y_rec


def _law(controller) -> LinearLaw | None:
    """The controller's :class:`LinearLaw`, or ``None`` for the plain loop."""
    get = getattr(controller, "linear_law", None)
    law = get() if callable(get) else None
    if law is None:
        return None
    if not isinstance(law, LinearLaw):
        raise SignalError(
            f"controller: linear_law() returned {type(law).__name__}; expected a sim LinearLaw or None"
        )
    for name in ("linear_state", "linear_sync"):
        if not callable(getattr(controller, name, None)):
            raise SignalError(
                f"controller: has linear_law() but no {name}() method; add it or drop linear_law"
            )
    return law
