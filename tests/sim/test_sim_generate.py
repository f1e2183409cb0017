"""sim.random_plant: reproducible, the requested structure, and one-line errors for impossible specs."""

from __future__ import annotations

import numpy as np
import pytest

from mpm_testbed import sim

SIZES = [(2, 2), (3, 5), (5, 3), (4, 4), (8, 8)]


@pytest.mark.parametrize("shape", SIZES, ids=[f"{a}x{b}" for a, b in SIZES])
def test_structure_is_what_was_asked(shape):
    ny, nu = shape
    p = sim.random_plant(ny, nu, np.random.default_rng(3), weak_share=0.25, absent_share=0.1)
    k = p.model.gain
    assert k.shape == shape
    n = ny * nu
    assert int(p.absent.sum()) == round(0.1 * n) and int(p.weak.sum()) == round(0.25 * n)
    assert np.all((k == 0) == p.absent)
    # the per-sample signal-to-noise ratio, from the model's own Markov parameters
    snr = np.abs(p.model.markov(p.lags)).max(axis=0) * p.input_scale / p.noise_std
    np.testing.assert_allclose(snr, p.snr, rtol=1e-9)
    strong = ~p.weak & ~p.absent
    assert np.all(snr[p.weak] < 1) and np.all(snr[strong] >= 1)
    assert np.all(strong.any(axis=0)) and np.all(strong.any(axis=1))  # every input and output has one
    assert 1 <= np.linalg.cond(k) <= 20 and np.isclose(np.linalg.cond(k), p.condition)
    d = p.model.delay_samples[~p.absent]
    t = p.model.time_constant[~p.absent]
    assert d.min() >= 0 and d.max() <= 8 and t.min() >= 3 and t.max() <= 25
    assert p.prediction_horizon >= (d + 1.5 * t).max() - 1e-9
    assert p.lags >= (d + 3 * t).max() - 1e-9


def test_same_seed_same_plant_other_seed_other_plant():
    a = sim.random_plant(3, 3, 11)
    b = sim.random_plant(3, 3, np.random.default_rng(11))
    c = sim.random_plant(3, 3, 12)
    assert np.array_equal(a.model.gain, b.model.gain) and np.array_equal(a.model.delay, b.model.delay)
    assert np.array_equal(a.disturbance.gain, b.disturbance.gain)
    assert not np.array_equal(a.model.gain, c.model.gain)


@pytest.mark.parametrize("cond", [(1.0, 3.0), (30.0, 80.0)], ids=["easy", "ill"])
def test_condition_range_is_met(cond):
    for seed in range(3):
        p = sim.random_plant(3, 3, seed, condition=cond, absent_share=0.0, weak_share=0.0)
        assert cond[0] <= np.linalg.cond(p.model.gain) <= cond[1]


def test_setpoints_ask_for_the_designed_input_rms():
    # steady inputs K^+ r of setpoints uniform in [-a, a]: their largest RMS is input_scale
    p = sim.random_plant(4, 4, 5)
    rng = np.random.default_rng(0)
    r = rng.uniform(-1, 1, size=(200_000, 4)) * p.setpoint_amplitude
    u = r @ np.linalg.pinv(p.model.gain).T
    assert np.sqrt((u**2).mean(axis=0)).max() == pytest.approx(p.input_scale, rel=0.02)


@pytest.mark.parametrize(
    ("kwargs", "rx"),
    [
        ({"outputs": 0}, r"outputs = 0; give a whole number from 1 to 100"),
        ({"inputs": 101}, r"inputs = 101; give a whole number from 1 to 100"),
        ({"time_constant": (30.0, 3.0)}, r"time_constant = \[30.0, 3.0\]; give finite low <= high"),
        ({"time_constant": (0.0, 3.0)}, r"time_constant = .*low > 0"),
        ({"delay": (0.5, 3)}, r"delay = .*whole samples"),
        ({"weak_snr": (0.5, 2.0)}, r"weak_snr = .*high <= 1"),
        ({"snr": (0.5, 2.0)}, r"snr = .*low >= 1"),
        ({"condition": (0.5, 2.0)}, r"condition = .*low >= 1"),
        ({"weak_share": 1.5}, r"weak_share = 1.5; give a fraction in \[0, 1\)"),
        ({"weak_share": 0.5, "absent_share": 0.4}, r"weak_share \+ absent_share = 0.9 leaves"),
        ({"noise_std": -1.0}, r"noise_std = -1.0; give a finite number > 0"),
        ({"condition": (1000.0, 1001.0), "max_tries": 3}, r"condition = .* no 3x3 plant in 3 draws"),
    ],
    ids=lambda v: next(iter(v)) if isinstance(v, dict) else None,
)
def test_impossible_spec_is_one_line_model_error(kwargs, rx):
    args = {"outputs": 3, "inputs": 3, **kwargs}
    with pytest.raises(sim.ModelError, match=rx) as info:
        sim.random_plant(args.pop("outputs"), args.pop("inputs"), 1, **args)
    assert "\n" not in str(info.value)
