"""The measured noise floor: family-wise level, detectability against a closed form, the delay test."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from mpm_testbed import diagnose
from mpm_testbed.diagnose.null import family_level, power_level

N = 60
# two outputs, two inputs: strong p11, p22; weak p12 (response near the noise); p21 absent
K = np.array([[2.0, 0.08], [0.0, 1.5]])
T = np.array([[6.0, 8.0], [1.0, 4.0]])
D = np.array([[2, 3], [0, 1]])


def _h(gain=K, tc=T, delay=D):
    return diagnose.foptd_markov(gain, tc, delay, sample_time=1.0, lags=N)


def _tolerance(gain=0.1, tc=0.25):
    h0 = _h()
    tol = diagnose.Tolerance.from_markov(
        h0,
        gain_up=_h(gain=K * (1 + gain)),
        gain_down=_h(gain=K * (1 - gain)),
        tc_up=_h(tc=T * (1 + tc)),
        tc_down=_h(tc=T * (1 - tc)),
    )
    return diagnose.Tolerance(
        eta=tol.eta,
        alpha_hi=tol.alpha_hi,
        alpha_lo=tol.alpha_lo,
        beta_hi=tol.beta_hi,
        beta_lo=tol.beta_lo,
        delay=1,
        time_constant_change=tc,
    )


def _stats(h):
    sig = diagnose.signatures(h, _h())
    return sig, diagnose.verdict_statistics(sig, h, diagnose.foptd_changes(h, _h()), _h())


def _estimate(rng, h_true, noise):
    return h_true + noise * rng.standard_normal(h_true.shape)


def _floor(rng, draws, noise):
    return diagnose.NullSpread.from_statistics([_stats(_estimate(rng, _h(), noise))[1] for _ in range(draws)])


def test_family_level_holds_the_chance_of_any_alarm_for_gaussian_statistics():
    rng = np.random.default_rng(1)
    m, b, reps, fa = 12, 30, 4000, 0.05
    q = family_level(fa, m, b)
    x = rng.standard_normal((reps, b + 1, m))
    mu, s = x[:, :b].mean(axis=1), x[:, :b].std(axis=1, ddof=1) * math.sqrt(1 + 1 / b)
    any_alarm = (np.abs(x[:, b] - mu) > q * s).any(axis=1).mean()
    assert 0.5 * fa < any_alarm <= 1.15 * fa  # Bonferroni: at most fa, close to it for independent tests
    assert family_level(fa, 100, b) > q  # more tests, a higher level


def test_detectable_gain_matches_the_closed_form_of_white_coefficient_errors():
    """α is the slope of a least-squares fit on the aligned window, so with white errors of known
    standard deviation e its spread is e / sqrt(Sxx) (Sxx the window's centred sum of squares)."""
    rng = np.random.default_rng(2)
    e, b = 0.008, 400  # a figure well inside the 10 % gain tolerance (resolvable: (q + z) spreads)
    null = _floor(rng, b, e)
    sig, stats = _stats(_h())
    h0 = _h()[:, 0, 0]
    x = h0[D[0, 0] : D[0, 0] + N - D[0, 0]]
    closed = e / math.sqrt(((x - x.mean()) ** 2).sum())
    assert null.spread["gain"][0, 0] == pytest.approx(closed * math.sqrt(1 + 1 / b), rel=0.12)
    diag = diagnose.diagnose(sig, tolerance=_tolerance(), null=null, statistics=stats)
    q = family_level(0.01, null.tests(), b)
    want = (q + power_level(0.95)) * closed * math.sqrt(1 + 1 / b)
    assert diag.channels["p11"].detectable["gain"] == pytest.approx(want, rel=0.12)


def test_a_change_of_the_detectable_size_is_found_with_the_stated_power():
    rng = np.random.default_rng(3)
    e = 0.004
    null = _floor(rng, 60, e)
    tol = _tolerance()
    sig, stats = _stats(_h())
    d = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=stats).channels["p11"].detectable["gain"]
    size = max(d, 0.1 + 3 * null.spread["gain"][0, 0])  # beyond the tolerance too
    gain = K.copy()
    gain[0, 0] *= 1 + size
    hits = 0
    for _ in range(200):
        sig, stats = _stats(_estimate(rng, _h(gain=gain), e))
        hits += (
            diagnose.diagnose(sig, tolerance=tol, null=null, statistics=stats).channels["p11"].gain
            == "increased"
        )
    assert hits / 200 >= 0.9


