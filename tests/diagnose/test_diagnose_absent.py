"""Channels the model lacks: absent stays absent, a coupling that appeared is reported with its gain."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from mpm_testbed import diagnose, sim
from mpm_testbed.scenarios.run import run_scenario
from mpm_testbed.scenarios.schema import load_scenario

ROOT = Path(__file__).resolve().parents[2]


def _h0(n=40):
    h0 = np.zeros((n, 2, 2))
    h0[:, 0, 0] = 0.5 * 0.9 ** np.arange(n)
    h0[:, 1, 1] = -0.3 * 0.8 ** np.arange(n)
    return h0  # p12 and p21 absent


def test_statistic_gain_and_level_against_independent_computation():
    rng = np.random.default_rng(4)
    h0 = _h0()
    se = np.full(h0.shape, 0.01)
    h = h0 + rng.normal(0, 0.01, h0.shape)
    h[:, 1, 0] += 0.2 * 0.9 ** np.arange(40)  # p21 appeared, gain about 2
    res = diagnose.absent_channels(h, h0, se, false_alarm=0.01)
    assert list(res) == ["p12", "p21"]
    crit = 40 * chi2.ppf(0.99, 1)  # independent oracle for the level
    for name, (i, j) in (("p12", (0, 1)), ("p21", (1, 0))):
        a = res[name]
        assert a.statistic == pytest.approx(np.sum((h[:, i, j] / 0.01) ** 2))
        assert a.gain == pytest.approx(h[:, i, j].sum()) and a.gain_stderr == pytest.approx(
            0.01 * np.sqrt(40)
        )
        assert a.critical == pytest.approx(crit, rel=1e-9)
    assert res["p12"].status == diagnose.ChannelStatus.ABSENT
    assert res["p21"].status == diagnose.ChannelStatus.APPEARED and res["p21"].gain_verdict == "increased"


def test_false_alarm_rate_held_with_independent_and_fully_correlated_errors():
    rng = np.random.default_rng(0)
    h0 = _h0()
    se = np.full(h0.shape, 0.02)
    runs = 2000
    alarms = {"independent": 0, "correlated": 0}
    for _ in range(runs):
        for kind in alarms:
            z = (
                rng.normal(size=h0.shape)
                if kind == "independent"
                else np.broadcast_to(rng.normal(size=(1, 2, 2)), h0.shape)
            )
            res = diagnose.absent_channels(h0 + 0.02 * z, h0, se, false_alarm=0.05)
            alarms[kind] += res["p12"].status == diagnose.ChannelStatus.APPEARED
    # fully correlated errors: exactly the level (5 %, binomial 3-sigma band); independent: far fewer
    assert abs(alarms["correlated"] / runs - 0.05) < 3 * np.sqrt(0.05 * 0.95 / runs)
    assert alarms["independent"] == 0


def test_without_stderr_nothing_is_called_appeared_and_errors_are_one_line():
    h0 = _h0()
    res = diagnose.absent_channels(h0 + 1.0, h0, None)
    assert all(a.status == diagnose.ChannelStatus.ABSENT and np.isnan(a.statistic) for a in res.values())
    with pytest.raises(diagnose.DiagnoseError, match="false_alarm"):
        diagnose.absent_channels(h0, h0, None, false_alarm=1.5)
    with pytest.raises(diagnose.DiagnoseError, match="stderr: standard errors must be >= 0"):
        diagnose.absent_channels(h0, h0, -np.ones(h0.shape))


def _wood_berry_without_p21(plant_keeps_it: bool):
    scn = load_scenario(ROOT / "scenarios" / "wood_berry.toml")
    wb = sim.wood_berry()
    k = wb.gain.copy()
    k[1, 0] = 0.0
    m0 = sim.FOPTDModel(
        k,
        wb.time_constant,
        wb.delay,
        sample_time=1.0,
        input_names=wb.input_names,
        output_names=wb.output_names,
    )
    return dataclasses.replace(scn, model=m0, plant=wb if plant_keeps_it else m0)


@pytest.mark.slow
def test_wood_berry_p21_gain_zero_in_model_is_appeared_with_its_gain():
    scn = _wood_berry_without_p21(plant_keeps_it=True)
    for seed in (1, 2, 3):
        res = run_scenario(scn, seed=seed, baseline_seed=seed + 100)
        a = res.diagnosis.absent_channels["p21"]
        assert a.status == "appeared"
        assert abs(a.gain - 6.6) < 0.2 * 6.6 and abs(a.gain - 6.6) < 10 * a.gain_stderr + 0.5
        assert res.diagnosis.conclusions() == {"p21": ["gain"]}
        doc = res.to_json()["channels"]["p21"]
        assert doc["status"] == "appeared" and doc["mismatch"] is True and doc["gain"] == "increased"
        assert doc["eta"] is None and doc["identified_gain"] == pytest.approx(a.gain)


@pytest.mark.slow
def test_truly_absent_channel_is_absent_in_at_least_95_percent_of_seeds():
    scn = _wood_berry_without_p21(plant_keeps_it=False)
    seeds = range(1, 21)
    absent = 0
    # the first seed's measured floor, shared by the others (as a Monte Carlo study's runs share it)
    null = None
    for seed in seeds:
        res = run_scenario(scn, seed=seed, baseline_seed=seed + 100, null=True if null is None else null)
        null = res.diagnosis.null
        absent += res.diagnosis.absent_channels["p21"].status == "absent"
        doc = res.to_json()
        assert list(doc["channels"]) == ["p11", "p12", "p21", "p22"]  # listed, not dropped
    assert absent >= 0.95 * len(seeds)


def test_diagnose_rejects_absent_tests_of_other_channels():
    h0 = _h0()
    sig = diagnose.signatures(h0, h0)
    tol = diagnose.Tolerance(eta=0.1, alpha_hi=0.1, alpha_lo=-0.1, beta_hi=0.02, beta_lo=-0.02)
    wrong = diagnose.absent_channels(h0[:, :1, :1] * 0, h0[:, :1, :1] * 0, None)
    with pytest.raises(diagnose.DiagnoseError, match="absent_tests: covers"):
        diagnose.diagnose(sig, tolerance=tol, absent_tests=wrong)
    ok = diagnose.diagnose(sig, tolerance=tol, absent_tests=diagnose.absent_channels(h0, h0, None))
    assert ok.absent == ("p12", "p21") and set(ok.absent_channels) == {"p12", "p21"}
    assert all(
        v.status == "diagnosed" and v.detectable == dict.fromkeys(("gain", "time_constant", "delay"))
        for v in ok.channels.values()
    )
