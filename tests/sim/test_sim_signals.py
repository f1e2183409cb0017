"""Setpoint and disturbance signals: shapes, the promised statistics, determinism by seed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from mpm_testbed.sim import SignalError, piecewise_constant, prbs, random_steps, white
from mpm_testbed.sim.signals import as_generator
from mpm_testbed.sim.signals import given as given_signal


def change_points(x: np.ndarray) -> np.ndarray:
    return np.flatnonzero(np.diff(x) != 0) + 1


# ------------------------------------------------------------------------ random steps
@pytest.mark.parametrize(("lo", "hi"), [(1, 1), (5, 5), (10, 40), (30, 90)], ids=str)
def test_random_steps_dwell_and_amplitude(lo, hi):
    amp = np.array([1.0, 0.25, 3.0])
    r = random_steps(2000, amp, (lo, hi), 7)
    assert r.shape == (2000, 3) and r.dtype == float
    for c in range(3):
        assert np.all(np.abs(r[:, c]) <= amp[c])
        cp = change_points(r[:, c])
        assert lo <= cp[0] <= hi and np.all(r[: cp[0], c] == 0.0)  # rest for a first dwell
        holds = np.diff(cp)
        assert np.all((holds >= lo) & (holds <= hi)), holds
        assert 2000 - cp[-1] <= hi  # the last hold is cut by the record's end


def test_random_steps_levels_are_uniform_in_plus_minus_amplitude():
    r = random_steps(40_000, 2.0, (1, 3), np.random.default_rng(3))
    levels = r[change_points(r[:, 0]), 0]
    assert levels.size > 10_000
    assert stats.kstest(levels, stats.uniform(loc=-2.0, scale=4.0).cdf).pvalue > 1e-3


def test_random_steps_scalar_amplitude_with_channels_and_zero_amplitude():
    r = random_steps(100, 0.5, (5, 10), 1, channels=4)
    assert r.shape == (100, 4) and np.all(np.abs(r) <= 0.5)
    assert not np.array_equal(r[:, 0], r[:, 1])  # channels independent
    assert np.all(random_steps(50, 0.0, (2, 4), 1, channels=2) == 0.0)


# ---------------------------------------------------------------------- piecewise list
def test_piecewise_constant_by_hand():
    r = piecewise_constant(8, [(0, [1.0, 0.0]), (3, [1.0, -2.0]), (6, [0.5, 0.5]), (20, [9.0, 9.0])])
    expected = [[1, 0]] * 3 + [[1, -2]] * 3 + [[0.5, 0.5]] * 2
    np.testing.assert_array_equal(r, np.array(expected, dtype=float))
    np.testing.assert_array_equal(piecewise_constant(4, [(2, 1.5)]), [[0.0], [0.0], [1.5], [1.5]])
    np.testing.assert_array_equal(piecewise_constant(3, [(1.0, 2)])[:, 0], [0.0, 2.0, 2.0])
    np.testing.assert_array_equal(
        piecewise_constant(3, [(np.int64(2), 1), (10**400, 5)])[:, 0], [0.0, 0.0, 1.0]
    )


# ------------------------------------------------------------------------------ PRBS
@pytest.mark.parametrize(("order", "clock"), [(3, 1), (5, 3), (7, 2), (9, 1)], ids=str)
def test_prbs_full_period_is_a_maximum_length_sequence(order, clock):
    period = 2**order - 1
    amp = 0.7
    r = prbs(period * clock, amp, clock, 11)
    assert r.shape == (period * clock, 1)
    assert set(np.unique(r).tolist()) == {-amp, amp}
    held = r[:, 0].reshape(period, clock)
    assert np.all(held == held[:, :1])  # each bit held exactly ``clock`` samples
    b = held[:, 0] / amp
    assert b.sum() == 1.0  # 2^(n-1) ones and 2^(n-1) - 1 minus-ones
    acf = np.array([b @ np.roll(b, s) for s in range(period)])
    assert acf[0] == period and np.all(acf[1:] == -1.0)  # two-valued: the m-sequence signature
    # every nonzero ``order``-bit pattern appears exactly once per period
    windows = {tuple(np.roll(b, -s)[:order]) for s in range(period)}
    assert len(windows) == period and tuple([-1.0] * order) not in windows


@pytest.mark.parametrize(
    ("n", "clock"), [(1000, 4), (512, 2), (255, 1), (256, 1), (7, 1), (8, 1), (9, 3)], ids=str
)
def test_prbs_does_not_repeat_within_the_record(n, clock):
    r = prbs(n, 1.0, clock, 5)  # e.g. 250 bits need an 8-bit register (period 255), 256 bits a 9-bit one
    b = r[::clock, 0]
    order = math.ceil(math.log2(b.size + 1))
    windows = [tuple(b[s : s + order]) for s in range(b.size - order + 1)]
    assert len(set(windows)) == len(windows)


def test_prbs_power_of_two_bit_count_does_not_wrap():
    # 256 bits from a period-255 sequence would repeat its first bit as its last, for every seed
    wraps = [prbs(256, 1.0, 1, seed)[255, 0] == prbs(256, 1.0, 1, seed)[0, 0] for seed in range(24)]
    assert not all(wraps)


@pytest.mark.parametrize("channels", [2, 3, 4, 7], ids=str)
def test_prbs_channels_are_distinct_shifts_and_nearly_uncorrelated(channels):
    period = 2**5 - 1
    r = prbs(period, [1.0] * channels, 1, 0)
    for c1 in range(channels):
        for c2 in range(c1 + 1, channels):
            assert r[:, c1] @ r[:, c2] == -1.0  # different shifts of one m-sequence over a period


def test_prbs_more_channels_than_bits_still_get_distinct_shifts():
    for seed in range(20):
        r = prbs(7 * 3, 1.0, 3, seed, channels=5)[::3]  # 7 bits but 5 channels
        assert len({tuple(r[:, c]) for c in range(5)}) == 5
        r = prbs(2, 1.0, 1, seed, channels=4)  # 2 bits, 4 channels: the register grows to fit them
        assert r.shape == (2, 4)


# ----------------------------------------------------------------------------- white
def test_white_std_per_channel():
    std = np.array([0.032, 1.0, 0.0])
    v = white(40_000, std, np.random.default_rng(9))
    assert v.shape == (40_000, 3)
    np.testing.assert_allclose(v[:, :2].std(axis=0), std[:2], rtol=0.02)
    assert np.all(np.abs(v[:, :2].mean(axis=0)) < 4 * std[:2] / math.sqrt(40_000))
    assert np.all(v[:, 2] == 0.0)
    assert stats.kstest(v[:, 0] / 0.032, "norm").pvalue > 1e-3
    lag1 = np.corrcoef(v[1:, 1], v[:-1, 1])[0, 1]
    assert abs(lag1) < 4 / math.sqrt(40_000)
    assert abs(np.corrcoef(v[:, 0], v[:, 1])[0, 1]) < 4 / math.sqrt(40_000)
    assert white(5, 0.1, 1, channels=2).shape == (5, 2)


# ----------------------------------------------------------------------- determinism
GENERATORS = [
    ("random_steps", lambda rng: random_steps(300, [1.0, 2.0], (5, 20), rng)),
    ("prbs", lambda rng: prbs(300, [1.0, 2.0], 3, rng)),
    ("white", lambda rng: white(300, [0.1, 0.2], rng)),
]


@pytest.mark.parametrize("make", [g[1] for g in GENERATORS], ids=[g[0] for g in GENERATORS])
def test_same_seed_same_signal_different_seed_different_signal(make):
    a, b = make(42), make(42)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, make(np.random.default_rng(42)))
    assert not np.array_equal(a, make(43))


def test_generator_is_used_not_copied():
    g = np.random.default_rng(0)
    a = white(10, 1.0, g)
    b = white(10, 1.0, g)  # the stream moves on
    assert not np.array_equal(a, b)
    assert as_generator(g) is g


def test_given_copies_and_checks():
    x = np.arange(6.0).reshape(3, 2)
    y = given_signal("disturbance", x, 2, 3)
    y[0, 0] = 99.0
    assert x[0, 0] == 0.0
    with pytest.raises(SignalError, match=r"^disturbance: has 2 channels, expected 1"):
        given_signal("disturbance", x, 1, 3)
    with pytest.raises(SignalError, match=r"^disturbance: has 3 samples, expected 4"):
        given_signal("disturbance", x, 2, 4)
    with pytest.raises(SignalError, match=r"^disturbance: not a numeric array"):
        given_signal("disturbance", [["a", "b"]], 2, 1)


def test_signals_do_not_mutate_parameter_arrays():
    amp = np.array([1.0, 2.0])
    dwell = [3, 5]
    random_steps(50, amp, dwell, 0)
    prbs(50, amp, 2, 0)
    white(50, amp, 0)
    steps = [(0, np.array([1.0, 2.0]))]
    piecewise_constant(5, steps)
    assert amp.tolist() == [1.0, 2.0] and dwell == [3, 5] and steps[0][1].tolist() == [1.0, 2.0]


# ------------------------------------------------------------------------------ errors
BAD = [
    ("n_zero", lambda: white(0, 1.0, 0), r"^n_samples = 0; it must be a whole number >= 1"),
    ("n_float", lambda: prbs(10.0, 1.0, 1, 0), r"^n_samples = 10.0; it must be a whole number >= 1"),
    ("n_bool", lambda: random_steps(True, 1.0, (1, 2), 0), r"^n_samples = True; it must be a whole number"),
    (
        "channels_zero",
        lambda: white(10, 1.0, 0, channels=0),
        r"^channels = 0; it must be a whole number >= 1",
    ),
    ("channels_neg", lambda: random_steps(10, 1.0, (1, 2), 0, channels=-1), r"^channels = -1; it must be"),
    ("channels_float", lambda: prbs(10, 1.0, 1, 0, channels=2.0), r"^channels = 2.0; it must be a whole"),
    (
        "amp_count",
        lambda: random_steps(10, [1.0, 2.0], (1, 2), 0, channels=3),
        r"^amplitude: expected a number or a list of 3 numbers, got shape \(2,\)",
    ),
    ("amp_negative", lambda: prbs(10, [-1.0], 1, 0), r"^amplitude: must be >= 0, got \[-1.0\]"),
    ("amp_nan", lambda: random_steps(10, np.nan, (1, 2), 0), r"^amplitude: must be finite, got \[nan\]"),
    (
        "amp_text",
        lambda: prbs(10, "big", 1, 0),
        r"^amplitude: expected a number or a list of 1 numbers, got 'big'",
    ),
    ("std_negative", lambda: white(10, [0.1, -0.1], 0), r"^std: must be >= 0, got \[0.1, -0.1\]"),
    (
        "dwell_zero",
        lambda: random_steps(10, 1.0, (0, 3), 0),
        r"^dwell = \(0, 3\); give \[min, max\] whole samples",
    ),
    ("dwell_order", lambda: random_steps(10, 1.0, (5, 3), 0), r"^dwell = \(5, 3\); give \[min, max\]"),
    ("dwell_frac", lambda: random_steps(10, 1.0, (1.5, 3), 0), r"^dwell = \(1.5, 3\); give \[min, max\]"),
    ("dwell_three", lambda: random_steps(10, 1.0, (1, 2, 3), 0), r"^dwell = \(1, 2, 3\); give"),
    ("dwell_string", lambda: random_steps(10, 1.0, "12", 0), r"^dwell = '12'; give \[min, max\]"),
    ("dwell_scalar", lambda: random_steps(10, 1.0, 5, 0), r"^dwell = 5; give \[min, max\]"),
    (
        "rng_none",
        lambda: white(10, 1.0, None),
        r"^rng: expected a numpy.random.Generator or a seed >= 0, got None",
    ),
    (
        "rng_negative",
        lambda: white(10, 1.0, -1),
        r"^rng: expected a numpy.random.Generator or a seed >= 0, got -1",
    ),
    (
        "rng_legacy",
        lambda: white(10, 1.0, np.random.RandomState(0)),
        r"^rng: expected a numpy.random.Generator",
    ),
    ("clock_zero", lambda: prbs(10, 1.0, 0, 0), r"^clock = 0; it must be a whole number of samples >= 1"),
    ("clock_float", lambda: prbs(10, 1.0, 2.5, 0), r"^clock = 2.5; it must be a whole number of samples"),
    (
        "steps_empty",
        lambda: piecewise_constant(10, []),
        r"^steps: give at least one \[start_sample, values\] pair",
    ),
    (
        "steps_not_pairs",
        lambda: piecewise_constant(10, [1, 2]),
        r"^steps: expected a list of \[start_sample, values\]",
    ),
    ("steps_values_text", lambda: piecewise_constant(10, [(0, "x")]), r"^steps: expected a list of"),
    (
        "steps_order",
        lambda: piecewise_constant(10, [(0, 1.0), (5, 2.0), (5, 3.0)]),
        r"^steps\[2\]: start sample 5 must be a whole number >= 0, after the previous start",
    ),
    ("steps_negative", lambda: piecewise_constant(10, [(-1, 1.0)]), r"^steps\[0\]: start sample -1 must be"),
    (
        "steps_frac",
        lambda: piecewise_constant(10, [(0, 1.0), (2.5, 1.0)]),
        r"^steps\[1\]: start sample 2.5 must",
    ),
    ("steps_none", lambda: piecewise_constant(10, [(None, 1.0)]), r"^steps\[0\]: start sample None must"),
    ("steps_str", lambda: piecewise_constant(10, [("3", 1.0)]), r"^steps\[0\]: start sample '3' must"),
    ("steps_bool", lambda: piecewise_constant(10, [(True, 1.0)]), r"^steps\[0\]: start sample True must"),
    ("steps_inf", lambda: piecewise_constant(10, [(np.inf, 1.0)]), r"^steps\[0\]: start sample inf must"),
    ("steps_huge_value", lambda: piecewise_constant(10, [(0, 10**400)]), r"^steps: expected a list of"),
    ("dwell_inf", lambda: random_steps(10, 1.0, (1, np.inf), 0), r"^dwell = \(1, inf\); give \[min, max\]"),
    ("std_huge", lambda: white(10, 10**400, 0), r"^std: expected a number or a list of 1 numbers, got 1000"),
    (
        "steps_width",
        lambda: piecewise_constant(10, [(0, [1.0, 2.0]), (3, [1.0])]),
        r"^steps\[1\]: expected 2 finite values, got \[1.0\]",
    ),
    ("steps_nan", lambda: piecewise_constant(10, [(0, [np.nan])]), r"^steps\[0\]: expected 1 finite values"),
]


@pytest.mark.parametrize(("call", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_signal_validation(call, message):
    with pytest.raises(SignalError, match=message) as err:
        call()
    assert isinstance(err.value, ValueError) and "\n" not in str(err.value)
