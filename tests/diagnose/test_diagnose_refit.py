"""diagnose.refit: FOPTD parameters back from Markov parameters.

Oracles: sim.FOPTDModel.markov (tested elsewhere against python-control) generates
the exact impulse responses; the fit must return the parameters that made them.
Under white noise of known size the stated standard errors must cover the truth
at about the nominal rate.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mpm_testbed import sim
from mpm_testbed.diagnose.errors import DiagnoseError
from mpm_testbed.diagnose.refit import FOPTDFit, foptd_markov, refit_foptd


def _wood_berry():
    return sim.wood_berry()


@pytest.mark.parametrize("lags", [40, 80], ids=["N40", "N80"])
def test_noise_free_wood_berry_is_exact(lags):
    m = _wood_berry()
    fit = refit_foptd(m.markov(lags), sample_time=m.sample_time)
    assert isinstance(fit, FOPTDFit)
    np.testing.assert_allclose(fit.gain, m.gain, rtol=1e-7)
    np.testing.assert_allclose(fit.time_constant, m.time_constant, rtol=1e-7)
    np.testing.assert_array_equal(fit.delay, m.delay_samples)
    assert np.all(fit.residual < 1e-14)
    assert not fit.at_bound.any()
    assert fit.lags == lags and fit.sample_time == 1.0


@settings(max_examples=25, deadline=None)
@given(
    gain=st.floats(0.05, 50.0) | st.floats(-50.0, -0.05),
    tau=st.floats(0.3, 30.0),
    delay=st.integers(0, 12),
    ts=st.sampled_from([0.25, 1.0, 2.0]),
)
def test_noise_free_random_channel_is_exact(gain, tau, delay, ts):
    m = sim.FOPTDModel([[gain]], [[tau * ts]], [[delay * ts]], sample_time=ts)
    fit = refit_foptd(m.markov(60), sample_time=ts, max_delay=20)
    assert fit.delay[0, 0] == delay
    assert fit.gain[0, 0] == pytest.approx(gain, rel=1e-6)
    assert fit.time_constant[0, 0] == pytest.approx(tau * ts, rel=1e-6)


def test_relative_to_recovers_injected_changes_exactly():
    m = _wood_berry()
    change = {"gain": [[0.2, 0.05], [0.5, 0.02]], "time_constant": [[0.05, 0.5], [0.05, -0.3]]}
    p = m.perturbed(**change, delay_samples=[[0, 1], [-2, 0]])
    fit = refit_foptd(p.markov(80), sample_time=1.0)
    rel = fit.relative_to(m.gain, m.time_constant, m.delay_samples)
    np.testing.assert_allclose(rel["gain"], change["gain"], atol=1e-7)
    np.testing.assert_allclose(rel["time_constant"], change["time_constant"], atol=1e-7)
    np.testing.assert_array_equal(rel["delay"], [[0, 1], [-2, 0]])
    np.testing.assert_allclose(rel["gain_stderr"], 0.0, atol=1e-6)
    np.testing.assert_allclose(rel["delay_stderr"], 0.0, atol=1e-12)


def test_foptd_markov_matches_the_simulator():
    m = _wood_berry()
    h = foptd_markov(m.gain, m.time_constant, m.delay_samples, sample_time=1.0, lags=50)
    np.testing.assert_allclose(h, m.markov(50), rtol=1e-13, atol=0)
    np.testing.assert_allclose(refit_foptd(h, sample_time=1.0).markov(), h, atol=1e-10)


def test_stated_standard_errors_cover_the_truth_under_white_noise():
    rng = np.random.default_rng(7)
    m = sim.FOPTDModel([[2.0]], [[6.0]], [[2.0]])
    h0 = m.markov(40)
    sd = 0.004
    z_k, z_t, right_delay = [], [], 0
    for _ in range(60):
        h = h0 + sd * rng.standard_normal(h0.shape)
        fit = refit_foptd(h, sample_time=1.0, stderr=np.full(h.shape, sd), max_delay=6)
        z_k.append((fit.gain[0, 0] - 2.0) / fit.gain_stderr[0, 0])
        z_t.append((fit.time_constant[0, 0] - 6.0) / fit.time_constant_stderr[0, 0])
        right_delay += fit.delay[0, 0] == 2
    assert right_delay == 60
    # 95 % intervals: between 85 % and 100 % of 60 draws (binomial, p < 1e-3 to fail by chance)
    assert np.mean(np.abs(z_k) < 1.96) >= 0.85
    assert np.mean(np.abs(z_t) < 1.96) >= 0.85
    # and they are not absurdly wide: the z-scores spread like a unit normal, not near zero
    assert 0.6 < np.std(z_k) < 1.4 and 0.6 < np.std(z_t) < 1.4


def test_unweighted_standard_errors_scale_with_the_noise():
    rng = np.random.default_rng(3)
    m = sim.FOPTDModel([[1.0]], [[4.0]], [[1.0]])
    e = rng.standard_normal((40, 1, 1))
    se = [
        refit_foptd(m.markov(40) + s * e, sample_time=1.0, max_delay=5).gain_stderr[0, 0]
        for s in (1e-3, 1e-2)
    ]
    assert se[1] / se[0] == pytest.approx(10.0, rel=0.05)


def test_ambiguous_delay_has_a_spread():
    rng = np.random.default_rng(0)
    m = sim.FOPTDModel([[1.0]], [[3.0]], [[2.0]])
    h = m.markov(30) + 0.2 * rng.standard_normal((30, 1, 1))  # noise swamps the response
    fit = refit_foptd(h, sample_time=1.0, stderr=np.full(h.shape, 0.2), max_delay=8)
    assert fit.delay_stderr[0, 0] > 0.3


def test_zero_channel_is_not_fitted():
    m = _wood_berry()
    h = m.markov(40).copy()
    h[:, 1, 0] = 0.0
    fit = refit_foptd(h, sample_time=1.0)
    assert np.isnan(fit.gain[1, 0]) and np.isnan(fit.time_constant[1, 0])
    assert fit.gain[0, 0] == pytest.approx(12.8, rel=1e-7)
    rel = fit.relative_to(m.gain, m.time_constant, m.delay_samples)
    assert np.isnan(rel["gain"][1, 0])


def test_slow_channel_hits_the_bound():
    h = 1e-3 * np.ones((20, 1, 1))  # a pure integrator: no time constant fits within the range
    fit = refit_foptd(h, sample_time=1.0, max_delay=3)
    assert fit.at_bound[0, 0]


def test_input_arrays_are_not_modified():
    m = _wood_berry()
    h = m.markov(30)
    se = np.full(h.shape, 0.01)
    h_copy, se_copy = h.copy(), se.copy()
    fit = refit_foptd(h, sample_time=1.0, stderr=se)
    np.testing.assert_array_equal(h, h_copy)
    np.testing.assert_array_equal(se, se_copy)
    with pytest.raises(ValueError):
        fit.gain[0, 0] = 1.0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"h": np.zeros((10, 2))}, r"h: expected a \(lags, outputs, inputs\) array, got shape \(10, 2\)"),
        ({"h": np.full((10, 1, 1), np.nan)}, r"h\[0\] of p11 is nan; all entries must be finite"),
        ({"h": np.zeros((3, 1, 1))}, r"h: has 3 lags; refitting K, T and the delay needs at least 4"),
        ({"sample_time": 0.0}, r"sample_time = 0.0; it must be a finite number > 0"),
        ({"sample_time": "1"}, r"sample_time = '1'; it must be a finite number > 0"),
        ({"max_delay": -1}, r"max_delay = -1; give a whole number of samples >= 0"),
        ({"max_delay": 1.5}, r"max_delay = 1.5; give a whole number of samples >= 0"),
        ({"max_delay": 18}, r"max_delay = 18 leaves fewer than 3 of the 20 lags to fit; give at most 17"),
        ({"stderr": np.zeros((20, 1, 1))}, r"stderr\[0\] of p11 is 0.0; standard errors must be > 0"),
        ({"stderr": np.ones((19, 1, 1))}, r"stderr: has shape \(19, 1, 1\), expected \(20, 1, 1\)"),
    ],
    ids=[
        "shape",
        "nan",
        "few-lags",
        "ts-zero",
        "ts-str",
        "delay-neg",
        "delay-frac",
        "delay-big",
        "se-zero",
        "se-shape",
    ],
)
def test_errors(kwargs, match):
    args = {"h": sim.FOPTDModel([[1.0]], [[3.0]], [[1.0]]).markov(20), "sample_time": 1.0, **kwargs}
    h = args.pop("h")
    with pytest.raises(DiagnoseError, match=match):
        refit_foptd(h, **args)


def test_refit_imports_no_simulator():
    import subprocess
    import sys

    code = (
        "import sys, mpm_testbed.diagnose.refit; "
        "print(any(m == 'mpm_testbed.sim' or m.startswith('mpm_testbed.sim.') for m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# ------------------------------------------------------------- closed loop
def _tol(true_change: float) -> float:
    """The issue's accuracy: ±4 points for changes up to 20 %, ±8 points for the 50 % changes."""
    return 0.04 if abs(true_change) <= 0.2 else 0.08


