"""Channels beyond FOPTD against a measured noise floor: a smooth channel's delay, α against the DC gain."""

from __future__ import annotations

import numpy as np
import pytest

from mpm_testbed import diagnose, sim
from mpm_testbed.diagnose import DelayVerdict, GainVerdict, TimeConstantVerdict
from mpm_testbed.scenarios.run import diagnose_signatures, record_statistics
from mpm_testbed.scenarios.tolerance import ParameterChange

N = 80


def soptd_markov(K, T1, T2, d, n):
    """Closed-form ZOH samples of K e^{-ds} / ((T1 s + 1)(T2 s + 1)), any real delay d (samples)."""
    t = np.arange(n + 1, dtype=float) - d
    s = np.where(t > 0, K * (1 - (T1 * np.exp(-t / T1) - T2 * np.exp(-t / T2)) / (T1 - T2)), 0.0)
    return np.diff(s)[:, None, None]


def _floor(model, rng, e, draws=30):
    """A noise floor from ``draws`` estimates: the model's response plus white errors of size ``e``."""
    h0 = model.markov(N)
    noisy = (h0 + rng.normal(scale=e, size=h0.shape) for _ in range(draws))
    return diagnose.NullSpread.from_statistics([record_statistics(model, h, h0, None)[1] for h in noisy])


def _verdict(model, null, h):
    h0 = model.markov(N)
    sig, stats = record_statistics(model, h, h0, None)
    diag = diagnose_signatures(
        model,
        N,
        sig,
        None,
        tolerance=ParameterChange(),
        thresholds=diagnose.Thresholds(),
        h=h,
        null=null,
        statistics=stats,
    )
    return diag.channels["p11"], stats


@pytest.mark.parametrize("shift", [-2.0, 0.0, 1.0, 3.0, 0.5, 1.25], ids=lambda s: f"shift{s:+g}")
def test_fractional_shift_reads_whole_and_part_sample_shifts(shift):
    h0 = soptd_markov(1.0, 8.0, 3.0, 6.0, N)
    h = 1.3 * soptd_markov(1.0, 8.0, 3.0, 6.0 + shift, N)
    fit = diagnose.fractional_shift(h, h0, max_shift=5)
    # whole samples: the shifted response is the model's, exactly; between samples the linear
    # interpolation of the step response is close to the true delayed response
    assert fit.shift[0, 0] == pytest.approx(shift, abs=1e-3 if shift == int(shift) else 0.1)
    assert fit.stderr[0, 0] < 0.05


def test_fractional_shift_of_a_flat_profile_has_a_large_standard_error():
    rng = np.random.default_rng(0)
    h0 = soptd_markov(1.0, 8.0, 3.0, 6.0, N)
    clean = h0 + rng.normal(scale=0.002, size=h0.shape)
    buried = h0 + rng.normal(scale=0.05, size=h0.shape)  # the misfit dwarfs what any shift changes
    a, b = (diagnose.fractional_shift(x, h0, max_shift=5).stderr[0, 0] for x in (clean, buried))
    assert a < 0.1 and b > 0.5 and b > 10 * a


def test_a_record_that_cannot_place_its_delay_claims_no_delay_change():
    """On nominal records the whole-sample shift of a second-order channel is always 0 (spread 0): a
    record whose estimate is off everywhere (an estimator's artefact) and tips the shift by a sample
    was an infinitely significant delay change.  Its own fit's standard error now makes it
    inconclusive, while a clean record with the same one-sample delay is still "increased"."""
    rng = np.random.default_rng(5)
    model = sim.ChannelModel([[sim.SOPTD(-0.6, 10.0, 3.0, delay=2.0)]])
    null = _floor(model, rng, 0.002)
    assert null.spread["sigma"][0, 0] == 0  # the whole-sample shift never moved on a nominal record
    h0 = model.markov(N)
    late = np.zeros_like(h0)
    late[1:] = h0[:-1]
    clean, _ = _verdict(model, null, late + rng.normal(scale=0.002, size=h0.shape))
    assert clean.delay == DelayVerdict.INCREASED
    off = late + rng.normal(scale=0.01, size=h0.shape)
    v, stats = _verdict(model, null, off)
    assert v.sigma == 1
    assert v.delay == DelayVerdict.INCONCLUSIVE
    assert "delay" not in v.changed()
    q = null.levels(0.01)["delay"][0, 0]
    d = stats.delay[0, 0] - null.mean["delay"][0, 0]
    # the nominal spread alone would flag it (beyond half a sample and q spreads); its own error not
    assert abs(d) >= 0.5 and abs(d) > q * null.spread["delay"][0, 0]
    assert abs(d) <= q * stats.delay_stderr[0, 0]


