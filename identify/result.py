"""The one result type every estimator returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import IdentifyError

__all__ = ["MarkovEstimate"]


@dataclass(frozen=True, eq=False)
class MarkovEstimate:
    """Estimated Markov parameters of the plant, with what produced them.

    Attributes
    ----------
    h : (lags, outputs, inputs) ndarray
        ``h[k-1, i, j]`` is the coefficient of ``q^-k`` from input ``j`` to
        output ``i``.  Measured disturbances, when given, are the last columns.
    stderr : (lags, outputs, inputs) ndarray or None
        Per-coefficient standard error (linearised; see each method), or None
        when the method yields none.
    method : str
        ``"subspace"``, ``"varx"``, ``"kernel"`` or a user method's name.
    settings : dict
        The settings actually used (lags, horizons, orders, ...).
    n_samples : int
        Samples in the record.
    elapsed : float
        Wall-clock seconds of the estimate (checks included).
    saturation : float or None
        Share of samples with at least one input at a bound (None without ``u_limits``).
    warnings : tuple of str
        Reasons to distrust the estimate (e.g. frequent saturation).
    residual_std : (outputs,) ndarray or None
        One-step residual standard deviation per output, when the method has one.
    info : dict
        Method-specific extras (chosen order, hyperparameters, criterion values).
    input_names, output_names : tuple of str
    """

    h: np.ndarray
    stderr: np.ndarray | None
    method: str
    settings: dict[str, Any]
    n_samples: int
    elapsed: float
    saturation: float | None = None
    warnings: tuple[str, ...] = ()
    residual_std: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        h = np.array(self.h, dtype=float)
        if h.ndim != 3:
            raise IdentifyError(f"h: expected a (lags, outputs, inputs) array, got shape {h.shape}")
        h.setflags(write=False)
        object.__setattr__(self, "h", h)
        if self.stderr is not None:
            s = np.array(self.stderr, dtype=float)
            if s.shape != h.shape:
                raise IdentifyError(f"stderr: has shape {s.shape}, expected {h.shape} to match h")
            s.setflags(write=False)
            object.__setattr__(self, "stderr", s)
        if self.residual_std is not None:
            rs = np.array(self.residual_std, dtype=float).reshape(-1)
            rs.setflags(write=False)
            object.__setattr__(self, "residual_std", rs)
        object.__setattr__(self, "warnings", tuple(self.warnings))
        _, ny, nu = h.shape
        if not self.output_names:
            object.__setattr__(self, "output_names", tuple(f"y{i + 1}" for i in range(ny)))
        if not self.input_names:
            object.__setattr__(self, "input_names", tuple(f"u{j + 1}" for j in range(nu)))

    @property
    def lags(self) -> int:
        return self.h.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        """``(outputs, inputs)`` of the identified model."""
        return self.h.shape[1], self.h.shape[2]

    def step_response(self) -> np.ndarray:
        """Step response of the estimate, ``s[k-1] = Σ_{m<=k} h[m-1]``.

        Returns
        -------
        s : (lags, outputs, inputs) ndarray
        """
        return np.cumsum(self.h, axis=0)

    def fir(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The estimate as a finite-impulse-response state space ``(A, B, C)`` (D = 0).

        One shift register of ``lags`` past values per input, state
        ``x_k = [u_{k-1}, ..., u_{k-lags}]`` input by input, and
        ``y_k = Σ_m h_m u_{k-m}``: exactly the estimate's Markov parameters and
        zero after them.

        Returns
        -------
        A : (lags * inputs, lags * inputs) ndarray
        B : (lags * inputs, inputs) ndarray
        C : (outputs, lags * inputs) ndarray
        """
        n, ny, nu = self.h.shape
        shift = np.eye(n, k=-1)
        A = np.kron(np.eye(nu), shift)
        B = np.kron(np.eye(nu), np.eye(n, 1))
        C = np.transpose(self.h, (1, 2, 0)).reshape(ny, nu * n)
        return A, B, C

    def to_control(self, sample_time: float | None = None):
        """The estimate as a discrete ``control.StateSpace`` (the FIR of :meth:`fir`).

        Parameters
        ----------
        sample_time : float, optional
            The record's sample time; without it ``dt = True`` (discrete, unspecified).
        """
        import control

        A, B, C = self.fir()
        dt = _dt(sample_time)
        d = np.zeros(self.h.shape[1:])
        return control.ss(A, B, C, d, dt, inputs=list(self.input_names), outputs=list(self.output_names))

    def to_dlti(self, sample_time: float | None = None):
        """The estimate as a discrete ``scipy.signal.dlti`` state space (the FIR of :meth:`fir`).

        Parameters
        ----------
        sample_time : float, optional
            The record's sample time; without it ``dt = True`` (discrete, unspecified).
        """
        from scipy.signal import dlti

        A, B, C = self.fir()
        return dlti(A, B, C, np.zeros(self.h.shape[1:]), dt=_dt(sample_time))


def _dt(sample_time) -> float | bool:
    if sample_time is None:
        return True
    if isinstance(sample_time, bool) or not isinstance(sample_time, int | float | np.integer | np.floating):
        raise IdentifyError(f"sample_time: expected a number > 0, got {sample_time!r}")
    if not np.isfinite(sample_time) or sample_time <= 0:
        raise IdentifyError(f"sample_time = {sample_time!r}; it must be a finite number > 0")
    return float(sample_time)