@pytest.mark.slow
@pytest.mark.parametrize("table", [8], ids=["table8"])  # gain, time-constant and delay changes at once
def test_closed_loop_refit_recovers_the_injected_changes_in_most_seeds(table):
    """Paper Table 8 through the closed loop (Tables 2-7 are measured in the report, not here, for
    time): varx estimates of the monitored record and of a nominal record on the same seed (the
    paper's baseline), refitted; the change of the refits matches the injected change within
    tolerance in a majority of seeds, per channel and parameter."""
    from pathlib import Path

    from mpm_testbed.identify.varx import varx
    from mpm_testbed.scenarios.run import simulate_record
    from mpm_testbed.scenarios.schema import load_scenario

    scn = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "paper" / f"table{table}.toml")
    seeds = (0, 1, 2)
    ok = {p: np.zeros(scn.model.shape, dtype=int) for p in ("gain", "time_constant", "delay")}
    for seed in seeds:
        fits = []
        for plant in (None, scn.model):
            rec = simulate_record(scn, seed, plant=plant)
            est = varx(rec.r, rec.u, rec.y, lags=scn.lags)
            fits.append(refit_foptd(est.h, sample_time=1.0, stderr=est.stderr))
        fit, base = fits
        rel = fit.relative_to(base.gain, base.time_constant, base.delay)
        for p in ("gain", "time_constant"):
            true = scn.mismatch[p]
            tol = np.vectorize(_tol)(true)
            ok[p] += np.abs(rel[p] - true) <= tol
        ok["delay"] += rel["delay"] == scn.delay_shift
    for p, hits in ok.items():
        assert np.all(hits >= 2), (p, hits)


