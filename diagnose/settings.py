"""Settings of the diagnosis: the noise-floor thresholds and the first-lag rule.

Both are frozen dataclasses validated on construction; ``from_dict`` takes the
tables a TOML scenario file passes through and rejects unknown keys.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from ._validate import real_number
from .errors import DiagnoseError

__all__ = ["Thresholds", "LagRule"]

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

_S = TypeVar("_S", bound="DataclassInstance")


def _from_dict(cls: type[_S], mapping: Mapping[str, Any]) -> _S:
    if not isinstance(mapping, Mapping):
        raise DiagnoseError(f"{cls.__name__}: expected a table of settings, got {mapping!r}")
    allowed = [f.name for f in fields(cls) if f.init]
    for key in mapping:
        if key not in allowed:
            raise DiagnoseError(f"{cls.__name__}: unknown key {key!r}; allowed keys: {', '.join(allowed)}")
    return cls(**mapping)


@dataclass(frozen=True)
class Thresholds:
    """Noise-floor thresholds on the significance levels I (Section 4.3, Eq. 19).

    A signature x is beyond the nominal noise floor when
    ``I^x = (|x| - |x0|) / (|x| + |x0|)`` exceeds its threshold, x0 being the same
    signature computed on a nominal (no-mismatch) baseline.  ``I > t`` means
    ``|x| > |x0| (1 + t) / (1 - t)``; the default 0.15 asks for |x| > 1.35 |x0|.

    Parameters
    ----------
    eta, alpha, beta : float
        Thresholds on ``I^η``, ``I^α``, ``I^β``, each in [0, 1).
    relative_to_baseline : bool
        Compare the gain and β changes *relative to the baseline* with the
        tolerances (see :func:`diagnose.diagnose`); default False: the raw α and
        β / ((1 + α) max|h0|) are compared.  Subtracting a baseline removes the estimator's
        shared bias but adds the baseline's own noise; with independent nominal
        and monitored records (Monte Carlo, or a real engineer's older window) and
        a nearly unbiased estimator that doubles the variance for nothing (the
        default kernel estimator's nominal bias is well inside its spread).  Turn
        it on for a biased estimator (the paper's subspace method).
    attribution : bool
        A channel is mismatched only when η is significant **and** a gain or
        time-constant verdict is beyond its tolerance, or the delay changed
        (default True).  An FOPTD channel cannot change beyond tolerance without
        one of them; a large η that none of them explains is estimation error
        (e.g. a noisy tail of a long-delay channel).  False: η alone decides,
        Proposition 1 as stated.
    false_alarm : float
        In (0, 0.5]: with a measured noise floor (:class:`diagnose.NullSpread`),
        the chance that a nominal record raises *any* flag on *any* channel (a
        family-wise level, default 0.01).  The thresholds on I above apply only
        without one.
    power : float
        In [0.5, 1): the chance of finding a change of the size a channel's
        detectability figure states (default 0.95).
    critical_values : Mapping[str, float or Mapping[str, float]], optional
        With a measured noise floor only: per channel (``"p12"``), the multiple q of
        the nominal spread a flag must exceed, replacing the family-wise level of
        ``false_alarm`` for that channel - one number for all its tests, or a table
        keyed by statistic (:data:`diagnose.null.STATISTICS`; the statistics not
        given keep the family-wise level).  Channels not named keep it too.  Each
        value is a finite number >= 0 (``mpm thresholds`` calibrates them on nominal
        runs).  Stored as ``{channel: {statistic: q}}``, read-only.

    Notes
    -----
    The default 0.15 separates the paper's own levels: against Table 1 the
    unchanged or within-tolerance channels of Tables 2-8 reach at most
    ``I^η = 0.077`` (Table 7, p11), the mismatched ones at least 0.197
    (Table 4, p12, quoted as "changed obviously by 20 %").
    """

    eta: float = 0.15
    alpha: float = 0.15
    beta: float = 0.15
    relative_to_baseline: bool = False
    attribution: bool = True
    false_alarm: float = 0.01
    power: float = 0.95
    critical_values: Mapping[str, Any] | None = None  # {channel: q or {statistic: q}}; stored spread out

    def __post_init__(self) -> None:
        for name in ("relative_to_baseline", "attribution"):
            v = getattr(self, name)
            if not isinstance(v, (bool, np.bool_)):
                raise DiagnoseError(f"thresholds.{name} = {v!r}; give true or false")
            object.__setattr__(self, name, bool(v))
        for f in fields(self)[:3]:
            v = real_number(
                f"thresholds.{f.name}",
                getattr(self, f.name),
                low=0.0,
                high=1.0,
                low_open=False,
                high_open=True,
            )
            object.__setattr__(self, f.name, v)
        fa = real_number(
            "thresholds.false_alarm", self.false_alarm, low=0.0, high=0.5, low_open=True, high_open=False
        )
        pw = real_number("thresholds.power", self.power, low=0.5, high=1.0, low_open=False, high_open=True)
        object.__setattr__(self, "false_alarm", fa)
        object.__setattr__(self, "power", pw)
        if self.critical_values is not None:
            object.__setattr__(self, "critical_values", _critical_values(self.critical_values))

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> Thresholds:
        """Build from a mapping such as ``{"eta": 0.2}``; unknown keys raise :class:`DiagnoseError`."""
        return _from_dict(cls, mapping)

    def as_dict(self) -> dict[str, Any]:
        """Plain values :meth:`from_dict` reads back (``critical_values`` only when given)."""
        out: dict[str, Any] = {
            f.name: getattr(self, f.name) for f in fields(self) if f.name != "critical_values"
        }
        if self.critical_values is not None:
            out["critical_values"] = {c: dict(v) for c, v in self.critical_values.items()}
        return out


_CHANNEL = re.compile(r"p([1-9])([1-9])|p([1-9][0-9]*)_([1-9][0-9]*)")


def _critical_value(name: str, v: Any) -> float:
    ok = not isinstance(v, bool) and isinstance(v, (int, float, np.integer, np.floating))
    if not ok or not np.isfinite(v) or v < 0:
        raise DiagnoseError(f"{name} = {v!r}; give a finite number >= 0 (a multiple of the nominal spread)")
    return float(v)


def _critical_values(table: Any) -> Mapping[str, Mapping[str, float]]:
    """``{channel: q or {statistic: q}}`` checked and spread out to ``{channel: {statistic: q}}``."""
    from .null import STATISTICS  # null imports the signatures, which import this module

    where = "thresholds.critical_values"
    if not isinstance(table, Mapping):
        raise DiagnoseError(f"{where}: expected a table {{channel = q}}, got {table!r:.60}")
    out: dict[str, Mapping[str, float]] = {}
    for ch, v in table.items():
        m = _CHANNEL.fullmatch(ch) if isinstance(ch, str) else None
        if m is None or (m.group(3) and int(m.group(3)) < 10 and int(m.group(4)) < 10):
            raise DiagnoseError(f"{where}: {ch!r} is not a channel name (p12, or p10_3 beyond 9)")
        if isinstance(v, Mapping):
            bad = [k for k in v if k not in STATISTICS]
            if bad:
                raise DiagnoseError(
                    f"{where}.{ch}: unknown statistic {bad[0]!r}; allowed: {', '.join(STATISTICS)}"
                )
            per = {k: _critical_value(f"{where}.{ch}.{k}", x) for k, x in v.items()}
        else:
            q = _critical_value(f"{where}.{ch}", v)
            per = dict.fromkeys(STATISTICS, q)
        out[ch] = MappingProxyType(per)
    return MappingProxyType(out)


@dataclass(frozen=True)
class LagRule:
    """The robust rule for the first nonzero lag λ of a noisy Markov estimate (Section 4.2).

    λ is the first lag k (1-based) with

    ``|h_k| >= max(peak_fraction * max_k |h_k|, noise_multiple * s_k)``

    where ``s_k`` is the estimate's standard error at lag k (the second term is
    dropped when no noise level is known).

    Parameters
    ----------
    peak_fraction : float
        In (0, 1].  Default 0.5: a FOPTD response jumps from 0 to its peak at λ
        (its first nonzero coefficient *is* its peak), so half the peak sits
        midway between both sides of the edge.  A white error must reach half the
        peak to move λ, and a smoothed (kernel-regularised) estimate, which blurs
        the jump symmetrically, crosses half its height at the true edge.
    noise_multiple : float
        >= 0.  Default 3: a coefficient must also be 3 standard errors from zero,
        so a channel buried in noise does not get an onset from its largest
        noise spike.

    Notes
    -----
    Half the peak tolerates white errors of the coefficients several times
    larger than the ones the identification methods leave (a few per cent of
    the peak): an error must reach half the peak on the wrong side of the edge
    to move λ.  Near that limit the errors go both ways; with known standard
    errors (the 3 s.e. term) they go mostly late (λ too large).
    """

    peak_fraction: float = 0.5
    noise_multiple: float = 3.0

    def __post_init__(self) -> None:
        pf = real_number(
            "lag_rule.peak_fraction", self.peak_fraction, low=0.0, high=1.0, low_open=True, high_open=False
        )
        nm = real_number(
            "lag_rule.noise_multiple", self.noise_multiple, low=0.0, high=1e6, low_open=False, high_open=False
        )
        object.__setattr__(self, "peak_fraction", pf)
        object.__setattr__(self, "noise_multiple", nm)

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> LagRule:
        """Build from a mapping such as ``{"peak_fraction": 0.4}``; unknown keys raise."""
        return _from_dict(cls, mapping)