def test_nominal_records_raise_no_alarm_and_a_weak_channel_is_inconclusive():
    rng = np.random.default_rng(4)
    e = 0.003
    null = _floor(rng, 40, e)
    tol = _tolerance()
    alarms = 0
    for _ in range(200):
        sig, stats = _stats(_estimate(rng, _h(), e))
        diag = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=stats)
        alarms += bool(diag.conclusions()) or bool(diag.appeared)
    assert alarms / 200 <= 0.03
    v = diag.channels["p12"]
    assert v.status == diagnose.ChannelStatus.INCONCLUSIVE
    assert v.gain == "inconclusive" and v.delay == "inconclusive" and "samples" in v.reason
    assert all(f is None for f in v.detectable.values())  # never flagged: no change would show
    assert (
        diag.channels["p11"].status == diagnose.ChannelStatus.DIAGNOSED
        and diag.channels["p11"].gain == "unchanged"
    )


def test_the_delay_test_finds_one_sample_on_a_strong_channel_and_not_on_a_weak_one():
    rng = np.random.default_rng(5)
    e = 0.004
    null = _floor(rng, 40, e)
    tol = _tolerance()
    delay = D.copy()
    delay[0, 0] += 1
    delay[0, 1] += 1
    found = weak_flags = 0
    for _ in range(100):
        sig, stats = _stats(_estimate(rng, _h(delay=delay), e))
        ch = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=stats).channels
        found += ch["p11"].delay == "increased"
        weak_flags += ch["p12"].delay in ("increased", "decreased")
        assert ch["p22"].delay in ("unchanged", "inconclusive")
    assert found >= 95
    assert weak_flags <= 5  # a weak channel's delay cannot be resolved: no confident answer


def test_delay_fit_reads_whole_and_fractional_delays_and_ignores_gain_and_time_constant():
    h0 = _h()
    for shift in (1, 2, -1):
        changes = diagnose.foptd_changes(_h(delay=D + shift * (D > 0)), h0)
        assert changes["delay"][0, 0] == pytest.approx(shift, abs=1e-6)
    other = diagnose.foptd_changes(_h(gain=K * 1.3, tc=T * 1.6), h0)
    assert np.nanmax(np.abs(other["delay"])) < 1e-6
    assert other["gain"][0, 0] == pytest.approx(0.3, abs=1e-6)
    assert other["time_constant"][1, 1] == pytest.approx(0.6, abs=1e-5)
    assert np.isnan(other["delay"][1, 0])  # absent from the model


def test_an_absent_channel_that_appeared_is_found_against_the_floor():
    rng = np.random.default_rng(6)
    e = 0.01
    null = _floor(rng, 30, e)
    gain = K.copy()
    gain[1, 0] = 0.5
    h = _estimate(rng, _h(gain=gain), e)
    sig, stats = _stats(h)
    tests = diagnose.absent_channels(h, _h(), None)
    diag = diagnose.diagnose(sig, tolerance=_tolerance(), null=null, statistics=stats, absent_tests=tests)
    assert diag.appeared == ("p21",)
    assert diag.absent_channels["p21"].gain == pytest.approx(0.5, abs=0.25)  # Σ of 60 errors of 0.01


