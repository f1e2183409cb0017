"""Stepping an FOPTD model matrix: first-order states plus whole-sample delay lines.

Timing convention (used throughout the project): the plant's state ``x_k``
gives the output ``y_k = C x_k``; the input ``u_k`` chosen after measuring
``y_k`` moves the state to ``x_{k+1} = A x_k + B u_k``.  So ``y_k`` depends
on ``u`` up to ``k - 1`` only, and ``y_k = Σ_{m>=1} h_m u_{k-m}`` from rest.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._discrete import input_registers
from ._model import Model, as_model
from ._validate import as_signal, as_vector
from .errors import ModelError, SignalError
from .foptd import FOPTDModel

__all__ = ["Plant", "realise"]

_NO_D = "d: this plant has no disturbance block; omit d or give Plant a disturbance model"


def realise(model: Model) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Discrete state-space realisation ``(A, B, C)`` of ``model`` (D = 0).

    Any other :class:`sim.Model` (e.g. a :class:`sim.ChannelModel`) gives its
    own ``state_space()``, which for FOPTD channels is this same realisation.

    One shift register per input, as long as that input's longest delay, feeds
    one first-order state per nonzero channel:
    ``x_ij[k+1] = a x_ij[k] + K (1 - a) u_j[k - θ_ij]``.  The register is shared
    by every channel of an input, so the state has
    ``Σ_j max_i θ_ij + (number of channels)`` entries.

    Returns
    -------
    A : (states, states) ndarray
    B : (states, inputs) ndarray
    C : (outputs, states) ndarray
    """
    if not isinstance(model, FOPTDModel):
        return as_model("model", model).state_space()
    ny, nu = model.shape
    active = model.gain != 0
    ds = model.delay_samples
    reg_len = [int(ds[active[:, j], j].max(initial=0)) for j in range(nu)]
    chans = [(i, j) for i in range(ny) for j in range(nu) if active[i, j]]
    A, B, reg_start = input_registers(reg_len, len(chans))
    n, n_reg = A.shape[0], int(reg_start[-1])
    C = np.zeros((ny, n))
    a = model.pole
    for c, (i, j) in enumerate(chans):
        row = n_reg + c
        A[row, row] = a[i, j]
        b = model.gain[i, j] * (1.0 - a[i, j])
        d = int(ds[i, j])
        if d == 0:
            B[row, j] = b
        else:
            A[row, reg_start[j] + d - 1] = b
        C[i, row] = 1.0
    return A, B, C


class Plant:
    """A stateful plant: process channels plus an optional disturbance block.

    Parameters
    ----------
    process : FOPTDModel or any sim.Model (e.g. sim.ChannelModel)
        The plant P (outputs x manipulated inputs).
    disturbance : FOPTDModel or any sim.Model, optional
        The unmeasured-disturbance block D (same outputs x disturbance inputs),
        e.g. the feed flow F of the paper's Eq. (20); its response adds to the
        outputs.

    Notes
    -----
    Timing: :meth:`output` is ``y_k``; :meth:`step` applies ``u_k`` and returns
    ``y_{k+1}``, so ``y_k`` depends on ``u`` up to ``k - 1`` only (no
    feed-through), and :meth:`simulate` gives the same numbers in one call.

    Examples
    --------
    >>> m = FOPTDModel([[1.0]], [[2.0]], [[0.0]])
    >>> p = Plant(m)
    >>> float(p.output()[0]), round(float(p.step([1.0])[0]), 4)
    (0.0, 0.3935)
    """

    def __init__(self, process: Model, disturbance: Model | None = None) -> None:
        as_model("process", process)
        if disturbance is not None:
            as_model("disturbance", disturbance)
            if disturbance.n_outputs != process.n_outputs:
                raise ModelError(
                    f"disturbance: has {disturbance.n_outputs} outputs, the process has {process.n_outputs};"
                    " give it one row per process output"
                )
            if disturbance.sample_time != process.sample_time:
                raise ModelError(
                    f"disturbance: sample_time {disturbance.sample_time:g} differs from the process's"
                    f" {process.sample_time:g}; use the same sample time"
                )
        self.process = process
        self.disturbance = disturbance
        self._A, self._B, self._C = realise(process)
        if disturbance is not None:
            self._Ad, self._Bd, self._Cd = realise(disturbance)
        self.reset()

    @property
    def n_inputs(self) -> int:
        return self.process.n_inputs

    @property
    def n_outputs(self) -> int:
        return self.process.n_outputs

    @property
    def n_disturbances(self) -> int:
        return 0 if self.disturbance is None else self.disturbance.n_inputs

    def reset(self) -> None:
        """Return to rest (all states zero: deviation variables at the operating point)."""
        self._x = np.zeros(self._A.shape[0])
        self._xd = None if self.disturbance is None else np.zeros(self._Ad.shape[0])

    def output(self) -> NDArray[np.float64]:
        """Current output ``y_k``, shape ``(outputs,)``."""
        y = self._C @ self._x
        if self._xd is not None:
            y = y + self._Cd @ self._xd
        return y

    def step(self, u: ArrayLike, d: ArrayLike | None = None) -> NDArray[np.float64]:
        """Apply ``u_k`` (and disturbance ``d_k``) for one sample; return ``y_{k+1}``.

        Parameters
        ----------
        u : (inputs,) array_like
        d : (disturbances,) array_like, optional
            Taken as 0 when omitted (the disturbance response keeps decaying).

        Returns
        -------
        y : (outputs,) ndarray
            The output at the next sample, which depends on ``u`` up to this one.
        """
        u = as_vector("u", u, self.n_inputs)  # validate everything before touching the state
        if d is not None:
            if self._xd is None:
                raise SignalError(_NO_D)
            d = as_vector("d", d, self.n_disturbances)
        self._x = self._A @ self._x + self._B @ u
        if self._xd is not None:
            self._xd = self._Ad @ self._xd if d is None else self._Ad @ self._xd + self._Bd @ d
        return self.output()

    def simulate(self, u: ArrayLike, d: ArrayLike | None = None) -> NDArray[np.float64]:
        """Batch response from rest; the same numbers as :meth:`step` from :meth:`reset`.

        Parameters
        ----------
        u : (samples, inputs) array_like
        d : (samples, disturbances) array_like, optional

        Returns
        -------
        y : (samples, outputs) ndarray
            ``y[k]`` is the output before ``u[k]`` is applied.
        """
        ua = as_signal("u", u, self.n_inputs)
        y = self.process.simulate(ua)
        if d is not None:
            if self.disturbance is None:
                raise SignalError(_NO_D)
            y += self.disturbance.simulate(as_signal("d", d, self.n_disturbances, n_samples=ua.shape[0]))
        return y
