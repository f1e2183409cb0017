"""Maintenance tolerances expressed in signature space (Section 4.3).

Section 4.3 says the thresholds are "selected based on maintenance
requirements".  A requirement is stated in parameter terms (10 % gain, 25 %
time constant, one sample of delay); the diagnosis needs it in η-, α- and
β-space per channel.  :meth:`Tolerance.from_markov` maps it through the
noise-free signatures of the control model perturbed by exactly the tolerance,
with the same lags; :meth:`Tolerance.from_model` builds those perturbed Markov
parameters from any model object that offers ``perturbed()`` and ``markov()``
(:class:`PerturbableModel`, e.g. :class:`sim.FOPTDModel`), so :mod:`diagnose`
still imports nothing from the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._signatures import signatures
from ._statistics import alpha_to_dc, beta_shape
from ._validate import channel_name, markov_array, real_number
from .errors import DiagnoseError

__all__ = ["PerturbableModel", "Tolerance"]

# A signature this close to 0 (rounding of the least-squares fit) is 0: no usable bound.
_ZERO = 1e-12


@runtime_checkable
class PerturbableModel(Protocol):
    """What :meth:`Tolerance.from_model` needs of a model: any object with these two methods.

    :class:`sim.FOPTDModel` is one; a model of another structure qualifies when
    it offers relative gain and time-constant changes and its Markov parameters.
    """

    def perturbed(self, *, gain: float = ..., time_constant: float = ...) -> PerturbableModel:
        """A copy with every gain (or time constant) changed by the relative amount (0.1 = +10 %)."""
        ...

    def markov(self, lags: int) -> NDArray[np.float64]:
        """Markov parameters ``(lags, outputs, inputs)``, ``h[k-1]`` the coefficient of ``q^-k``."""
        ...


def _bound(name: str, value: ArrayLike, sign: int) -> NDArray[np.float64]:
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


@dataclass(frozen=True, eq=False, init=False)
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
        > 0 and < 0, on the time-constant statistic β / ((1 + α) max|h0|) (β
        relative to the fitted size of the channel, so that a gain change does
        not read as a time-constant change); the time constant changed when
        that lies outside [``beta_lo``, ``beta_hi``].
    delay : int
        >= 1 samples; the delay changed when |σ - σ0| >= ``delay``.
    time_constant_change : float, optional
        The relative time-constant change the β bounds stand for (set by
        :meth:`from_model`); it converts a detectability figure on the β
        statistic into a relative time-constant change.
    dc_hi, dc_lo : float or (outputs, inputs) array_like, optional
        > 0 and < 0, on α relative to the DC gain, ``(1 + α) Σh0 / Σh - 1`` (0 for
        a pure gain change of any size; a shape change moves it): a gain verdict
        whose value of it lies outside [``dc_lo``, ``dc_hi``] is a shape change (see
        :func:`diagnose.diagnose`'s ``dc_change``).  Set by :meth:`from_markov` from
        the time-constant perturbations; None: the gain tolerance bounds the plain
        difference α - (Σh / Σh0 - 1) instead.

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
    time_constant_change: float | None = None
    dc_hi: np.ndarray | None = None
    dc_lo: np.ndarray | None = None

    def __init__(
        self,
        eta: ArrayLike,
        alpha_hi: ArrayLike,
        alpha_lo: ArrayLike,
        beta_hi: ArrayLike,
        beta_lo: ArrayLike,
        delay: int = 1,
        time_constant_change: float | None = None,
        dc_hi: ArrayLike | None = None,
        dc_lo: ArrayLike | None = None,
    ) -> None:
        given = dict(eta=(eta, 1), alpha_hi=(alpha_hi, 1), alpha_lo=(alpha_lo, -1))
        given.update(beta_hi=(beta_hi, 1), beta_lo=(beta_lo, -1))
        if dc_hi is not None and dc_lo is not None:
            given.update(dc_hi=(dc_hi, 1), dc_lo=(dc_lo, -1))
        elif dc_hi is not None or dc_lo is not None:
            raise DiagnoseError("tolerance: give both dc_hi and dc_lo, or neither")
        else:
            object.__setattr__(self, "dc_hi", None)
            object.__setattr__(self, "dc_lo", None)
        for name, (value, sign) in given.items():
            object.__setattr__(self, name, _bound(name, value, sign))
        d = delay
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 1:
            raise DiagnoseError(f"tolerance.delay = {d!r}; give a whole number of samples >= 1")
        object.__setattr__(self, "delay", int(d))
        if time_constant_change is not None:
            time_constant_change = real_number(
                "tolerance.time_constant_change",
                time_constant_change,
                low=0.0,
                high=1.0,
                low_open=True,
                high_open=True,
            )
        object.__setattr__(self, "time_constant_change", time_constant_change)

    def broadcast(self, shape: tuple[int, int]) -> dict[str, NDArray[np.float64]]:
        """The five bounds (and ``dc_hi``/``dc_lo`` when set) as ``(outputs, inputs)`` arrays; raises if a
        matrix has another shape."""
        out = {}
        names = ("eta", "alpha_hi", "alpha_lo", "beta_hi", "beta_lo")
        for name in names + (("dc_hi", "dc_lo") if self.dc_hi is not None else ()):
            a = getattr(self, name)
            if a.ndim == 2 and a.shape != shape:
                raise DiagnoseError(
                    f"tolerance.{name}: has shape {a.shape}, expected {shape} to match the signatures"
                )
            out[name] = np.broadcast_to(a, shape)
        return out

    @classmethod
    def from_model(
        cls,
        model: PerturbableModel,
        lags: int,
        *,
        gain: float = 0.10,
        time_constant: float = 0.25,
        delay: int = 1,
    ) -> Tolerance:
        """Tolerances of a control model, from the smallest parameter changes worth maintenance.

        The same as :meth:`from_markov` with ``h0 = model.markov(lags)`` and the
        Markov parameters of ``model.perturbed(gain=±gain)`` and
        ``model.perturbed(time_constant=±time_constant)``.

        Parameters
        ----------
        model : PerturbableModel
            The control model, e.g. a :class:`sim.FOPTDModel`: any object with
            ``perturbed(gain=, time_constant=)`` and ``markov(lags)``.
        lags : int
            Number N of Markov parameters, the same as the diagnosis uses (>= 2).
        gain, time_constant : float
            Relative changes in (0, 1) that matter (0.10 = 10 %), applied up and down.
        delay : int
            Whole samples of delay change that matter (>= 1).

        Returns
        -------
        Tolerance

        Raises
        ------
        DiagnoseError
            ``model`` lacks the two methods, a change is outside (0, 1), or the
            perturbed model leaves a present channel unchanged.  Errors the
            model raises itself (e.g. ``sim.ModelError``) pass through.

        Notes
        -----
        The defaults follow the paper's own reading of its tables, which counts
        20 % and 50 % gain changes, a 50 % time-constant change and one sample
        of delay as significant and 2 % and 5 % changes as not.  The gain
        tolerance sits at the geometric middle of 5 % and 20 %.  The
        time-constant statistic is noisier than α, weakest on the channels the
        tables need it for, so its tolerance is set where a 5 % and a 50 % change
        stay about equally many standard deviations from the bound.

        Examples
        --------
        >>> from mpm_testbed import sim
        >>> tol = Tolerance.from_model(sim.wood_berry(), 80)
        >>> [round(float(a), 6) for a in tol.alpha_hi.ravel()]
        [0.1, 0.1, 0.1, 0.1]
        """
        if not isinstance(model, PerturbableModel):
            raise DiagnoseError(
                f"model: expected an object with perturbed() and markov(lags), got {type(model).__name__}"
            )
        g = real_number("tolerance gain", gain, low=0.0, high=1.0, low_open=True, high_open=True)
        t = real_number(
            "tolerance time_constant", time_constant, low=0.0, high=1.0, low_open=True, high_open=True
        )
        tol = cls.from_markov(
            model.markov(lags),
            gain_up=model.perturbed(gain=g).markov(lags),
            gain_down=model.perturbed(gain=-g).markov(lags),
            tc_up=model.perturbed(time_constant=t).markov(lags),
            tc_down=model.perturbed(time_constant=-t).markov(lags),
            delay=delay,
        )
        object.__setattr__(tol, "time_constant_change", t)
        return tol

    @classmethod
    def from_markov(
        cls,
        h0: ArrayLike,
        *,
        gain_up: ArrayLike | None = None,
        gain_down: ArrayLike | None = None,
        tc_up: ArrayLike | None = None,
        tc_down: ArrayLike | None = None,
        delay: int = 1,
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
            the time-constant statistic β / ((1 + α) max|h0|) of the time-constant
            perturbations (its sign follows the gain's sign and the direction);
            ``dc_hi/lo``: α relative to the DC gain of the time-constant perturbations
            (infinite where they leave it at 0).  A bound with one side missing (only
            ``gain_up`` given, say) is mirrored.  Channels absent from the model
            (h0 ≡ 0) get infinite bounds.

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
        b_lo, b_hi = _interval("tc", [_shape(given[k]) for k in ("tc_up", "tc_down") if k in given], present)
        d_lo, d_hi = _dc_interval(given, {"tc_up": tc_up, "tc_down": tc_down}, h0a, present)
        return cls(
            eta=np.where(present, eta, np.inf),
            alpha_hi=a_hi,
            alpha_lo=a_lo,
            beta_hi=b_hi,
            beta_lo=b_lo,
            delay=delay,
            dc_hi=d_hi,
            dc_lo=d_lo,
        )


def _dc_interval(
    given: dict, pert: dict, h0: np.ndarray, present: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(dc_lo, dc_hi)``: α relative to the DC gain of the time-constant perturbations ``pert`` (their
    signatures in ``given``), bounded like :func:`_interval`, but a channel they leave at 0 (an
    integrator, whose response has no shape parameter) gets infinite bounds instead of an error."""
    v = np.stack(
        [alpha_to_dc(given[k].alpha, markov_array(k, h, h0.shape), h0) for k, h in pert.items() if k in given]
    )
    lo = np.full(present.shape, -np.inf)
    hi = np.full(present.shape, np.inf)
    for i, j in np.argwhere(present):
        c = v[:, i, j]
        pos, neg = c[c > _ZERO], c[c < -_ZERO]
        if pos.size or neg.size:
            hi[i, j] = pos.min() if pos.size else -neg.max()
            lo[i, j] = neg.max() if neg.size else -pos.min()
    return lo, hi


def _shape(sig) -> NDArray[np.float64]:
    return beta_shape(sig.beta, sig.alpha, sig.h0_peak)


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
