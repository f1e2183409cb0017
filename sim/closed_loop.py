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
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ._validate import as_signal, per_channel
from .errors import SignalError
from .foptd import FOPTDModel
from .plant import realise
from .signals import as_generator

__all__ = ["Controller", "ClosedLoopResult", "closed_loop"]


class Controller(Protocol):
    def step(self, y_measured: np.ndarray, r: np.ndarray) -> np.ndarray:  # pragma: no cover
        """Return the input ``u_k`` ``(inputs,)`` for measurement ``y_k`` and setpoint ``r_k``."""


@dataclass(frozen=True, eq=False)
class ClosedLoopResult:
    """A closed-loop record.  All series are ``(samples, channels)``.

    Attributes
    ----------
    r : (samples, outputs) ndarray
        Setpoints.
    u : (samples, inputs) ndarray
        Controller outputs (plant inputs).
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

    @property
    def n_samples(self) -> int:
        return self.y.shape[0]

    @property
    def t(self) -> np.ndarray:
        """Sample times ``k * Ts``, shape ``(samples,)``."""
        return np.arange(self.n_samples) * self.sample_time


def closed_loop(
    plant: FOPTDModel,
    controller: Controller,
    setpoints,
    *,
    disturbance_model: FOPTDModel | None = None,
    disturbance=None,
    noise_std=0.0,
    rng=None,
) -> ClosedLoopResult:
    """Simulate ``controller`` against ``plant`` over the setpoint schedule.

    Parameters
    ----------
    plant : FOPTDModel
        The true process P (possibly a perturbed control model).
    controller : object with ``step(y_measured, r) -> u``
        Fresh controller; it is stepped once per sample.
    setpoints : (samples, outputs) array_like
        ``r_k``; the record has as many samples.
    disturbance_model : FOPTDModel, optional
        Unmeasured-disturbance block D (outputs x disturbances).
    disturbance : (samples, disturbances) array_like, optional
        The disturbance signal (e.g. feed flow F); required with
        ``disturbance_model``.
    noise_std : float or (outputs,) array_like
        Standard deviation of the white measurement noise (paper: 0.032).
    rng : numpy.random.Generator or int, optional
        Required when ``noise_std > 0``.

    Returns
    -------
    ClosedLoopResult
    """
    if not isinstance(plant, FOPTDModel):
        raise SignalError(f"plant: expected an FOPTDModel, got {type(plant).__name__}")
    if not callable(getattr(controller, "step", None)):
        raise SignalError("controller: needs a step(y_measured, r) -> u method")
    ny, nu = plant.shape
    r = as_signal("setpoints", setpoints, ny)
    n = r.shape[0]
    if disturbance_model is not None:
        if not isinstance(disturbance_model, FOPTDModel):
            raise SignalError(
                f"disturbance_model: expected an FOPTDModel, got {type(disturbance_model).__name__}"
            )
        if disturbance_model.n_outputs != ny or disturbance_model.sample_time != plant.sample_time:
            raise SignalError(
                "disturbance_model: must have the plant's outputs and sample time"
                f" ({ny} outputs, Ts = {plant.sample_time:g})"
            )
        if disturbance is None:
            raise SignalError("disturbance: a disturbance_model needs a disturbance signal")
        d = as_signal("disturbance", disturbance, disturbance_model.n_inputs, n_samples=n)
        y_dist = disturbance_model.simulate(d)
        d_names = disturbance_model.input_names
    else:
        if disturbance is not None:
            raise SignalError("disturbance: given without a disturbance_model")
        d = np.zeros((n, 0))
        y_dist = np.zeros((n, ny))
        d_names = ()
    std = per_channel("noise_std", noise_std, ny)
    if np.any(std > 0):
        noise = as_generator(rng).standard_normal((n, ny)) * std
    else:
        noise = np.zeros((n, ny))
    y_off = y_dist + noise  # what adds to C x in every measurement

    A, B, C = realise(plant)
    ns = A.shape[0]
    # One product per sample advances the state and gives the next noise-free output:
    # [x_{k+1}; C x_{k+1}] = [[A, B], [C A, C B]] [x_k; u_k].
    step_map = np.block([[A, B], [C @ A, C @ B]])
    xu = np.zeros(ns + nu)
    y_off = np.vstack([y_off, np.zeros((1, ny))])  # row n is never measured; it saves a branch
    u_rec = np.empty((n, nu))
    y_rec = np.empty((n, ny))
    r_seen = r.copy()  # the controller gets views of a copy: mutating them cannot corrupt the record
    step = controller.step
    ndarray, u_shape = np.ndarray, (nu,)
    t0 = time.perf_counter()
    yk = y_off[0].copy()  # the plant starts at rest: y_0 = C 0 + offsets
    for k in range(n):
        y_rec[k] = yk  # recorded before the controller sees (and might mutate) yk
        uk = step(yk, r_seen[k])
        if type(uk) is not ndarray or uk.shape != u_shape:
            uk = _input(uk, nu, k)
        u_rec[k] = uk
        xu[ns:] = uk
        w = step_map @ xu
        xu[:ns] = w[:ns]
        yk = w[ns:] + y_off[k + 1]
    elapsed = time.perf_counter() - t0
    if not np.all(np.isfinite(u_rec)):
        k = int(np.argwhere(~np.isfinite(u_rec))[0, 0])
        raise SignalError(f"controller: returned a non-finite input at sample {k}")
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
    )


def _input(uk, nu: int, k: int) -> np.ndarray:
    """A controller's output as an ``(inputs,)`` float array, or a :class:`SignalError`."""
    try:
        a = np.array(uk, dtype=float)
    except (TypeError, ValueError):
        raise SignalError(f"controller: returned {uk!r} at sample {k}; expected {nu} numbers") from None
    if a.shape != (nu,):
        raise SignalError(
            f"controller: returned shape {a.shape} at sample {k}; expected ({nu},), one value per input"
        )
    return a
