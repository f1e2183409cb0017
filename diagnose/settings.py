"""Settings of the diagnosis: the noise-floor thresholds and the first-lag rule.

Both are frozen dataclasses validated on construction; ``from_dict`` takes the
tables a TOML scenario file passes through and rejects unknown keys.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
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
        ``Signatures.beta_shape`` are compared.  Subtracting a baseline removes the estimator's
        shared bias but adds the baseline's own noise; with independent nominal
        and monitored records (Monte Carlo, or a real engineer's older window) and
        a nearly unbiased estimator that doubles the variance for nothing.
        Measured with the default kernel estimator on Table 3 (185 runs): nominal
        β / max|h0| bias -0.002 ... +0.003 against a spread of 0.004-0.007, and
        the standard deviation of p21's β 0.0049 raw, 0.0065 relative.  Turn it
        on for a biased estimator (the paper's subspace method).
    attribution : bool
        A channel is mismatched only when η is significant **and** a gain or
        time-constant verdict is beyond its tolerance, or the delay changed
        (default True).  An FOPTD channel cannot change beyond tolerance without
        one of them; a large η that none of them explains is estimation error
        (Table 3, p21 with a 5 % time-constant change: 4 of 185 runs had
        η > 0.10 from a noisy tail, none with α or β beyond tolerance).  False:
        η alone decides, Proposition 1 as stated.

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

    @classmethod
    def from_dict(cls, mapping: Mapping[str, Any]) -> Thresholds:
        """Build from a mapping such as ``{"eta": 0.2}``; unknown keys raise :class:`DiagnoseError`."""
        return _from_dict(cls, mapping)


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
    Measured on the Wood-Berry channels (N = 80, exact Markov parameters plus
    Gaussian error of standard deviation r x peak, 2000 draws each; the paper's
    and the kernel estimator's errors are at r = 0.02-0.04): the true onset is
    found in 100 % of draws for white error up to r = 0.10, >= 99 % at 0.15,
    93-98 % at 0.20 and 80-93 % at 0.25 (the long-delay channel p21 worst);
    for a smooth estimate (response and error blurred by a 1-lag Gaussian)
    >= 99.75 % at r = 0.05.  Near the limit errors go both ways; with known
    standard errors (the 3 s.e. term) they go mostly late.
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
