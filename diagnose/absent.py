"""Channels the model lacks (gain 0): still absent from the plant, or appeared?

A model channel with h0 ≡ 0 has no signatures (η, α, β divide by its size).
Its evidence is the identified response itself: a coupling the model lacks
shows as Markov parameters far outside their standard errors.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from statistics import NormalDist
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._validate import channel_name, finite_or_none, markov_array, real_number
from .errors import DiagnoseError

__all__ = ["AbsentChannel", "ChannelStatus", "absent_channels"]


class ChannelStatus(StrEnum):
    """What the diagnosis could say about a channel."""

    DIAGNOSED = "diagnosed"  # present in the model; verdicts by Propositions 1-4
    INCONCLUSIVE = "inconclusive"  # present, but these data cannot resolve a change worth maintenance
    ABSENT = "absent"  # gain 0 in the model, and no evidence of a response in the data
    APPEARED = "appeared"  # gain 0 in the model, but the identified response is significantly nonzero


@dataclass(frozen=True)
class AbsentChannel:
    """The test of one channel the model lacks.

    Attributes
    ----------
    channel : str
    status : ChannelStatus
        ``ABSENT`` or ``APPEARED``.
    gain, gain_stderr : float
        The identified steady-state gain Σ_k h_k and its standard error
        ``sqrt(Σ_k s_k²)`` (errors taken independent across lags: a floor).
    statistic : float
        ``Σ_k (h_k / s_k)²`` over the lags.
    critical : float
        The level ``statistic`` must exceed for ``APPEARED``.
    false_alarm : float
        The chance that a truly absent channel is called appeared, at most.
    """

    channel: str
    status: ChannelStatus
    gain: float
    gain_stderr: float
    statistic: float
    critical: float
    false_alarm: float

    @property
    def gain_verdict(self) -> str:
        """ "increased" / "decreased" (from the model's 0, by the identified gain's sign) when appeared,
        else "unchanged"."""
        if self.status != ChannelStatus.APPEARED:
            return "unchanged"
        return "increased" if self.gain > 0 else "decreased"

    def as_dict(self) -> dict[str, Any]:
        """The JSON record, with the keys of a diagnosed channel (signatures null: a channel the model
        lacks has none; the delay and time constant "unchanged": there is nothing to compare them
        with) plus the identified gain ± standard error, the statistic and its level."""
        appeared = self.status == ChannelStatus.APPEARED
        out: dict[str, Any] = dict.fromkeys(("eta", "sigma", "alpha", "beta", "I_eta", "I_alpha", "I_beta"))
        out.update(mismatch=appeared, delay="unchanged", time_constant="unchanged", gain=self.gain_verdict)
        out.update(status=self.status, detectable=dict.fromkeys(("gain", "time_constant", "delay")))
        out.update(
            identified_gain=finite_or_none(self.gain),
            identified_gain_stderr=finite_or_none(self.gain_stderr),
            statistic=finite_or_none(self.statistic),
            critical=finite_or_none(self.critical),
        )
        return out


def _chi2_1_quantile(p: float) -> float:
    """Quantile ``p`` of χ² with 1 degree of freedom: the square of a normal quantile."""
    return NormalDist().inv_cdf(0.5 + p / 2) ** 2


def absent_channels(
    h: ArrayLike, h0: ArrayLike, stderr: ArrayLike | None, *, false_alarm: float = 0.01
) -> Mapping[str, AbsentChannel]:
    """Test every channel absent from the model (h0 ≡ 0) for a response in the estimate.

    The statistic is the whole response's ``T = Σ_k (h_k / s_k)²`` over the N
    lags, called ``APPEARED`` when ``T > N q``, q the ``1 - false_alarm``
    quantile of χ² with one degree of freedom.

    Parameters
    ----------
    h : (lags, outputs, inputs) array_like
        Estimated Markov parameters.
    h0 : (lags, outputs, inputs) array_like
        The control model's; channels with h0 ≡ 0 are tested.
    stderr : (lags, outputs, inputs) array_like or None
        Standard errors of ``h``.  None (an estimator that yields none): every
        absent channel is reported ``ABSENT`` with NaN statistic (no test possible).
    false_alarm : float
        In (0, 1): the per-channel chance of calling a truly absent channel appeared.

    Returns
    -------
    Mapping[str, AbsentChannel]
        Keyed by channel name, row-major; empty when the model lacks no channel.

    Raises
    ------
    DiagnoseError
        Shapes differ, or an entry is not finite or a standard error negative.

    Notes
    -----
    Regularised and closed-loop estimates have errors strongly correlated
    across lags, so T is not χ² with N degrees of freedom.  With fully
    correlated errors it is N times one χ²₁ variable, and the level N q holds
    the false-alarm rate exactly; with less correlated errors T concentrates
    around N and the rate is far smaller.  The test pays for this in power
    against weak couplings; a coupling worth a model change (a per-sample
    response above the noise) passes it by orders of magnitude.
    """
    fa = real_number("false_alarm", false_alarm, low=0.0, high=1.0, low_open=True, high_open=True)
    h0a = markov_array("h0", h0)
    ha = markov_array("h", h, h0a.shape)
    se = None
    if stderr is not None:
        se = markov_array("stderr", stderr, h0a.shape)
        if np.any(se < 0):
            raise DiagnoseError("stderr: standard errors must be >= 0")
    n_lags = h0a.shape[0]
    critical = n_lags * _chi2_1_quantile(1.0 - fa)
    out: dict[str, AbsentChannel] = {}
    for i, j in np.argwhere(np.abs(h0a).max(axis=0) == 0):
        g = float(ha[:, i, j].sum())
        if se is None:
            stat, g_se = math.nan, math.nan
        else:
            s = se[:, i, j]
            with np.errstate(divide="ignore", invalid="ignore"):
                z2 = np.where(s > 0, (ha[:, i, j] / s) ** 2, np.where(ha[:, i, j] == 0, 0.0, np.inf))
            stat, g_se = float(z2.sum()), float(np.sqrt((s**2).sum()))
        status = ChannelStatus.APPEARED if stat > critical else ChannelStatus.ABSENT
        name = channel_name(i, j)
        out[name] = AbsentChannel(name, status, g, g_se, stat, critical, fa)
    return MappingProxyType(out)