def test_null_spread_round_trips_and_refuses_too_few_records():
    rng = np.random.default_rng(7)
    null = _floor(rng, 6, 0.01)
    back = diagnose.NullSpread.from_dict(null.to_dict())
    for k in diagnose.null.STATISTICS:
        np.testing.assert_array_equal(back.mean[k], null.mean[k])
        np.testing.assert_array_equal(back.spread[k], null.spread[k])
    with pytest.raises(diagnose.DiagnoseError, match="at least 5 are needed"):
        diagnose.NullSpread.from_statistics([_stats(_h())[1]] * 4)
    sig = _stats(_h())[0]
    with pytest.raises(diagnose.DiagnoseError, match="statistics: give"):
        diagnose.diagnose(sig, tolerance=_tolerance(), null=null)


def test_a_pruned_absent_channel_needs_a_coupling_beyond_the_gain_tolerance_of_its_output():
    """A regularised estimator prunes an absent channel to ~0 on nominal records, so its spread is tiny
    and any leakage is many spreads out: an appeared coupling must also exceed the gain tolerance times
    the output's largest model gain (0.1 x 1.5 here)."""
    rng = np.random.default_rng(8)
    e = 0.003

    def pruned(h):
        h = h.copy()
        h[:, 1, 0] = 1e-6 * rng.standard_normal(N)
        return h

    null = diagnose.NullSpread.from_statistics(
        [_stats(pruned(_estimate(rng, _h(), e)))[1] for _ in range(20)]
    )
    for coupling, want in ((0.05, ()), (0.5, ("p21",))):
        gain = K.copy()
        gain[1, 0] = coupling
        h = _estimate(rng, _h(gain=gain), e)
        sig, stats = _stats(h)
        tests = diagnose.absent_channels(h, _h(), None)
        diag = diagnose.diagnose(sig, tolerance=_tolerance(), null=null, statistics=stats, absent_tests=tests)
        assert diag.appeared == want


def test_the_fewest_records_allowed_give_a_floor_of_their_own_degrees_of_freedom():
    # five records (the least a scenario may ask for) include heavy-looking tails by chance; the
    # level then stays that of t with B - 1 = 4 degrees of freedom, not a division by zero
    rng = np.random.default_rng(3)
    null = _floor(rng, 5, 0.01)
    assert null.draws == 5
    for k, nu in null.dof.items():
        finite = nu[np.isfinite(null.spread[k])]
        assert np.all(finite == 4.0), k


def test_a_parameter_the_record_cannot_resolve_is_flagged_only_beyond_its_figure():
    """Where a tolerance-sized change would not show, q spreads alone would make the noisiest estimate
    the easiest to flag: a change between q and q + z spreads is inconclusive, one beyond its
    detectability figure is still found."""
    rng = np.random.default_rng(5)
    null = _floor(rng, 60, 0.02)
    tol = _tolerance()
    sig, stats = _stats(_h())
    nominal = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=stats).channels["p11"]
    assert nominal.detectable["gain"] > 0.1 and nominal.gain == "inconclusive"  # not resolvable
    assert nominal.status == diagnose.ChannelStatus.DIAGNOSED  # its delay is
    mu, s = null.mean["gain"][0, 0], null.spread["gain"][0, 0]
    q, zp = null.levels(0.01)["gain"][0, 0], power_level(0.95)
    assert (q + zp) * s > 0.1  # what makes it not resolvable
    assert nominal.detectable["gain"] == pytest.approx((q + 2 * zp) * s)  # 95 % power beyond q + z
    for z, want in ((q + zp / 2, "inconclusive"), (q + zp + 0.5, "increased")):
        g = mu + z * (1 + mu) * s  # α of a noise-free response is its relative gain change
        assert g > 0.1  # beyond the gain tolerance either way: q and the figure decide
        gain = K.copy()
        gain[0, 0] *= 1 + g
        sig, stats = _stats(_h(gain=gain))
        v = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=stats).channels["p11"]
        assert v.gain == want, (z, q, zp)


