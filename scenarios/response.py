"""How far a tolerance-sized change would move a record's verdict statistics, given its estimator.

The noise floor measures how much each statistic scatters on nominal records; a change is called
detectable when it would move the statistic by more than that scatter times the family-wise and
power quantiles.  That takes for granted that the statistic moves one for one with the change.  A
regularised estimate does not: where its prior dominates a channel (a weak channel, held
hyperparameters) it scatters little from record to record *and* moves little when the channel
changes.  Measured on the 10x10 scaling plant (channels of gain 0.1 under noise 0.03, the kernel
estimator at held hyperparameters): time constants +60 % and delays +2 samples on four such channels
were called "unchanged" in 5 of 12 channel-runs, with detectability figures of 0.11-0.38 of what
they missed.

So for the record judged, each channel's response is measured: the estimator's expected estimate of
the unchanged plant and its expected change when the channel alone changes by its tolerance, in
either direction (:func:`identify.kernel`'s ``probes``: on this record's regressors and
hyperparameters), and every statistic of both; the statistic's change against the change of a
perfect estimate (the model, and the model plus the probe) is its *response*, in [0, 1], the
smaller of the two directions.  :func:`diagnose.floor_diagnosis` divides the detectability figures by it:
a change the estimate shows at a tenth of its size needs ten times the change to be detected.
Estimators that return no response (every estimator but the kernel's per-output route) are taken
to respond fully, as before.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mpm_testbed import sim

from .tolerance import ParameterChange

__all__ = ["PARAMETER_STATISTICS", "probe_changes", "statistic_response"]

# the statistics of each parameter whose response scales that parameter's detectability figure
PARAMETER_STATISTICS = {
    "gain": ("gain",),
    "time_constant": ("time_constant", "fitted_time_constant"),
    "delay": ("delay", "sigma"),
}


def probe_changes(
    model, lags: int, tolerance: ParameterChange
) -> tuple[np.ndarray, list[str], list[dict]] | None:
    """The model's Markov parameters, then their changes at every channel's tolerance, up and down:
    ``((7, lags, outputs, inputs), names, exact)`` (names ``"model"``, then the parameter of each
    change; ``exact`` per probe the refit statistics' changes a perfect estimate makes, in closed
    form: ``log(1 ± t)`` of the time constant, ``± d`` samples of delay); None for a model other
    than FOPTD (its channel kinds change other parameters).  A delay shorter than its tolerance has
    no downward probe (zero there)."""
    if not isinstance(model, sim.FOPTDModel):
        return None
    h0 = model.markov(lags)
    ts = model.sample_time
    d = np.rint(np.asarray(model.delay, dtype=float) / ts).astype(int)
    down = np.where(d >= tolerance.delay, -tolerance.delay, 0)
    changed = [
        model.perturbed(gain=tolerance.gain),
        model.perturbed(gain=-tolerance.gain),
        model.perturbed(time_constant=tolerance.time_constant),
        model.perturbed(time_constant=-tolerance.time_constant),
        model.perturbed(delay_samples=tolerance.delay),
        model.perturbed(delay_samples=down),
    ]
    probes = np.stack([h0] + [m.markov(lags) - h0 for m in changed])
    t, shape = tolerance.time_constant, d.shape
    exact = [
        {},
        {},
        {},
        {"fitted_time_constant": np.full(shape, np.log1p(t))},
        {"fitted_time_constant": np.full(shape, np.log1p(-t))},
        {"delay": np.full(shape, float(tolerance.delay))},
        {"delay": down.astype(float)},
    ]
    return probes, ["model", "gain", "gain", "time_constant", "time_constant", "delay", "delay"], exact


def statistic_response(
    statistics: Callable[[np.ndarray, bool], object],
    probes: np.ndarray,
    shown: np.ndarray,
    parameters: list[str],
    exact: list[dict] | None = None,
) -> dict[str, np.ndarray]:
    """Per statistic of :data:`PARAMETER_STATISTICS`, ``(outputs, inputs)`` responses in [0, 1].

    ``statistics(h, refit)`` gives an estimate's :class:`diagnose.VerdictStatistics` (``refit``: with
    the FOPTD refit's statistics, which only the time-constant and delay probes need); ``probes`` and
    ``parameters`` are :func:`probe_changes`'s, ``shown`` the estimator's expected response to each
    (``info["probe_response"]``), all ``(probes, lags, outputs, inputs)``.  The base is the expected
    nominal estimate (``shown[0]``, the response to the model itself: what the record's estimator
    makes of the unchanged plant); per direction, the response is the statistic's change from there
    to the base plus the shown change, over the change a perfect estimate makes (from the model to
    the model plus the probe).  A direction whose perfect change is zero or not finite says nothing
    (skipped); one whose shown change is not finite where the perfect one is responds 0.  NaN where
    no direction says anything (the figure then stays as it was).  ``exact`` (per probe, statistics
    whose perfect change is known in closed form, :func:`probe_changes`) spares their refits: the
    perfect estimate is then evaluated without the FOPTD refit.
    """
    exact = exact or [{} for _ in parameters]
    refits = any(p not in ("model", "gain") and not exact[k] for k, p in enumerate(parameters))
    model, base = statistics(probes[0], refits), statistics(shown[0], True)
    worst: dict[str, np.ndarray] = {}
    for k, p in enumerate(parameters):
        if p == "model":
            continue
        refit = p != "gain"
        ideal = statistics(probes[0] + probes[k], refit and not exact[k])
        seen = statistics(shown[0] + shown[k], refit)
        for name in PARAMETER_STATISTICS[p]:
            if name in exact[k]:
                d_ideal = np.asarray(exact[k][name], dtype=float)
            else:
                d_ideal = getattr(ideal, name) - getattr(model, name)
            d_seen = getattr(seen, name) - getattr(base, name)
            with np.errstate(divide="ignore", invalid="ignore"):
                r = np.where(np.isfinite(d_seen), d_seen / d_ideal, 0.0)
            r = np.where(np.isfinite(d_ideal) & (np.abs(d_ideal) > 0), np.clip(r, 0.0, 1.0), np.nan)
            worst[name] = r if name not in worst else np.fmin(worst[name], r)
    return worst
