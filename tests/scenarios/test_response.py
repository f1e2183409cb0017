"""The estimator's response: a change a regularised estimate cannot show is not called "unchanged".

A 3x3 plant with two weak channels (p13, p31: gain 0.08 under noise 0.03) on the kernel's
per-output route at held hyperparameters.  Before the response, the floor (12 nominal records)
called p13's time constant +60 % "unchanged" with a detectability figure of 0.23, and p31's delay
+2 samples "unchanged" with a figure of 0.03 samples, in every run: the held prior hardly lets those
estimates move, on nominal records or on changed ones.  Oracles: the changes put into the plant;
the strong channels' changes in the same record, which must still be found.
"""

from __future__ import annotations

import numpy as np
import pytest

from mpm_testbed.scenarios.response import statistic_response
from mpm_testbed.scenarios.run import run_scenario
from mpm_testbed.scenarios.schema import scenario_from_dict

WEAK = 0.08
CHANGES = {
    "p13": {"time_constant": 0.6},  # weak
    "p31": {"delay_samples": 2},  # weak
    "p11": {"time_constant": 0.6},
    "p22": {"delay_samples": 2},
}


def _doc(mismatch) -> dict:
    return {
        "name": "weak_3x3",
        "seed": 1,
        "samples": 1500,
        "model": {
            "sample_time": 1.0,
            "inputs": ["u1", "u2", "u3"],
            "outputs": ["y1", "y2", "y3"],
            "gain": [[1.5, 0.3, WEAK], [0.2, -1.2, 0.3], [WEAK, 0.25, 1.8]],
            "time_constant": [[10, 15, 20], [12, 8, 14], [18, 11, 9]],
            "delay": [[2, 3, 1], [4, 1, 2], [0, 3, 2]],
        },
        "noise": {"std": 0.03},
        "setpoints": {"kind": "random_steps", "amplitude": 1.0, "dwell": [30, 90]},
        "mpc": {"move_weight": 0.05, "u_min": -5.0, "u_max": 5.0, "du_max": 1.0},
        "identification": {"method": "kernel", "lags": 50, "options": {"route": "per_output"}},
        "diagnosis": {"baseline": "nominal", "null_runs": 12},
        "mismatch": mismatch,
    }


@pytest.fixture(scope="module")
def runs():
    sc = scenario_from_dict(_doc(CHANGES))
    null = run_scenario(scenario_from_dict(_doc({}))).diagnosis.null
    return sc, [run_scenario(sc, seed=100 + s, null=null) for s in range(2)]


def test_weak_channels_changes_are_not_called_unchanged(runs):
    _, results = runs
    for res in results:
        ch = res.diagnosis.channels
        assert ch["p13"].time_constant != "unchanged"
        assert ch["p31"].delay != "unchanged"
        assert not ch["p13"].mismatch and not ch["p31"].mismatch  # nor flagged as something else


def test_strong_channels_changes_in_the_same_record_are_still_found(runs):
    _, results = runs
    for res in results:
        ch = res.diagnosis.channels
        assert ch["p11"].time_constant == "changed"
        assert ch["p22"].delay == "increased"
        flagged = {n for n, v in ch.items() if v.mismatch}
        assert flagged == {"p11", "p22"}


def test_the_record_carries_each_statistics_response(runs):
    sc, results = runs
    resp = results[0].statistics.response
    assert resp is not None
    i, j = sc.model.channel_index("p13")
    assert resp["fitted_time_constant"][i, j] < 0.5  # the weak channel shows little of its change
    assert resp["gain"][0, 0] > 0.9 and resp["delay"][1, 1] > 0.9  # strong channels show it all


def test_statistic_response_is_the_shown_fraction_of_a_perfect_estimates_change():
    """With a linear statistic (the sum of the estimate), showing half of every probe is 0.5, all of
    it 1, more than all of it still 1, and nothing 0; a probe a perfect estimate does not see is NaN."""

    class Stat:
        def __init__(self, h, refit):
            self.gain = h.sum(axis=0)

    probes = np.zeros((3, 5, 1, 2))
    probes[0] = 1.0  # the model
    probes[1, :, 0, 0] = 0.2  # channel p11 up
    probes[2, :, 0, 0] = -0.2  # and down; p12 has no probe
    for scale, want in [(0.5, 0.5), (1.0, 1.0), (1.5, 1.0), (0.0, 0.0)]:
        shown = probes.copy()
        shown[1:] *= scale
        out = statistic_response(Stat, probes, shown, ["model", "gain", "gain"])
        assert out["gain"][0, 0] == pytest.approx(want)
        assert np.isnan(out["gain"][0, 1])


def test_probe_changes_closed_forms_are_what_the_refit_of_the_changed_model_gives():
    """The perfect estimate's refit changes, given in closed form to spare their refits, against the
    refit itself on the model plus each probe; a delay shorter than its tolerance has no downward probe."""
    from mpm_testbed.scenarios.record import record_statistics
    from mpm_testbed.scenarios.response import probe_changes

    sc = scenario_from_dict(_doc({}))
    probes, names, exact = probe_changes(sc.model, sc.lags, sc.tolerance)
    assert names[0] == "model" and probes.shape == (7, sc.lags, 3, 3)
    base = record_statistics(sc.model, probes[0], probes[0], None)[1]
    for k in range(1, 7):
        st = record_statistics(sc.model, probes[0] + probes[k], probes[0], None)[1]
        for name, change in exact[k].items():
            np.testing.assert_allclose(getattr(st, name) - getattr(base, name), change, atol=1e-9)
    zero_delay = np.asarray(sc.model.delay) == 0  # p31 has no delay to shorten
    assert zero_delay[2, 0] and not np.any(probes[6][:, 2, 0]) and exact[6]["delay"][2, 0] == 0