def test_once_flagged_a_parameter_beyond_q_takes_the_blame_even_where_it_is_not_resolvable():
    """A slower time constant lowers α too: with α far out (beyond its figure) and the time constant
    between q and q + z spreads, the channel is flagged and the blame is the time constant's (as
    without the strict level), not a gain change; the time constant alone there flags nothing."""
    rng = np.random.default_rng(5)
    null = _floor(rng, 60, 0.02)
    tol = _tolerance()
    sig, stats = _stats(_h())
    q, zp = null.levels(0.01), power_level(0.95)
    m, s = null.mean, null.spread

    def at(key, z):
        x = np.array(getattr(stats, key), dtype=float)
        x[0, 0] = m[key][0, 0] + z * s[key][0, 0]
        return x

    tc_z = q["fitted_time_constant"][0, 0] + zp / 2
    assert np.expm1(tc_z * s["fitted_time_constant"][0, 0]) > 0.25  # beyond the time-constant tolerance
    slow = replace(stats, fitted_time_constant=at("fitted_time_constant", tc_z))
    both = replace(slow, gain=at("gain", -(q["gain"][0, 0] + zp + 2)))
    v = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=both).channels["p11"]
    assert v.mismatch and v.time_constant == "changed" and v.gain == "undetermined"
    v = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=slow).channels["p11"]
    assert not v.mismatch and v.time_constant == "inconclusive"
    # α far out alone: a gain decrease, said to be one a time-constant change could also explain
    low = replace(stats, gain=at("gain", -(q["gain"][0, 0] + zp + 2)))
    v = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=low).channels["p11"]
    assert v.gain == "decreased" and v.time_constant == "inconclusive"
    assert v.reason.startswith("gain decreased or time constant changed")


def test_both_time_constant_statistics_take_the_heavier_tail_the_floor_shows_in_either():
    """β's shape statistic and the refit's time constant read one parameter from the same estimate:
    where the draws show a heavy tail in β alone (one record far out), the refit's level is β's,
    not the normal-looking t_{B-1} level its own draws would give."""
    rng = np.random.default_rng(7)
    b = 30
    draws = []
    for k in range(b):
        _, st = _stats(_estimate(rng, _h(), 0.01))
        beta = np.array(st.time_constant, dtype=float)
        if k == 0:
            beta[0, 0] += 40 * 0.01  # an excursion of the estimate's shape on one nominal record
        draws.append(replace(st, time_constant=beta))
    null = diagnose.NullSpread.from_statistics(draws)
    assert null.dof["time_constant"][0, 0] < b - 1  # the excursion shows in β's draws ...
    assert null.dof["fitted_time_constant"][0, 0] == b - 1  # ... not in the refit's
    q = null.levels(0.01)
    assert q["fitted_time_constant"][0, 0] == pytest.approx(q["time_constant"][0, 0])
    assert q["fitted_time_constant"][0, 0] > family_level(0.01, null.tests(), b)
    assert q["fitted_time_constant"][1, 1] == pytest.approx(family_level(0.01, null.tests(), b))


def test_a_refit_that_ends_at_the_edge_of_its_delay_search_has_not_located_the_delay():
    """The refit searches ``lags // 8`` samples either side of the model's delay: a fit at that edge
    carries an infinite delay error (one inside it none), and against the floor such a record's delay
    is inconclusive where the same change from an interior fit is a delay increase."""
    h0 = _h()
    span = N // 8
    far = diagnose.foptd_changes(_h(delay=D + (span + 5) * (D > 0)), h0)
    assert far["delay"][0, 0] == pytest.approx(span) and far["delay_stderr"][0, 0] == np.inf
    near = diagnose.foptd_changes(_h(delay=D + 1 * (D > 0)), h0)
    assert np.all(np.isnan(near["delay_stderr"]))
    rng = np.random.default_rng(5)
    null = _floor(rng, 60, 0.02)
    tol = _tolerance()
    sig, stats = _stats(_h())
    d = np.array(stats.delay, dtype=float)
    d[0, 0] = null.mean["delay"][0, 0] + span
    se = np.full(d.shape, np.nan)
    interior = diagnose.diagnose(
        sig, tolerance=tol, null=null, statistics=replace(stats, delay=d, delay_stderr=se)
    )
    assert interior.channels["p11"].delay == "increased"
    se[0, 0] = np.inf
    edge = diagnose.diagnose(
        sig, tolerance=tol, null=null, statistics=replace(stats, delay=d, delay_stderr=se)
    )
    assert edge.channels["p11"].delay == "inconclusive"