def _lead_lag(**change):
    ch = sim.LeadLag(1.5, -4.0, 10.0, 5.0, delay=1.0)
    return sim.ChannelModel([[ch.perturbed(**change) if change else ch]])


def test_a_large_gain_change_with_a_small_time_constant_change_stays_a_gain_change():
    """Gain x2.5 and the first time constant +8 % (below the 25 % tolerance): α and the DC-gain change
    differ by 0.13 in plain terms (beyond the 10 % gain tolerance), because the small shape change
    scales with the grown gain; relative to the DC gain they differ by 5 %, less than a
    tolerance-sized time-constant change gives, so the verdict is the gain."""
    rng = np.random.default_rng(3)
    model = _lead_lag()
    null = _floor(model, rng, 0.002)
    h0 = model.markov(N)
    h = _lead_lag(gain=1.5, time_constant=0.08).markov(N) + rng.normal(scale=0.002, size=h0.shape)
    v, _ = _verdict(model, null, h)
    plain = v.alpha - (h.sum(axis=0) / h0.sum(axis=0) - 1)[0, 0]
    assert abs(plain) > 0.1
    assert (v.gain, v.time_constant) == (GainVerdict.INCREASED, TimeConstantVerdict.UNCHANGED)


def test_a_moved_zero_is_dynamics_changed_against_the_floor():
    rng = np.random.default_rng(4)
    model = _lead_lag()
    null = _floor(model, rng, 0.002)
    noise = rng.normal(scale=0.002, size=(N, 1, 1))
    moved, _ = _verdict(model, null, _lead_lag(lead=0.5).markov(N) + noise)
    assert (moved.gain, moved.time_constant) == (GainVerdict.UNDETERMINED, TimeConstantVerdict.DYNAMICS)
    gain, _ = _verdict(model, null, _lead_lag(gain=0.3).markov(N) + noise)
    assert (gain.gain, gain.time_constant) == (GainVerdict.INCREASED, TimeConstantVerdict.UNCHANGED)


def test_a_floor_document_without_the_dc_statistic_still_reads():
    rng = np.random.default_rng(6)
    null = _floor(_lead_lag(), rng, 0.002, draws=6)
    doc = null.to_dict()
    for part in ("mean", "spread", "dof"):
        del doc[part]["dc_gap"]
    back = diagnose.NullSpread.from_dict(doc)
    assert np.isnan(back.mean["dc_gap"]).all()
    np.testing.assert_array_equal(back.mean["gain"], null.mean["gain"])


def test_tolerance_dc_bounds_come_in_pairs_and_an_integrator_has_none():
    with pytest.raises(diagnose.DiagnoseError, match="give both dc_hi and dc_lo"):
        diagnose.Tolerance(eta=0.1, alpha_hi=0.1, alpha_lo=-0.1, beta_hi=0.02, beta_lo=-0.02, dc_hi=0.1)
    model = sim.ChannelModel([[sim.Integrating(0.1, delay=2.0), sim.FOPTD(2.0, 12.0, delay=2.0)]])
    tol = ParameterChange().tolerance(model, N)
    assert (tol.dc_lo[0, 0], tol.dc_hi[0, 0]) == (-np.inf, np.inf)  # no shape parameter to change
    assert -1 < tol.dc_lo[0, 1] < 0 < tol.dc_hi[0, 1] < 1
