"""The four mismatch signatures η, σ, α, β per channel (Sections 4.1 and 4.2)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from ._validate import channel_matrix, channel_name, markov_array
from .errors import DiagnoseError
from .lag import first_nonzero_lag
from .settings import LagRule

__all__ = ["Signatures", "signatures"]

# relative spread below which an aligned h0 window counts as flat (rounding of a constant)
_FLAT = 1e-9


@dataclass(frozen=True, eq=False, init=False)
class Signatures:
    """Mismatch signatures of every channel, as the paper's Tables 1-8 print them.

    Construct it from raw values (e.g. a paper table, or a baseline recorded
    elsewhere) or with :func:`signatures` from Markov parameters.

    Parameters
    ----------
    eta : (outputs, inputs) array_like
        Scaled area index η of Eq. (18), >= 0.
    sigma : (outputs, inputs) array_like of int
        Delay shift σ = λ - λ0 in samples (Proposition 2).
    alpha, beta : (outputs, inputs) array_like
        Slope - 1 and intercept of the aligned fit ``h~ = (α+1) h~0 + β`` (Section 4.2);
        β is in the units of h.
    h0_peak : (outputs, inputs) array_like
        ``max_k |h0_k|`` of the control model, > 0; 0 marks a channel absent from
        the model (its η, α, β may then be NaN and it is not diagnosed).
    lam, lam0 : (outputs, inputs) array_like of int, optional
        First nonzero lags (1-based) of the estimate and of the model, when known.
    lags : int, optional
        Number N of Markov parameters the signatures were computed from.
    lag_rule : LagRule, optional
        The rule that found ``lam`` and ``lam0``.

    Attributes
    ----------
    present : (outputs, inputs) ndarray of bool
        Channels present in the model (``h0_peak > 0``).
    """

    eta: np.ndarray
    sigma: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    h0_peak: np.ndarray
    lam: np.ndarray | None = None
    lam0: np.ndarray | None = None
    lags: int | None = None
    lag_rule: LagRule | None = None
    present: np.ndarray = field(init=False, repr=False)

    def __init__(
        self,
        eta: ArrayLike,
        sigma: ArrayLike,
        alpha: ArrayLike,
        beta: ArrayLike,
        h0_peak: ArrayLike,
        lam: ArrayLike | None = None,
        lam0: ArrayLike | None = None,
        lags: int | None = None,
        lag_rule: LagRule | None = None,
    ) -> None:
        set_ = object.__setattr__
        given = dict(eta=eta, sigma=sigma, alpha=alpha, beta=beta, h0_peak=h0_peak, lam=lam, lam0=lam0)
        for name, value in given.items():
            set_(self, name, value)
        set_(self, "lags", lags)
        set_(self, "lag_rule", lag_rule)
        peak = channel_matrix("h0_peak", self.h0_peak)
        shape = peak.shape
        if np.any(peak < 0):
            i, j = np.argwhere(peak < 0)[0]
            raise DiagnoseError(
                f"h0_peak of {channel_name(i, j)} is {peak[i, j]}; it must be >= 0 (max |h0|)"
            )
        present = peak > 0
        set_(self, "h0_peak", peak)
        for name in ("eta", "alpha", "beta"):
            a = channel_matrix(name, getattr(self, name), shape, allow_nan=True)
            bad = present & np.isnan(a)
            if np.any(bad):
                i, j = np.argwhere(bad)[0]
                raise DiagnoseError(f"{name} of {channel_name(i, j)} is nan; it must be finite")
            set_(self, name, a)
        if np.any(self.eta[present] < 0):
            i, j = np.argwhere(present & (self.eta < 0))[0]
            raise DiagnoseError(f"eta of {channel_name(i, j)} is {self.eta[i, j]}; η of Eq. (18) is >= 0")
        for name in ("sigma", "lam", "lam0"):
            v = getattr(self, name)
            if v is None:
                continue
            a = channel_matrix(name, v, shape)
            if np.any(a != np.rint(a)):
                i, j = np.argwhere(a != np.rint(a))[0]
                raise DiagnoseError(
                    f"{name} of {channel_name(i, j)} is {a[i, j]}; it must be a whole number of lags"
                )
            a = a.astype(int)
            a.setflags(write=False)
            set_(self, name, a)
        if self.lags is not None and (
            isinstance(self.lags, bool) or not isinstance(self.lags, (int, np.integer)) or self.lags < 2
        ):
            raise DiagnoseError(f"lags = {self.lags!r}; it must be a whole number >= 2")
        if self.lag_rule is not None and not isinstance(self.lag_rule, LagRule):
            raise DiagnoseError(f"lag_rule: expected a LagRule, got {self.lag_rule!r}")
        present.setflags(write=False)
        set_(self, "present", present)

    @property
    def shape(self) -> tuple[int, int]:
        """``(outputs, inputs)``."""
        return self.h0_peak.shape

    @property
    def channels(self) -> list[str]:
        """Channel names (``p12``, ``p10_3``) in row-major (output-major) order."""
        return [channel_name(i, j) for i in range(self.shape[0]) for j in range(self.shape[1])]


def _aligned_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """α, β of the least-squares fit ``y = (α+1) x + β`` over two aligned windows (Section 4.2)."""
    xx = float(x @ x)
    if xx > 0 and np.ptp(x) <= _FLAT * np.abs(x).max():
        # a flat window (an integrator's h0 = K Ts after the delay) is collinear with the
        # intercept: the fit cannot split a change between α and β, so β = 0 and α takes it
        # (x @ x underflows to 0 only for subnormal h0, which the general fit handles)
        return float(x @ y) / xx - 1.0, 0.0
    coef = np.linalg.lstsq(np.column_stack([x, np.ones(x.size)]), y, rcond=None)[0]
    return float(coef[0]) - 1.0, float(coef[1])


def signatures(
    h: ArrayLike, h0: ArrayLike, *, noise_level: ArrayLike | None = None, lag_rule: LagRule | None = None
) -> Signatures:
    """Signatures η, σ, α, β of an estimate ``h`` against the control model ``h0``.

    * η (Eqs. 15-18): ``Σ_k |h_k - h0_k| / Σ_k |h0_k|`` over all N lags.
    * σ = λ - λ0 (Proposition 2), λ and λ0 by :func:`first_nonzero_lag` with the
      same ``lag_rule`` (``noise_level`` applies to ``h`` only: h0 is exact).
    * α, β: least squares ``h~ = (α+1) h~0 + β·1`` (Section 4.2) over the windows
      ``h0[λ0 .. λ0+κ]`` and ``h[λ .. λ+κ]`` (1-based, inclusive), κ = N - ζ,
      ζ = max(λ, λ0): κ + 1 = N - ζ + 1 lags each, so the later-starting vector
      runs to lag N.  (Counting λ from 0, i.e. as the number of leading zeros,
      the same length reads N - max(λ, λ0).)

    Parameters
    ----------
    h : (lags, outputs, inputs) array_like
        Estimated Markov parameters of the plant.
    h0 : (lags, outputs, inputs) array_like
        Markov parameters of the control model, same shape.
    noise_level : (lags, outputs, inputs) array_like, optional
        Standard errors of ``h`` for the λ rule; None uses the peak fraction alone.
    lag_rule : LagRule, optional
        Default ``LagRule()``.

    Returns
    -------
    Signatures
        With ``lam``, ``lam0``, ``lags`` and ``lag_rule`` filled in.  A channel with
        ``h0 ≡ 0`` (absent from the model) gets NaN η, α, β, σ = 0 and λ = λ0 = 0.
        An estimate channel with no coefficient passing the rule (e.g. all zero), or
        whose first one is the last lag (no window left to align: noise, on a 15x15
        record's weak channel), gets λ = λ0 (no evidence of a delay change): η and α
        (-1 for h ≡ 0) still report it.

    Raises
    ------
    DiagnoseError
        Shapes differ, an entry is not finite, or the model's own window has fewer
        than 2 lags (use more lags).
    """
    h0a = markov_array("h0", h0)
    ha = markov_array("h", h, h0a.shape)
    rule = LagRule() if lag_rule is None else lag_rule
    lam = first_nonzero_lag(ha, noise_level=noise_level, rule=rule)
    lam0 = first_nonzero_lag(h0a, rule=rule)
    n_lags, ny, nu = h0a.shape
    area0 = np.abs(h0a).sum(axis=0)
    present = area0 > 0
    eta = np.full((ny, nu), np.nan)
    alpha = np.full((ny, nu), np.nan)
    beta = np.full((ny, nu), np.nan)
    lam = np.where(present, np.where(lam == 0, lam0, lam), 0)
    for i, j in np.argwhere(present):
        eta[i, j] = np.abs(ha[:, i, j] - h0a[:, i, j]).sum() / area0[i, j]
        l1, l0 = int(lam[i, j]), int(lam0[i, j])
        if n_lags - l1 + 1 < 2 <= n_lags - l0 + 1:  # the estimate's onset leaves no window: no onset
            lam[i, j] = l1 = l0
        width = n_lags - max(l1, l0) + 1
        if width < 2:
            raise DiagnoseError(
                f"{channel_name(i, j)}: the aligned window has {width} lag"
                f" (λ = {l1}, λ0 = {l0}, N = {n_lags}); at least 2 are needed, use more lags"
            )
        x = h0a[l0 - 1 : l0 - 1 + width, i, j]
        y = ha[l1 - 1 : l1 - 1 + width, i, j]
        alpha[i, j], beta[i, j] = _aligned_fit(x, y)
    return Signatures(
        eta=eta,
        sigma=lam - lam0,
        alpha=alpha,
        beta=beta,
        h0_peak=np.abs(h0a).max(axis=0),
        lam=lam,
        lam0=lam0,
        lags=n_lags,
        lag_rule=rule,
    )
