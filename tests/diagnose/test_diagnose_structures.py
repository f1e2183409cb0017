"""Channels beyond FOPTD: flat (integrating) windows, "dynamics changed", structural refits, shifts."""

from __future__ import annotations

import numpy as np
import pytest

from mpm_testbed import diagnose, sim
from mpm_testbed.diagnose import GainVerdict, TimeConstantVerdict

N = 80


def soptd_markov(K, T1, T2, d, n):
    """Closed-form ZOH samples of K e^{-ds} / ((T1 s + 1)(T2 s + 1))."""
    t = np.arange(n + 1, dtype=float) - d
    s = np.where(t > 0, K * (1 - (T1 * np.exp(-t / T1) - T2 * np.exp(-t / T2)) / (T1 - T2)), 0.0)
    return np.diff(s)


def test_integrator_gain_change_is_read_by_alpha_alone():
    h0 = np.r_[0.0, 0.0, np.full(N - 2, 0.1)][:, None, None]  # 0.1 e^{-2s}/s at Ts = 1
    sig = diagnose.signatures(1.3 * h0, h0)
    assert sig.alpha[0, 0] == pytest.approx(0.3, abs=1e-12)
    assert sig.beta[0, 0] == 0.0


def _lead_lag(lead_change=0.0, gain_change=0.0):
    ch = sim.LeadLag(1.5, -4.0, 10.0, 5.0, delay=1.0).perturbed(lead=lead_change, gain=gain_change)
    return sim.ChannelModel([[ch]]).markov(N)


def _tol(h0):
    g = diagnose.Tolerance.from_markov(
        h0, gain_up=1.1 * h0, gain_down=0.9 * h0, tc_up=_tc(1.25), tc_down=_tc(0.75)
    )
    return g


def _tc(f):
    return sim.ChannelModel([[sim.LeadLag(1.5, -4.0, 10.0 * f, 5.0, delay=1.0)]]).markov(N)


def _verdict(h, h0, **kw):
    sig = diagnose.signatures(h, h0)
    dc = h.sum(axis=0) / h0.sum(axis=0) - 1
    return diagnose.diagnose(sig, tolerance=_tol(h0), dynamics=[[True]], dc_change=dc, **kw).channels["p11"]


def test_moved_zero_is_dynamics_changed_not_gain():
    h0 = _lead_lag()
    v = _verdict(_lead_lag(lead_change=0.5), h0)
    # without the DC check the aligned fit reads this zero move as a gain increase
    plain = diagnose.diagnose(diagnose.signatures(_lead_lag(lead_change=0.5), h0), tolerance=_tol(h0))
    assert plain.channels["p11"].gain == GainVerdict.INCREASED
    assert v.time_constant == TimeConstantVerdict.DYNAMICS
    assert v.gain == GainVerdict.UNDETERMINED
    assert v.changed() == ["dynamics"]


def test_pure_gain_change_of_a_dynamics_channel_stays_a_gain_change():
    h0 = _lead_lag()
    v = _verdict(_lead_lag(gain_change=0.3), h0)
    assert (v.gain, v.time_constant) == (GainVerdict.INCREASED, TimeConstantVerdict.UNCHANGED)


def test_without_hints_verdicts_are_unchanged():
    h0 = _lead_lag()
    sig = diagnose.signatures(_lead_lag(gain_change=0.3), h0)
    a = diagnose.diagnose(sig, tolerance=_tol(h0))
    b = diagnose.diagnose(sig, tolerance=_tol(h0), dynamics=None, dc_change=None)
    assert a.as_dict() == b.as_dict()


@pytest.mark.parametrize("shift", [-2, 0, 1, 3])
def test_shift_by_fit_finds_the_delay_of_a_smooth_channel(shift):
    h0 = soptd_markov(1.0, 8.0, 3.0, 4, N)
    h = 1.2 * soptd_markov(1.0, 8.0, 3.0, 4 + shift, N)
    rng = np.random.default_rng(3)
    h = h + rng.normal(scale=0.002, size=N)
    assert diagnose.shift_by_fit(h[:, None, None], h0[:, None, None], max_shift=5)[0, 0] == shift


def test_refit_structure_recovers_soptd_parameters_with_errors():
    def fn(p, d, n):
        return soptd_markov(p[0], p[1], p[2], d, n)

    truth = soptd_markov(2.0, 9.0, 3.0, 2, N)
    fit = diagnose.refit_structure(
        truth, fn, [1.5, 7.0, 2.0], names=("gain", "t1", "t2"), lower=[-np.inf, 0.1, 0.1], delays=range(5)
    )
    np.testing.assert_allclose(fit.values, [2.0, 9.0, 3.0], rtol=1e-6)
    assert fit.delay == 2
    rng = np.random.default_rng(0)
    noisy = truth + rng.normal(scale=0.003, size=N)
    fit = diagnose.refit_structure(
        noisy, fn, [1.5, 7.0, 2.0], names=("gain", "t1", "t2"), lower=[-np.inf, 0.1, 0.1], delays=range(5)
    )
    assert np.all(fit.stderr > 0)
    assert np.all(np.abs(fit.values - [2.0, 9.0, 3.0]) < 5 * fit.stderr + 1e-9)
    ch = fit.relative_to([2.0, 9.0, 2.0], 1)
    assert ch["t2"] == pytest.approx(fit.values[2] / 2.0 - 1)
    assert ch["delay"] == 1


def test_refit_structure_errors():
    with pytest.raises(diagnose.DiagnoseError, match="names: 1 given for 2 parameters"):
        diagnose.refit_structure(np.ones(10), lambda p, d, n: np.ones(n), [1.0, 2.0], names=("a",))
    with pytest.raises(diagnose.DiagnoseError, match="stderr"):
        diagnose.refit_structure(
            np.ones(10), lambda p, d, n: np.ones(n), [1.0], names=("a",), stderr=np.zeros(10)
        )


def test_shift_by_fit_reads_a_slower_second_lag_as_no_shift():
    h0 = soptd_markov(1.0, 8.0, 3.0, 4, N)
    h = soptd_markov(1.0, 8.0, 4.5, 4, N)  # second time constant +50 %: the rise is slower
    assert diagnose.shift_by_fit(h[:, None, None], h0[:, None, None], max_shift=5)[0, 0] == 0
