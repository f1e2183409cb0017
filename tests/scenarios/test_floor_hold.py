"""Held hyperparameters: the noise floor's records and the records it judges are one estimator.

Where the estimator holds them (the kernel's per-output route), the floor is measured at the
hyperparameters tuned on its first nominal record, the channels the control model lacks left
free, and a run's monitored and baseline records are estimated at the same ones - whether the
floor was measured here, on workers, read from the cache or handed over by a study.

Oracles: the floor recomputed record by record with and without the hold (the floor must equal
the former, not the latter); the estimates' own ``info["hold"]`` and ``settings["held"]``; the
same floor computed in this process, on two workers and read back from its cache file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mpm_testbed import diagnose
from mpm_testbed.diagnose.null import STATISTICS
from mpm_testbed.scenarios.floor import floor_hold, holds, null_draw, null_seed, null_spread
from mpm_testbed.scenarios.floor_cache import FloorCache
from mpm_testbed.scenarios.montecarlo.executors import open_executor
from mpm_testbed.scenarios.montecarlo.study import load_variant, study_null
from mpm_testbed.scenarios.run import run_scenario

DATA = Path(__file__).parents[1] / "data"
# Wood-Berry's table 8 at 600 samples and 30 lags, kernel on the per-output route, y2 <- u1 absent
# from the control model (and the plant), 6 floor records
HELD = """
extends = "{base}"
name = "held"
[model]
gain = [[12.8, -18.9], [0.0, -19.4]]
[identification]
method = "kernel"
options = {{ route = "per_output" }}
[diagnosis]
null_runs = 6
"""


@pytest.fixture(scope="module")
def scenario_path(tmp_path_factory) -> str:
    f = tmp_path_factory.mktemp("held") / "held.toml"
    f.write_text(HELD.format(base=(DATA / "mc_small.toml").resolve()))
    return str(f)


@pytest.fixture(scope="module")
def scn(scenario_path):
    return load_variant(scenario_path)


@pytest.fixture(scope="module")
def floor(scn):
    return null_spread(scn)


def test_the_floor_is_measured_at_the_hyperparameters_of_its_first_record(scn, floor):
    assert holds(scn, "kernel") and not holds(scn, "varx")
    hold = floor_hold(scn, scn.seed, "kernel")
    assert floor.estimator == {"hold": hold}
    # the channel the control model lacks is tuned on every record; the others are held
    assert hold["free"] == [[False, False], [True, False]]
    draws = [null_draw(scn, null_seed(scn.seed, k), "kernel", hold) for k in range(scn.null_runs)]
    again = diagnose.NullSpread.from_statistics(draws)
    for k in STATISTICS:
        np.testing.assert_array_equal(floor.mean[k], again.mean[k])
    tuned = diagnose.NullSpread.from_statistics(
        [null_draw(scn, null_seed(scn.seed, k), "kernel") for k in range(scn.null_runs)]
    )
    assert not np.allclose(np.nan_to_num(floor.spread["gain"]), np.nan_to_num(tuned.spread["gain"]))


def test_a_run_estimates_its_records_at_the_floor_hold(scn, floor):
    res = run_scenario(scn)
    hold = floor.estimator["hold"]
    for est in (res.estimate, res.baseline_estimate):
        assert est.settings["held"] is True
        got = np.asarray(est.info["hold"]["gamma"])
        held = ~np.asarray(hold["free"])
        np.testing.assert_allclose(got[held], np.asarray(hold["gamma"])[held], rtol=1e-12)
        assert est.info["hold"]["free"] == hold["free"]
    assert res.noise_floor()["held_hyperparameters"] == {"free": hold["free"]}
    assert "hyperparameters held from its first record (1 free channels" in res.noise_floor_description()
    # the free channel was tuned on the monitored record itself
    assert np.asarray(res.estimate.info["hold"]["gamma"])[1, 0] != pytest.approx(hold["gamma"][1][0])
    # a floor handed over (as a study hands it to its runs) gives the same run
    given = run_scenario(scn, null=floor)
    assert given.to_json()["channels"] == res.to_json()["channels"]
    np.testing.assert_array_equal(given.estimate.h, res.estimate.h)


def test_the_hold_is_the_same_on_workers_and_from_the_cache(scn, floor, tmp_path):
    with open_executor(2) as ex:
        on_workers = null_spread(scn, executor=ex)
        cache = FloorCache(tmp_path)
        first = run_scenario(scn, floor_cache=cache, executor=ex)
    assert on_workers.to_dict() == floor.to_dict()
    assert first.floor_origin.how == "computed" and first.diagnosis.null.to_dict() == floor.to_dict()
    loaded = run_scenario(scn, floor_cache=cache)
    assert loaded.floor_origin.how == "loaded"
    assert loaded.diagnosis.null.estimator == floor.estimator
    assert loaded.to_json()["channels"] == first.to_json()["channels"]


def test_a_study_shares_the_floor_with_its_hold(scenario_path, floor):
    doc = study_null(scenario_path)
    assert doc == floor.to_dict()
    assert diagnose.NullSpread.from_dict(doc).estimator == floor.estimator


def test_a_floor_of_an_estimator_that_holds_nothing_carries_no_hold(scn):
    varx = null_spread(scn, method="varx")
    assert varx.estimator is None
    assert run_scenario(scn, method="varx", null=varx).estimate.settings.get("held") is None


def test_a_study_gives_the_same_records_on_workers_and_held_runs_match_run_scenario(scenario_path, scn):
    from mpm_testbed.scenarios.montecarlo.study import _NULLS, run_study, strip_timings

    here = run_study(scenario_path, 2)
    _NULLS.clear()  # the workers' study measures its own floor
    with open_executor(2) as ex:
        there = run_study(scenario_path, 2, executor=ex)
    assert [strip_timings(r) for r in here.records] == [strip_timings(r) for r in there.records]
    assert all(r.error is None for r in here.records)
    # run 0 of the study is run_scenario at the study's seed with the shared (held) floor
    ss = np.random.SeedSequence(scn.seed, spawn_key=(0,))
    bs = np.random.SeedSequence(scn.seed, spawn_key=(0, 1_000_000))
    alone = run_scenario(scn, seed=ss, baseline_seed=bs, null=null_spread(scn))
    assert here.records[0].channels == {n: v.as_dict() for n, v in alone.diagnosis.channels.items()}
