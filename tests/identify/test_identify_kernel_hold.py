"""Option ``hold`` of the kernel estimator: another record's hyperparameters, no search.

Oracles: the tuned estimate of the same record (held at its own hyperparameters the
posterior is the same one); the held estimate's own ``info["hold"]`` (what it was given);
the dense posterior mean ``(Φ'Φ + K(γ)^{-1})^{-1} Φ'y`` of one output built with numpy.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from plants import PI, three_by_three

from mpm_testbed import identify, sim

LAGS = 16


def _loop(plant, seed: int):
    """A 1200-sample loop of ``plant`` under PI (setpoint steps, white noise 0.05)."""
    rng = np.random.default_rng(seed)
    r = sim.random_steps(1200, [1.0] * 3, (10, 40), rng)
    res = sim.closed_loop(plant, PI((0.4, 0.4, 0.3), (4.0, 3.0, 5.0)), r, noise_std=0.05, rng=rng)
    return res.r, res.u, res.y


def _record(seed: int):
    return _loop(three_by_three(), seed)


def _kernel(rec, **kw):
    return identify.kernel(*rec, lags=LAGS, route="per_output", **kw)


@pytest.fixture(scope="module")
def tuned():
    rec = _record(4)
    return rec, _kernel(rec)


def test_held_at_its_own_hyperparameters_is_the_tuned_estimate(tuned):
    rec, est = tuned
    hold = json.loads(json.dumps(est.info["hold"]))  # as a floor file carries it
    held = _kernel(rec, hold=hold)
    assert held.settings["held"] is True
    assert held.info["hyperparameters"]["iterations"] == 0
    np.testing.assert_allclose(held.h, est.h, rtol=1e-10, atol=1e-12)
    # σ² is profiled on the record: at the tuned ratios it is the tuned σ², so the errors agree too
    np.testing.assert_allclose(held.stderr, est.stderr, rtol=1e-8)
    np.testing.assert_allclose(held.info["hyperparameters"]["sigma2"], est.info["hyperparameters"]["sigma2"])


def test_held_on_another_record_keeps_the_hyperparameters_and_fits_that_record(tuned):
    _, est = tuned
    other = _record(5)
    own = _kernel(other)
    held = _kernel(other, hold=est.info["hold"])
    for key in ("gamma", "shape", "skip"):
        np.testing.assert_allclose(held.info["hold"][key], est.info["hold"][key], rtol=1e-12)
    # a record of the same plant moves no held channel's start past the margin: nothing is tuned
    assert held.info["hyperparameters"]["iterations"] == 0
    # a different record: the held estimate is neither the first record's nor that record's own
    assert np.abs(held.h - est.h).max() > 1e-3
    assert np.abs(held.h - own.h).max() > 1e-6
    # ... but an estimate of this plant as good as the tuned one (relative error of h)
    h0 = three_by_three().markov(LAGS)
    err = [np.linalg.norm(e.h - h0) / np.linalg.norm(h0) for e in (held, own)]
    assert err[0] < 2.0 * err[1] + 0.02


def test_a_held_prior_start_moves_earlier_when_the_dead_time_shortens():
    """Held at a record whose p11 has 5 samples of dead time, a record where it has 1: the held
    channel's prior start is searched again, so the early response is estimated, not cut off."""
    slow = _kernel(_loop(three_by_three(5.0), 4))
    start = slow.info["hold"]["skip"][0][0]
    assert start >= 4
    plant = three_by_three(1.0)
    held = _kernel(_loop(plant, 5), hold=slow.info["hold"])
    assert held.info["hold"]["skip"][0][0] <= 2
    assert held.info["hyperparameters"]["iterations"] > 0  # the moved channel was tuned on the record
    h0 = plant.markov(LAGS)[:, 0, 0]
    assert np.linalg.norm(held.h[:, 0, 0] - h0) < 0.1 * np.linalg.norm(h0)
    # the lags before the held start carry the response (a prior cut there would leave them 0)
    assert np.all(np.abs(held.h[2:start, 0, 0] - h0[2:start]) < 0.3 * np.abs(h0[2:start]) + 0.01)


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda h: {**h, "gamma": np.asarray(h["gamma"])[:2].tolist()}, "another plant"),
        (lambda h: {**h, "kernel": "TC"}, "kernel 'tc'"),
        (lambda h: {**h, "fir_lags": 7}, "7 FIR lags"),
        (lambda h: {**h, "skip": (np.asarray(h["skip"]) + 0.5).tolist()}, "whole numbers"),
        (lambda h: {**h, "gamma": np.full((3, 3), np.nan).tolist()}, "finite"),
        (lambda h: {"gamma": h["gamma"]}, "not the info"),
        (lambda h: {**h, "free": np.zeros((3, 3)).tolist()}, "true or false"),
    ],
)
def test_a_hold_that_does_not_fit_is_refused_by_name(tuned, change, match):
    rec, est = tuned
    with pytest.raises(identify.IdentifyError, match=match) as err:
        _kernel(rec, hold=change(est.info["hold"]))
    assert "kernel: hold" in str(err.value)


