"""The noise floor measured on nominal records: per-channel spread, family-wise levels, detectability.

The paper's significance level I compares a signature with its value on *one*
nominal record, and the maintenance tolerance then decides.  That does not say
how far a statistic moves by estimation error alone: on a weak channel the
error exceeds any tolerance; on a plant with many channels, per-channel false
alarms add up over a run.  The identification's own standard errors cannot say
it either: closed-loop estimates have errors strongly correlated across lags
(an unmeasured disturbance, a regularised prior, an estimated noise model), so
linearised per-coefficient errors understate the spread of any statistic summed
over lags by an order of magnitude.

So the spread is measured: the same statistics are computed on a batch of
independent nominal records (the control model as the plant, the same
excitation and noise), giving per channel a mean ``μ`` (the estimator's own
bias, removed from every change) and a standard deviation ``s``.  With ``B``
draws a new nominal value falls outside ``μ ± q s sqrt(1 + 1/B)`` with
probability ``2 P(t_{B-1} > q)`` if the statistic is normal, so ``q`` from
Student's t at ``false_alarm / (2 m)`` holds the chance of *any* of ``m`` tests
of a run firing at ``false_alarm`` (Bonferroni: no assumption on how the tests
depend on each other).  The tests of a run are the gain, time-constant and delay
test of every channel present in the model and the response test of every
channel absent from it.

Detectability.  A change of size X moves the statistic by about X (gain: α is
the relative gain change; delay: the fitted delay moves by the change; time
constant: β's statistic moves by its tolerance bound per tolerance-sized change),
so it is found with probability ``1 - power_miss`` once
``X >= (q + z) s sqrt(1 + 1/B)``, z the normal quantile of the power.  That
figure, in the parameter's units, is the smallest change the record would reveal
at the chosen false-alarm rate; a parameter whose figure exceeds its maintenance
tolerance is *inconclusive*.  A regularised estimate shows a change only in part
where its prior dominates: a record's ``response`` r (per statistic, measured by
``scenarios.response``) says the statistic moves by r X, so the figure is divided
by r; a move within the tolerance that over r would be beyond it is inconclusive
(a change shown in part and a neighbour's leaking in look alike).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from statistics import NormalDist
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import t as student_t

from ._signatures import Signatures
from ._statistics import alpha_to_dc, beta_shape
from ._validate import finite_or_none
from .errors import DiagnoseError

__all__ = [
    "STATISTICS",
    "NullSpread",
    "VerdictStatistics",
    "family_level",
    "information_factor",
    "verdict_statistics",
]

# gain: α; time_constant: β / ((1 + α) max|h0|); fitted_time_constant, delay: the FOPTD refit's
# log time-constant ratio log(T̂/T0) (a ratio's scatter is log-symmetric) and delay change (NaN where
# the model channel is not FOPTD); sigma: σ; eta: η; absent_gain: Σ_k h_k of channels absent from the
# model; dc_gap: α relative to the DC gain, (1 + α) Σh0 / Σh - 1 (a shape change moves α, not Σh)
STATISTICS = (
    "gain",
    "time_constant",
    "fitted_time_constant",
    "delay",
    "sigma",
    "eta",
    "absent_gain",
    "dc_gap",
)
# Two statistics of one parameter read from the same estimate: β's shape statistic and the FOPTD
# refit's time constant.  Their tails are those of the estimate's shape errors, and 30 draws show a
# heavy tail in one and none in the other by chance (on a 10x10 plant β's floor showed a t tail of 5
# degrees of freedom while the refit's looked normal, and the refit's spread over 100 further nominal
# records was 1.9 times its floor's), so the heavier tail found (the fewer degrees of freedom) sets
# the level of both.
_SAME_PARAMETER = ("time_constant", "fitted_time_constant")
# statistics a document written before they existed may lack: read as NaN (their test is skipped)
_OPTIONAL = ("dc_gap",)
# what a record's statistics may carry beside the tested ones (None where not known)
_SIDE = ("delay_stderr", "stderr_scale")
# the statistics a record's ``response`` may scale (their parameter's detectability figure)
RESPONSE_STATISTICS = ("gain", "time_constant", "fitted_time_constant", "delay", "sigma")
MIN_DRAWS = 5


@dataclass(frozen=True, eq=False)
class VerdictStatistics:
    """The per-channel statistics the verdicts test, of one record (each ``(outputs, inputs)``).

    NaN where a statistic does not apply (absent channels for the first five,
    present ones for ``absent_gain``; ``delay`` also where the model channel is
    not first order plus dead time).
    """

    gain: NDArray[np.float64]
    time_constant: NDArray[np.float64]
    fitted_time_constant: NDArray[np.float64]
    delay: NDArray[np.float64]
    sigma: NDArray[np.float64]
    eta: NDArray[np.float64]
    absent_gain: NDArray[np.float64]
    dc_gap: NDArray[np.float64]
    model_gain: NDArray[np.float64] | None = None  # Σ_k h0_k, the model's DC gain (a reference, not tested)
    # the delay's standard error from this record's own fit (a lower bound; NaN or None: not known)
    delay_stderr: NDArray[np.float64] | None = None
    # log of the root mean square over lags of each channel's standard errors in this record's estimate
    # (every channel; None: the estimate gave none): how much this record says, against the floor's
    stderr_scale: NDArray[np.float64] | None = None
    # per statistic, the fraction of a tolerance-sized change of its parameter this record's estimator
    # shows (in [0, 1], NaN: not known; None: not measured), which divides the detectability figures
    # (see ``floor_verdict._figures``; measured by ``scenarios.response``)
    response: Mapping[str, NDArray[np.float64]] | None = None

    def as_dict(self) -> dict[str, Any]:
        """Nested lists (NaN as None) for JSON, with ``delay_stderr``, ``stderr_scale`` and
        ``response`` when known; :meth:`from_dict` reads them back exactly (``model_gain`` is the
        model's, not the record's: not written)."""
        out: dict[str, Any] = {k: _listed(getattr(self, k)) for k in STATISTICS}
        for k in _SIDE:
            if getattr(self, k) is not None:
                out[k] = _listed(getattr(self, k))
        if self.response is not None:
            out["response"] = {k: _listed(v) for k, v in self.response.items()}
        return out

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> VerdictStatistics:
        try:
            return cls(**_read_statistics(doc))
        except (KeyError, TypeError, ValueError) as exc:
            raise DiagnoseError(f"statistics: not a VerdictStatistics document ({exc})") from None


def _read_statistics(doc: Mapping[str, Any]) -> dict[str, Any]:
    """Every statistic of ``doc`` as an array; one of :data:`_OPTIONAL` it lacks as NaN."""
    out: dict[str, Any] = {k: _array(doc[k]) for k in STATISTICS if k in doc or k not in _OPTIONAL}
    for k in _OPTIONAL:
        out.setdefault(k, np.full(out["gain"].shape, np.nan))
    for k in _SIDE:
        if doc.get(k) is not None:
            out[k] = _array(doc[k])
    if doc.get("response") is not None:
        unknown = set(doc["response"]) - set(RESPONSE_STATISTICS)
        if unknown:
            raise ValueError(f"response names {sorted(unknown)}, not statistics with a response")
        out["response"] = {k: _array(v) for k, v in doc["response"].items()}
    return out


def _listed(a: np.ndarray) -> list:
    return [[finite_or_none(v) for v in row] for row in np.asarray(a, float)]


def _array(v: Any) -> np.ndarray:
    return np.array([[np.nan if x is None else x for x in row] for row in v], dtype=float)


def verdict_statistics(
    sig: Signatures,
    h: ArrayLike,
    fitted: Mapping[str, ArrayLike] | None = None,
    h0: ArrayLike | None = None,
    stderr: ArrayLike | None = None,
) -> VerdictStatistics:
    """The statistics of one record: from its signatures ``sig``, its estimate ``h`` (for the
    response of absent channels), the FOPTD refit's changes ``fitted``
    (:func:`diagnose.foptd_changes`; its ``time_constant`` and ``delay``, and ``delay_stderr`` when
    the record's own fit gives the delay's standard error), the model's ``h0``
    (its DC gains are the scale an appeared coupling is judged against, and the reference of the
    DC-gain change in ``dc_gap``; without ``h0`` that statistic is NaN) and the estimate's standard
    errors ``stderr`` (``(lags, outputs, inputs)``; their scale per channel is ``stderr_scale``, which
    widens a floor's spreads on a record that says less than the floor's did, see
    :func:`information_factor`)."""
    ha = np.asarray(h, dtype=float)
    present = sig.present
    nan = np.full(sig.shape, np.nan)
    gap = nan if h0 is None else np.where(present, alpha_to_dc(sig.alpha, ha, h0), np.nan)
    d = nan if fitted is None else np.asarray(fitted["delay"], dtype=float)
    tc = nan if fitted is None else np.log1p(np.asarray(fitted["time_constant"], dtype=float))
    return VerdictStatistics(
        gain=np.where(present, sig.alpha, np.nan),
        time_constant=beta_shape(sig.beta, sig.alpha, sig.h0_peak),
        fitted_time_constant=np.where(present, tc, np.nan),
        delay=np.where(present, d, np.nan),
        sigma=np.where(present, sig.sigma.astype(float), np.nan),
        eta=np.where(present, sig.eta, np.nan),
        absent_gain=np.where(present, np.nan, ha.sum(axis=0)),
        dc_gap=gap,
        model_gain=None if h0 is None else np.asarray(h0, dtype=float).sum(axis=0),
        delay_stderr=None if fitted is None or "delay_stderr" not in fitted else _present(fitted, present),
        stderr_scale=None if stderr is None else _stderr_scale(stderr, sig.shape),
    )


def _stderr_scale(stderr: ArrayLike, shape: tuple[int, int]) -> NDArray[np.float64]:
    """``log sqrt(mean_k se_k^2)`` per channel (NaN where every error is 0 or not finite)."""
    se = np.asarray(stderr, dtype=float)
    if se.ndim != 3 or se.shape[1:] != shape:
        raise DiagnoseError(f"stderr: has shape {se.shape}; expected (lags, {shape[0]}, {shape[1]})")
    rms = np.sqrt(np.mean(se * se, axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.isfinite(rms) & (rms > 0), np.log(np.where(rms > 0, rms, 1.0)), np.nan)


def information_factor(stats: VerdictStatistics, null: NullSpread) -> NDArray[np.float64]:
    """Per channel, how many times the floor's spreads this record's statistics have: the ratio of the
    record's standard errors to the floor records' (geometric mean), where it exceeds 1; 1 where either
    is unknown.

    The floor measures the spread of nominal records run as the scenario runs them.  A record that
    moved an input less (an input held at a bound most of the time, after the plant changed) says less
    about that input's channels, and its statistics scatter more than the floor's: judged against the
    floor's spread they raise false alarms (s05 with a channel appearing, inputs at a bound 82 % of
    the time: its standard errors 2.4-5.4 times the floor's on the saturated input's channels, and an
    unchanged time constant flagged).  The estimate's own standard errors understate the spread (see
    the module doc) but follow how it grows with the record's information, so their ratio scales the
    spread.  It is never below 1: a record that says more than the floor's keeps the floor's spreads
    (the tail the floor measured is not to be narrowed by a linearised error)."""
    ones = np.ones(null.shape)
    if stats.stderr_scale is None or null.stderr_scale is None:
        return ones
    with np.errstate(over="ignore", invalid="ignore"):
        r = np.exp(np.asarray(stats.stderr_scale, dtype=float) - null.stderr_scale)
    return np.where(np.isfinite(r), np.maximum(r, 1.0), ones)


def _present(fitted: Mapping[str, ArrayLike], present: np.ndarray) -> NDArray[np.float64]:
    return np.where(present, np.asarray(fitted["delay_stderr"], dtype=float), np.nan)


def family_level(false_alarm: float, tests: int, draws: int) -> float:
    """The multiple q of the prediction spread that keeps the chance of any of ``tests`` two-sided
    tests firing on a nominal record at ``false_alarm`` (Bonferroni, Student's t with ``draws - 1``
    degrees of freedom)."""
    return float(student_t.ppf(family_quantile(false_alarm, tests), draws - 1))


def family_quantile(false_alarm: float, tests: int) -> float:
    """The two-sided Bonferroni quantile ``1 - false_alarm / (2 m)`` of ``m = tests`` tests."""
    if not 0 < false_alarm < 1:
        raise DiagnoseError(f"false_alarm = {false_alarm}; it must be in (0, 1)")
    return 1.0 - false_alarm / (2 * max(tests, 1))


def power_level(power: float) -> float:
    """The normal quantile z of a power: a change of ``(q + z)`` spreads is found with that chance."""
    return NormalDist().inv_cdf(power)


@dataclass(frozen=True, eq=False)
class NullSpread:
    """Per-channel mean and prediction spread of every verdict statistic over nominal records.

    Build it with :meth:`from_statistics` from one :class:`VerdictStatistics` per
    independent nominal record (at least 5; 30 or more for the family-wise
    level to hold on many channels).

    Attributes
    ----------
    mean, spread : Mapping[str, (outputs, inputs) ndarray]
        Keyed by :data:`STATISTICS`.  ``spread`` is the sample standard
        deviation times ``sqrt(1 + 1/B)``: the spread of a new record's value
        around ``mean`` (NaN where the statistic does not apply, or where a draw
        lacked it).
    draws : int
        B, the number of nominal records.
    dof : Mapping[str, (outputs, inputs) ndarray] or None
        Degrees of freedom of the t law each entry's level q is taken from:
        B - 1, or fewer where the draws have heavy tails (see :func:`_tail_dof`).
    estimator : Mapping or None
        Options every draw was estimated with beyond the method's own (JSON-able; e.g.
        hyperparameters held across the records, which ``scenarios`` puts here): a record
        tested against this floor must be estimated with them too, to be the same estimator.
    stderr_scale : (outputs, inputs) ndarray or None
        The draws' mean ``stderr_scale`` (the log scale of their estimates' standard errors; None
        where a draw lacked it): the information the spreads were measured at
        (:func:`information_factor`).
    """

    mean: Mapping[str, NDArray[np.float64]]
    spread: Mapping[str, NDArray[np.float64]]
    draws: int
    dof: Mapping[str, NDArray[np.float64]] | None = None
    estimator: Mapping[str, Any] | None = None
    stderr_scale: NDArray[np.float64] | None = None

    @classmethod
    def from_statistics(
        cls, draws: Sequence[VerdictStatistics], estimator: Mapping[str, Any] | None = None
    ) -> NullSpread:
        """Mean and spread over ``draws`` (estimated with ``estimator``, see the attribute); a
        :class:`DiagnoseError` for fewer than 5 or mixed shapes."""
        draws = list(draws)
        if len(draws) < MIN_DRAWS:
            raise DiagnoseError(
                f"null: {len(draws)} nominal records; at least {MIN_DRAWS} are needed to measure a spread"
            )
        shapes = {d.gain.shape for d in draws}
        if len(shapes) != 1:
            raise DiagnoseError(f"null: nominal records of different shapes {sorted(shapes)}")
        b = len(draws)
        mean, spread, dof = {}, {}, {}
        for k in STATISTICS:
            x = np.stack([np.asarray(getattr(d, k), float) for d in draws])
            m = x.mean(axis=0)
            s = x.std(axis=0, ddof=1) * math.sqrt(1.0 + 1.0 / b)
            nu = _tail_dof(x, b)
            for a in (m, s, nu):
                a.setflags(write=False)
            mean[k], spread[k], dof[k] = m, s, nu
        scale = None
        if all(d.stderr_scale is not None for d in draws):
            scale = np.stack([np.asarray(d.stderr_scale, float) for d in draws]).mean(axis=0)
            scale.setflags(write=False)
        return cls(
            MappingProxyType(mean), MappingProxyType(spread), b, MappingProxyType(dof), estimator, scale
        )

    def levels(self, false_alarm: float) -> dict[str, NDArray[np.float64]]:
        """Per statistic and channel, the multiple q of the spread a flag must exceed: Student's t at
        ``false_alarm / (2 m)`` with the entry's degrees of freedom (:attr:`dof`)."""
        return self.quantiles(family_quantile(false_alarm, self.tests()))

    def quantiles(self, p: float) -> dict[str, NDArray[np.float64]]:
        """Per statistic and channel, Student's t quantile ``p`` at the entry's degrees of freedom
        (:attr:`dof`; ``draws - 1`` where none; the fewer of the two time-constant statistics, see
        ``_SAME_PARAMETER``): the levels of :meth:`levels` at any quantile."""
        dof = self.dof or {k: np.full(self.shape, self.draws - 1.0) for k in STATISTICS}
        nu = {k: np.nan_to_num(dof[k], nan=self.draws - 1.0) for k in STATISTICS}
        shared = np.minimum(*(nu[k] for k in _SAME_PARAMETER))
        nu.update({k: shared for k in _SAME_PARAMETER})
        return {k: student_t.ppf(p, nu[k]) for k in STATISTICS}

    @property
    def shape(self) -> tuple[int, int]:
        return self.mean["gain"].shape

    def tests(self) -> int:
        """m: three tests per channel present in the model, one per channel absent from it."""
        present = np.isfinite(self.mean["gain"]) | np.isfinite(self.mean["eta"])
        return int(3 * present.sum() + (~present).sum())

    def to_dict(self) -> dict[str, Any]:
        """JSON form (NaN as None); :meth:`from_dict` reads it back exactly."""
        out: dict[str, Any] = {
            "draws": self.draws,
            "mean": {k: _listed(v) for k, v in self.mean.items()},
            "spread": {k: _listed(v) for k, v in self.spread.items()},
        }
        if self.dof is not None:
            out["dof"] = {k: _listed(v) for k, v in self.dof.items()}
        if self.estimator is not None:
            out["estimator"] = dict(self.estimator)
        if self.stderr_scale is not None:
            out["stderr_scale"] = _listed(self.stderr_scale)
        return out

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> NullSpread:
        try:
            mean = _read_statistics(doc["mean"])
            spread = _read_statistics(doc["spread"])
            draws = int(doc["draws"])
            dof = _read_statistics(doc["dof"]) if "dof" in doc else None
            estimator = doc.get("estimator")
            if estimator is not None and not isinstance(estimator, Mapping):
                raise TypeError(f"estimator is a {type(estimator).__name__}, not a table")
            scale = None if doc.get("stderr_scale") is None else _array(doc["stderr_scale"])
            if scale is not None and scale.shape != mean["gain"].shape:
                raise ValueError(f"stderr_scale has shape {scale.shape}, the statistics {mean['gain'].shape}")
        except (KeyError, TypeError, ValueError) as exc:
            raise DiagnoseError(f"null: not a NullSpread document ({exc})") from None
        for a in (*mean.values(), *spread.values(), *(dof or {}).values()):
            a.setflags(write=False)
        if scale is not None:
            scale.setflags(write=False)
        return cls(
            MappingProxyType(mean),
            MappingProxyType(spread),
            draws,
            None if dof is None else MappingProxyType(dof),
            None if estimator is None else dict(estimator),
            scale,
        )