def _stats_se(h, noise):
    """``_stats`` with the estimate's standard errors (white coefficient errors of size ``noise``)."""
    sig = diagnose.signatures(h, _h())
    se = np.full(h.shape, noise)
    return sig, diagnose.verdict_statistics(sig, h, diagnose.foptd_changes(h, _h()), _h(), se)


def test_a_record_that_says_less_than_the_floors_is_judged_on_its_own_scatter():
    # the floor measured at coefficient errors 0.003; records with errors 10 times larger (an input
    # held at a bound) scatter 10 times more: against the floor's spread they raise alarms, with the
    # spread widened by their standard errors' ratio they do not, and a large change still shows
    rng = np.random.default_rng(11)
    e, ratio = 0.003, 10.0
    null = diagnose.NullSpread.from_statistics([_stats_se(_estimate(rng, _h(), e), e)[1] for _ in range(40)])
    assert null.stderr_scale == pytest.approx(np.full((2, 2), math.log(e)))
    tol = _tolerance()
    plain = widened = 0
    for _ in range(60):
        sig, stats = _stats_se(_estimate(rng, _h(), ratio * e), ratio * e)
        np.testing.assert_allclose(diagnose.information_factor(stats, null), ratio)
        widened += bool(diagnose.diagnose(sig, tolerance=tol, null=null, statistics=stats).conclusions())
        bare = replace(stats, stderr_scale=None)  # what the floor alone would say
        np.testing.assert_array_equal(diagnose.information_factor(bare, null), 1.0)
        plain += bool(diagnose.diagnose(sig, tolerance=tol, null=null, statistics=bare).conclusions())
    assert plain >= 6 and widened <= 1
    gain = K.copy()
    gain[0, 0] *= 2.0
    sig, stats = _stats_se(_estimate(rng, _h(gain=gain), ratio * e), ratio * e)
    assert (
        diagnose.diagnose(sig, tolerance=tol, null=null, statistics=stats).channels["p11"].gain == "increased"
    )


def test_a_record_that_says_more_keeps_the_floors_spread_and_the_scale_round_trips():
    rng = np.random.default_rng(12)
    e = 0.003
    null = diagnose.NullSpread.from_statistics([_stats_se(_estimate(rng, _h(), e), e)[1] for _ in range(8)])
    sig, stats = _stats_se(_estimate(rng, _h(), e / 4), e / 4)
    np.testing.assert_array_equal(diagnose.information_factor(stats, null), 1.0)
    back = diagnose.NullSpread.from_dict(null.to_dict())
    np.testing.assert_array_equal(back.stderr_scale, null.stderr_scale)
    again = diagnose.VerdictStatistics.from_dict(stats.as_dict())
    np.testing.assert_array_equal(again.stderr_scale, stats.stderr_scale)
    # a floor with a draw that lacks the scale has none, and widens nothing
    mixed = diagnose.NullSpread.from_statistics([*[_stats(_h())[1]] * 5, stats])
    assert mixed.stderr_scale is None
    with pytest.raises(diagnose.DiagnoseError, match=r"stderr: has shape \(60, 2\)"):
        diagnose.verdict_statistics(sig, _h(), None, _h(), np.ones((60, 2)))


def _with_response(stats, channel=(0, 0), **response):
    """``stats`` with a response of 1 everywhere but ``response[name]`` on ``channel``."""
    out = {}
    for name in ("gain", "time_constant", "fitted_time_constant", "delay", "sigma"):
        r = np.ones(K.shape)
        r[channel] = response.get(name, 1.0)
        out[name] = r
    return replace(stats, response=out)


