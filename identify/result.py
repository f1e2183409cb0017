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