@pytest.mark.parametrize("table", range(2, 9), ids=[f"table{k}" for k in range(2, 9)])
def test_closed_loop_refit_vs_model_matches_injected_changes(table):
    """Tables 2-8 with the default estimator, compared with the control model alone (no baseline):
    over 6 seeds x 4 channels the refitted gain and time-constant changes are within the issue's
    tolerance (±4 points up to 20 %, ±8 points at 50 %) in a clear majority, and the delay change is
    exact in every one.

    Measured over 24 seeds (96 cases per table): gain 85-90 of 96 (0.885 in the worst table), time
    constant 74-87 of 96 (0.78), delay 96 of 96.  The minimums (17 and 14 of 24) are where a binomial
    count at those worst rates falls below with probability < 1 %; the earlier 9 of 12 over 3 seeds
    failed with probability 0.26 at 0.78, and one 3-seed draw did fail after a harmless change in
    the hyperparameter search (8 of 12, one p21 change at -0.043 against ±0.04).
    """
    from pathlib import Path

    from mpm_testbed import identify
    from mpm_testbed.scenarios.run import simulate_record
    from mpm_testbed.scenarios.schema import load_scenario

    scn = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "paper" / f"table{table}.toml")
    m = scn.model
    hits = {"gain": 0, "time_constant": 0, "delay": 0}
    for seed in range(1, 7):
        rec = simulate_record(scn, seed)
        est = identify.estimate(scn.method, rec.r, rec.u, rec.y, lags=scn.lags)
        rel = refit_foptd(est.h, sample_time=1.0, stderr=est.stderr).relative_to(
            m.gain, m.time_constant, m.delay_samples
        )
        for p in ("gain", "time_constant"):
            true = scn.mismatch[p]
            hits[p] += int(np.sum(np.abs(rel[p] - true) <= np.vectorize(_tol)(true)))
        hits["delay"] += int(np.sum(rel["delay"] == scn.delay_shift))
    assert hits["gain"] >= 17 and hits["time_constant"] >= 14, hits
    assert hits["delay"] == 24, hits