def test_a_statistic_that_moves_with_a_fraction_of_the_change_needs_that_much_more_change():
    """A regularised estimate that shows a tenth of a time-constant change scatters a tenth as much
    too: the floor alone would call the change detectable; the response divides the figure."""
    rng = np.random.default_rng(13)
    null = _floor(rng, 40, 0.003)
    tol = _tolerance()
    sig, stats = _stats(_estimate(rng, _h(), 0.003))
    plain = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=stats).channels["p11"]
    assert plain.time_constant == "unchanged" and plain.gain == "unchanged"
    full = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=_with_response(stats)).channels["p11"]
    assert full.as_dict() == plain.as_dict()  # a full response changes nothing
    tenth = _with_response(stats, time_constant=0.1, fitted_time_constant=0.1, gain=0.0)
    v = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=tenth).channels["p11"]
    assert v.time_constant == "inconclusive" and v.gain == "inconclusive"
    assert v.delay == "unchanged" and v.detectable["delay"] == pytest.approx(plain.detectable["delay"])
    assert v.detectable["time_constant"] > 5 * plain.detectable["time_constant"]


def test_a_move_within_the_tolerance_that_the_estimate_shows_in_part_is_not_called_unchanged():
    """p11's gain 16 % up, shown at half its size (8 %, inside the 10 % tolerance, many spreads out):
    with a response of 1 it is a change within the tolerance, "unchanged"; with the record's response
    of 0.5 it may be 16 %, or a neighbour's change leaking in: inconclusive, and never flagged."""
    rng = np.random.default_rng(14)
    e = 0.002
    null = _floor(rng, 40, e)
    tol = _tolerance()
    gain = K.copy()
    gain[0, 0] *= 1.16
    shown = _h() + 0.5 * (_h(gain=gain) - _h())
    sig, stats = _stats(_estimate(rng, shown, e))
    whole = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=_with_response(stats)).channels["p11"]
    assert whole.gain == "unchanged" and not whole.mismatch
    half = _with_response(stats, gain=0.5)
    v = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=half).channels["p11"]
    assert v.gain == "inconclusive" and not v.mismatch and "in part" in v.reason
    assert v.time_constant == "unchanged" and v.status == diagnose.ChannelStatus.DIAGNOSED
    # a move that, read at full size, stays inside the tolerance is still "unchanged"
    small = _with_response(stats, gain=0.95)
    assert (
        diagnose.diagnose(sig, tolerance=tol, null=null, statistics=small).channels["p11"].gain == "unchanged"
    )
    again = diagnose.VerdictStatistics.from_dict(half.as_dict())
    for name, r in half.response.items():
        np.testing.assert_array_equal(again.response[name], r)
    doc = half.as_dict()
    doc["response"]["eta"] = doc["response"]["gain"]
    with pytest.raises(diagnose.DiagnoseError, match="response names"):
        diagnose.VerdictStatistics.from_dict(doc)


def test_a_channel_nothing_resolves_is_flagged_only_by_a_gain_far_beyond_its_figure():
    rng = np.random.default_rng(15)
    e = 0.003
    null = _floor(rng, 40, e)
    tol = _tolerance()
    out = {}
    for times in (1.0, 1.5, 10.0):
        gain = K.copy()
        gain[0, 1] *= times
        sig, stats = _stats(_estimate(rng, _h(gain=gain), e))
        out[times] = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=stats).channels["p12"]
    for times in (1.0, 1.5):  # within what these data resolve of the weak p12: never flagged
        assert out[times].status == diagnose.ChannelStatus.INCONCLUSIVE and not out[times].mismatch
    far = out[10.0]
    assert far.mismatch and far.gain == "increased" and far.status == diagnose.ChannelStatus.DIAGNOSED
    assert far.time_constant == "inconclusive" and far.delay == "inconclusive"
    # an α that shows a tenth of its own channel's gain change moves by what is not that channel
    blind = _with_response(stats, channel=(0, 1), gain=0.1)
    v = diagnose.diagnose(sig, tolerance=tol, null=null, statistics=blind).channels["p12"]
    assert not v.mismatch and v.status == diagnose.ChannelStatus.INCONCLUSIVE
