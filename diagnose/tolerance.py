"""Maintenance tolerances expressed in signature space (Section 4.3).

Section 4.3 says the thresholds are "selected based on maintenance
requirements".  A requirement is stated in parameter terms (10 % gain, 20 %
time constant, one sample of delay); the diagnosis needs it in η-, α- and
β-space per channel.  :meth:`Tolerance.from_markov` maps it through the
noise-free signatures of the control model perturbed by exactly the tolerance,
with the same lags.  Building those perturbed Markov parameters needs the FOPTD
model, so the caller does it (:mod:`diagnose` takes arrays only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._signatures import signatures
from ._validate import channel_name, markov_array
from .errors import DiagnoseError

__all__ = ["Tolerance"]

# A signature this close to 0 (rounding of the least-squares fit) is 0: no usable bound.
_ZERO = 1e-12


def _bound(name: str, value, sign: int) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise DiagnoseError(f"tolerance.{name}: expected a number or an (outputs, inputs) matrix") from None
    if a.ndim not in (0, 2):
        raise DiagnoseError(
            f"tolerance.{name}: expected a number or an (outputs, inputs) matrix, got {a.shape}"
        )
    bad = np.isnan(a) | (a * sign <= 0)
    if np.any(bad):
        v = a[bad][0] if a.ndim else float(a)
        rel = "> 0" if sign > 0 else "< 0"
        raise DiagnoseError(f"tolerance.{name} = {v}; it must be {rel} (inf: never beyond tolerance)")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Tolerance:
    """Per-channel bounds a signature must pass to matter for maintenance.

    A value strictly beyond the bound is beyond tolerance.  Each bound is a
    number (all channels) or an ``(outputs, inputs)`` matrix; ``±inf`` disables
    a test.

    Parameters
    ----------
    eta : float or (outputs, inputs) array_like
        > 0; a channel can be mismatched only with η > ``eta``.
    alpha_hi, alpha_lo : float or (outputs, inputs) array_like
        > 0 and < 0; the gain increased when α > ``alpha_hi``, decreased when
        α < ``alpha_lo``.
    beta_hi, beta_lo : float or (outputs, inputs) array_like
        > 0 and < 0, on ``Signatures.beta_shape`` = β / ((1 + α) max|h0|); the
        time constant changed when that lies outside [``beta_lo``, ``beta_hi``].
    delay : int
        >= 1 samples; the delay changed when |σ - σ0| >= ``delay``.

    Examples
    --------
    >>> tol = Tolerance(eta=0.1, alpha_hi=0.1, alpha_lo=-0.1, beta_hi=0.02, beta_lo=-0.02)
    """

    eta: np.ndarray
    alpha_hi: np.ndarray
    alpha_lo: np.ndarray
    beta_hi: np.ndarray
    beta_lo: np.ndarray
    delay: int = 1

    def __post_init__(self) -> None:
        for name, sign in (("eta", 1), ("alpha_hi", 1), ("alpha_lo", -1), ("beta_hi", 1), ("beta_lo", -1)):
            object.__setattr__(self, name, _bound(name, getattr(self, name), sign))
        d = self.delay
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 1:
            raise DiagnoseError(f"tolerance.delay = {d!r}; give a whole number of samples >= 1")
        object.__setattr__(self, "delay", int(d))

    def broadcast(self, shape: tuple[int, int]) -> dict[str, np.ndarray]:
        """The five bounds as ``(outputs, inputs)`` arrays; raises if a matrix has another shape."""
        out = {}
        for name in ("eta", "alpha_hi", "alpha_lo", "beta_hi", "beta_lo"):
            a = getattr(self, name)
            if a.ndim == 2 and a.shape != shape:
                raise DiagnoseError(
                    f"tolerance.{name}: has shape {a.shape}, expected {shape} to match the signatures"
                )
            out[name] = np.broadcast_to(a, shape)
        return out

    @classmethod
    def from_markov(
        cls, h0, *, gain_up=None, gain_down=None, tc_up=None, tc_down=None, delay: int = 1
    ) -> Tolerance:
        """Tolerances from the control model perturbed by exactly the maintenance tolerance.

        Parameters
        ----------
        h0 : (lags, outputs, inputs) array_like
            Control-model Markov parameters (the same lags as the diagnosis).
        gain_up, gain_down : (lags, outputs, inputs) array_like, optional
            Markov parameters of the model with every gain changed by +/- the gain
            tolerance (e.g. ``model.perturbed(gain=0.1).markov(N)``).  At least one.
        tc_up, tc_down : (lags, outputs, inputs) array_like, optional
            The same with the time constants changed by +/- their tolerance.  At least one.
        delay : int
            Delay tolerance in whole samples (default 1: any change).

        Returns
        -------
        Tolerance
            ``eta``: the smallest η among the perturbations (the least change that
            matters); ``alpha_hi/lo``: α of the gain perturbations; ``beta_hi/lo``:
            ``Signatures.beta_shape`` (β / ((1 + α) max|h0|)) of the time-constant
            perturbations (its sign follows the gain's sign and the direction).  A
            bound with one side missing (only ``gain_up`` given, say) is mirrored.
            Channels absent from the model (h0 ≡ 0) get infinite bounds.

        Raises
        ------
        DiagnoseError
            Neither gain (or time-constant) perturbation given, shapes differ, or a
            perturbation leaves a present channel's α (or β) at exactly 0.
        """
        h0a = markov_array("h0", h0)
        given = {}
        for name, h in (
            ("gain_up", gain_up),
            ("gain_down", gain_down),
            ("tc_up", tc_up),
            ("tc_down", tc_down),
        ):
            if h is not None:
                given[name] = signatures(markov_array(name, h, h0a.shape), h0a)
        for kind in ("gain", "tc"):
            if f"{kind}_up" not in given and f"{kind}_down" not in given:
                raise DiagnoseError(f"tolerance: give {kind}_up or {kind}_down (perturbed Markov parameters)")
        present = np.abs(h0a).max(axis=0) > 0
        for name, sg in given.items():
            same = present & (sg.eta <= _ZERO)
            if np.any(same):
                i, j = np.argwhere(same)[0]
                raise DiagnoseError(
                    f"tolerance: {name} leaves {channel_name(i, j)} unchanged (η = 0);"
                    " it must change the channel"
                )
        eta = np.min([s.eta for s in given.values()], axis=0)
        a_lo, a_hi = _interval(
            "gain", [given[k].alpha for k in ("gain_up", "gain_down") if k in given], present
        )
        b_lo, b_hi = _interval(
            "tc", [given[k].beta_shape for k in ("tc_up", "tc_down") if k in given], present
        )
        return cls(
            eta=np.where(present, eta, np.inf),
            alpha_hi=a_hi,
            alpha_lo=a_lo,
            beta_hi=b_hi,
            beta_lo=b_lo,
            delay=delay,
        )


def _interval(kind: str, values: list[np.ndarray], present: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.stack(values)
    lo = np.full(present.shape, -np.inf)
    hi = np.full(present.shape, np.inf)
    for i, j in np.argwhere(present):
        c = v[:, i, j]
        pos, neg = c[c > _ZERO], c[c < -_ZERO]
        if pos.size == 0 and neg.size == 0:
            what = "α" if kind == "gain" else "β"
            raise DiagnoseError(
                f"tolerance: the {kind} perturbations leave {what} of {channel_name(i, j)} at 0;"
                " they must change the channel"
            )
        hi[i, j] = pos.min() if pos.size else -neg.max()
        lo[i, j] = neg.max() if neg.size else -pos.min()
    return lo, hi