def test_the_coupled_route_holds_nothing(tuned):
    rec, est = tuned
    coupled = identify.kernel(*rec, lags=LAGS, route="coupled")
    assert "hold" not in coupled.info
    with pytest.raises(identify.IdentifyError, match="per-output route"):
        identify.kernel(*rec, lags=LAGS, route="coupled", hold=est.info["hold"])


def test_holds_names_the_estimates_that_return_a_hold():
    # 10 x 10 at 80 lags is past COUPLED_MAX (the automatic route is per output); 2 x 2 is not
    assert identify.holds("kernel", 10, 10, 80)
    assert not identify.holds("kernel", 2, 2, 80)
    assert identify.holds("kernel", 2, 2, 80, route="per_output")
    assert not identify.holds("kernel", 10, 10, 80, structure="varx")
    assert not identify.holds("foptd", 10, 10, 80)
    assert not identify.holds("subspace", 10, 10, 80)


def test_a_free_channel_is_tuned_on_the_record_and_the_others_stay_held(tuned):
    _, est = tuned
    other = _record(5)
    hold = {**est.info["hold"], "free": [[False, True, False], [False] * 3, [False] * 3]}
    part = _kernel(other, hold=hold)
    full = _kernel(other, hold=est.info["hold"])
    gam, held = np.asarray(part.info["hold"]["gamma"]), np.asarray(est.info["hold"]["gamma"])
    mask = ~np.asarray(hold["free"])
    np.testing.assert_allclose(gam[mask], held[mask], rtol=1e-12)
    assert abs(gam[0, 1] - held[0, 1]) > 1e-3
    assert part.info["hold"]["free"] == hold["free"]
    # the channel's own search can only raise the likelihood the held values give output 1
    assert part.info["hyperparameters"]["iterations"] > 0
    assert part.info["hyperparameters"]["objective"] <= full.info["hyperparameters"]["objective"] + 1e-9
    # the outputs without a free channel are the fully held estimate's
    np.testing.assert_allclose(part.h[:, 1:, :], full.h[:, 1:, :], rtol=1e-10, atol=1e-12)


def test_the_hold_carries_the_prewhitening_order_and_a_held_estimate_uses_it(tuned):
    rec, est = tuned
    hold = dict(est.info["hold"])
    assert hold["order"] == est.settings["prewhitening_order"]
    hold["order"] = est.settings["prewhitening_order"] + 3  # another than this record's BIC choice
    held = _kernel(_record(5), hold=hold)
    assert held.settings["prewhitening_order"] == hold["order"]
    assert held.info["hold"]["order"] == hold["order"]
    # a hold written before the order was held searches it, as then
    del hold["order"]
    assert (
        _kernel(_record(5), hold=hold).settings["prewhitening_order"]
        == _kernel(_record(5)).settings["prewhitening_order"]
    )
    for bad in (0, 2.5, True):
        with pytest.raises(identify.IdentifyError, match="order must be a whole number"):
            _kernel(rec, hold={**est.info["hold"], "order": bad})