def _tail_dof(x: np.ndarray, b: int) -> np.ndarray:
    """Degrees of freedom of the t law whose tails match the draws' excess kurtosis, at most B - 1.

    A statistic with heavier tails than a normal one (an estimator that now and then confuses two
    inputs of an ill-conditioned plant) would raise false alarms at a normal or t_{B-1} level.  A
    t_ν law has excess kurtosis 6 / (ν - 4), so the sample's excess kurtosis k gives
    ν = 4 + 6 / k (at least 5); normal-looking draws keep ν = B - 1.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        d = x - x.mean(axis=0)
        m2 = (d * d).mean(axis=0)
        k = np.where(m2 > 0, (d**4).mean(axis=0) / np.where(m2 > 0, m2 * m2, 1.0) - 3.0, 0.0)
        # with B = 5 the t law of B - 1 = 4 degrees of freedom already has infinite kurtosis
        heavy = k > 6.0 / (b - 5.0) if b > 5 else np.zeros(k.shape, dtype=bool)
        nu = np.where(heavy, 4.0 + 6.0 / np.where(k > 0, k, 1.0), b - 1.0)
    return np.clip(nu, 5.0, b - 1.0)


def z_scores(stats: VerdictStatistics, null: NullSpread, factor=1.0) -> dict[str, NDArray[np.float64]]:
    """``(x - μ) / (factor spread)`` of every statistic (±inf where the spread is 0 and x differs, 0 where
    equal); ``factor`` per channel, :func:`information_factor`."""
    out = {}
    for k in STATISTICS:
        d = np.asarray(getattr(stats, k), float) - null.mean[k]
        s = null.spread[k] * factor
        with np.errstate(divide="ignore", invalid="ignore"):
            out[k] = np.where(s > 0, d / np.where(s > 0, s, 1.0), np.where(d == 0, 0.0, np.sign(d) * np.inf))
    return out
