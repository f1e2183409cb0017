"""Signatures η, σ, α, β and the first-lag rule (paper Sections 4.1-4.2).

Oracles: the independently computed noise-free signatures of Tables 1-8
(``data/signatures_noise_free.json``), closed forms (pure gain change: α = g,
β = 0, η = |g|; delay shift = σ), ``numpy.polyfit`` as a second fit, and
Monte Carlo hit rates of the λ rule on noisy exact Markov parameters.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from plants import foptd_channels, two_by_two, wood_berry
from scipy.ndimage import gaussian_filter1d

from mpm_testbed.diagnose import DiagnoseError, LagRule, Signatures, first_nonzero_lag, signatures

DATA = Path(__file__).parents[1] / "data"
PAPER = json.loads((DATA / "paper_tables.json").read_text())
NOISE_FREE = json.loads((DATA / "signatures_noise_free.json").read_text())


def table_plant(table: str):
    mm = PAPER["tables"][table]["mismatch"]
    return wood_berry().perturbed(**{k: np.reshape(v, (2, 2)) for k, v in mm.items()})


# ----------------------------------------------------------------- noise-free golden data
CASES = [(n, t) for n in NOISE_FREE["N"] for t in NOISE_FREE["N"][n]]


@pytest.mark.parametrize(("lags", "table"), CASES, ids=[f"N{n}-table{t}" for n, t in CASES])
def test_noise_free_signatures_of_tables_1_to_8(lags, table):
    """Window κ+1 = N - ζ + 1 with 1-based λ (the JSON's N - max(λ0, λ) counts λ from 0)."""
    n = int(lags)
    s = signatures(table_plant(table).markov(n), wood_berry().markov(n))
    for ch, ref in NOISE_FREE["N"][lags][table].items():
        i, j = wood_berry().channel_index(ch)
        assert s.sigma[i, j] == ref["sigma"]
        for key in ("eta", "alpha", "beta"):
            assert getattr(s, key)[i, j] == pytest.approx(ref[key], abs=1e-6), (ch, key)


def test_window_length_convention_one_lag_shorter_does_not_reproduce():
    """κ+1 = N - ζ (1-based λ) misses the golden values by ~1e-3: the test above can tell."""
    n = 60
    h, h0 = table_plant("3").markov(n)[:, 0, 1], wood_berry().markov(n)[:, 0, 1]
    lam0 = lam = 4  # p12: delay 3 samples
    width = n - max(lam, lam0)
    slope, _ = np.polyfit(h0[lam0 - 1 : lam0 - 1 + width], h[lam - 1 : lam - 1 + width], 1)
    ref = NOISE_FREE["N"]["60"]["3"]["p12"]["alpha"]
    assert abs(slope - 1 - ref) > 1e-4


def test_lags_and_metadata_recorded():
    m = wood_berry()
    s = signatures(m.markov(40), m.markov(40))
    np.testing.assert_array_equal(s.lam0, m.delay_samples + 1)
    np.testing.assert_array_equal(s.lam, s.lam0)
    assert s.lags == 40 and s.lag_rule == LagRule()
    np.testing.assert_allclose(s.h0_peak, np.abs(m.markov(40)).max(axis=0))
    assert s.channels == ["p11", "p12", "p21", "p22"]


def test_fit_agrees_with_polyfit_on_a_delay_and_time_constant_change():
    m = wood_berry()
    n = 50
    p = m.perturbed(time_constant=[[0.3, -0.2], [0.1, 0.4]], delay_samples=[[2, 0], [-3, 1]], gain=0.15)
    h, h0 = p.markov(n), m.markov(n)
    s = signatures(h, h0)
    for i in range(2):
        for j in range(2):
            lam0 = int(m.delay_samples[i, j]) + 1
            lam = int(p.delay_samples[i, j]) + 1
            width = n - max(lam, lam0) + 1
            slope, icpt = np.polyfit(
                h0[lam0 - 1 : lam0 - 1 + width, i, j], h[lam - 1 : lam - 1 + width, i, j], 1
            )
            assert s.alpha[i, j] == pytest.approx(slope - 1, abs=1e-10)
            assert s.beta[i, j] == pytest.approx(icpt, abs=1e-10)
            assert s.sigma[i, j] == lam - lam0
            eta = np.sum(np.abs(h[:, i, j] - h0[:, i, j])) / np.sum(np.abs(h0[:, i, j]))
            assert s.eta[i, j] == pytest.approx(eta, rel=1e-12)


def test_inputs_are_not_mutated():
    m = wood_berry()
    h0 = m.markov(30)
    h = m.perturbed(gain=0.2).markov(30)
    h0c, hc = h0.copy(), h.copy()
    signatures(h, h0, noise_level=np.full(h.shape, 0.01))
    np.testing.assert_array_equal(h0, h0c)
    np.testing.assert_array_equal(h, hc)


# ----------------------------------------------------------------- hypothesis invariants
@settings(max_examples=60, deadline=None)
@given(
    h0=arrays(float, st.integers(3, 30), elements=st.floats(-5, 5, allow_subnormal=False)),
    delta=arrays(float, 30, elements=st.one_of(st.just(0.0), st.floats(-5, 5, allow_subnormal=False))),
)
def test_eta_nonnegative_and_zero_iff_no_mismatch(h0, delta):
    if not np.any(h0 != 0):
        h0 = h0.copy()
        h0[0] = 1.0
    h = h0 + delta[: h0.size]
    # a trailing zero keeps both onsets before lag N, so the aligned window has >= 2 lags
    h0, h = np.append(h0, 0.0), np.append(h, 0.0)
    s = signatures(h[:, None, None], h0[:, None, None])
    eta = s.eta[0, 0]
    assert eta >= 0
    assert (eta == 0) == bool(np.all(h == h0))


@settings(max_examples=60, deadline=None)
@given(model=foptd_channels(), g=st.floats(-0.9, 3.0).filter(lambda g: abs(g) > 1e-3))
def test_pure_gain_change_gives_exact_alpha_and_zero_beta(model, g):
    n = int(model.delay_samples[0, 0]) + 20
    s = signatures(model.perturbed(gain=g).markov(n), model.markov(n))
    assert s.sigma[0, 0] == 0
    assert s.alpha[0, 0] == pytest.approx(g, abs=1e-9)
    assert s.beta[0, 0] / s.h0_peak[0, 0] == pytest.approx(0.0, abs=1e-9)
    assert s.eta[0, 0] == pytest.approx(abs(g), rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    model=foptd_channels(),
    shift=st.integers(-8, 6),
    g=st.floats(-0.5, 1.0),
    tc=st.floats(-0.5, 1.0),
)
def test_sigma_equals_the_delay_shift(model, shift, g, tc):
    d = int(model.delay_samples[0, 0])
    shift = max(shift, -d)
    n = d + max(shift, 0) + 15
    s = signatures(model.perturbed(gain=g, time_constant=tc, delay_samples=shift).markov(n), model.markov(n))
    assert s.sigma[0, 0] == shift
    assert s.lam0[0, 0] == d + 1


# ----------------------------------------------------------------- the λ rule under noise
def _hit_rate(rel_noise, *, draws=500, blur=0.0, with_se=False, seed=0):
    """Share of draws whose λ equals the true θ + 1, per Wood-Berry channel."""
    rng = np.random.default_rng(seed)
    m = wood_berry()
    n = 80
    h0 = m.markov(n)
    peak = np.abs(h0).max(axis=0)
    rates = []
    for i in range(2):
        for j in range(2):
            s = rel_noise * peak[i, j]
            e = rng.normal(0.0, s, (n, draws))
            base = h0[:, i, j]
            if blur:
                # a smooth, kernel-regularised-like estimate: blurred response, coloured error of std s
                base = gaussian_filter1d(base, blur, mode="constant")
                e = gaussian_filter1d(e, blur, axis=0, mode="constant") * np.sqrt(2 * np.sqrt(np.pi) * blur)
            h = (base[:, None] + e)[:, None, :]
            se = np.full(h.shape, s) if with_se else None
            lam = first_nonzero_lag(h, noise_level=se)[0]
            rates.append(np.mean(lam == m.delay_samples[i, j] + 1))
    return np.array(rates)


@pytest.mark.parametrize(
    ("rel_noise", "blur", "with_se"),
    [(0.05, 0.0, False), (0.10, 0.0, False), (0.10, 0.0, True), (0.05, 1.0, False), (0.05, 0.5, True)],
    ids=["white5%", "white10%", "white10%-se", "smooth5%", "smooth5%-se"],
)
def test_lag_rule_finds_the_true_onset_at_realistic_noise(rel_noise, blur, with_se):
    """Noise std as a share of each channel's peak |h|; the paper's estimates are at ~2-4 %."""
    assert np.all(_hit_rate(rel_noise, blur=blur, with_se=with_se) >= 0.99)


def test_lag_rule_degrades_gracefully_near_its_limit():
    """At 25 % white noise the rule still finds the onset in most draws (measured ~0.8-0.93)."""
    rates = _hit_rate(0.25, draws=400, seed=3)
    assert np.all(rates > 0.6)
    assert np.all(rates < 0.99)  # it is a limit: the test would notice a rule that got lucky


def test_lag_rule_peak_fraction_and_noise_multiple():
    h = np.array([0.0, 0.3, 1.0, 0.95, 0.9])[:, None, None]
    assert first_nonzero_lag(h).item() == 3
    assert first_nonzero_lag(h, rule=LagRule(peak_fraction=0.25)).item() == 2
    se = np.full(h.shape, 0.2)  # 0.3 is within 3 s.e. of 0, 1.0 is not
    assert first_nonzero_lag(h, noise_level=se, rule=LagRule(peak_fraction=0.1)).item() == 3
    assert first_nonzero_lag(np.zeros((4, 1, 1))).item() == 0
    assert first_nonzero_lag(h, noise_level=np.full(h.shape, 10.0)).item() == 0


def test_estimate_without_a_detectable_onset_keeps_lambda0():
    m = wood_berry()
    h0 = m.markov(40)
    s = signatures(np.zeros_like(h0), h0)
    np.testing.assert_array_equal(s.sigma, 0)
    np.testing.assert_allclose(s.eta, 1.0)
    np.testing.assert_allclose(s.alpha, -1.0)


def test_absent_model_channel_gets_nan_signatures():
    m = two_by_two(with_zero=True)  # p21 has gain 0
    s = signatures(m.perturbed(gain=0.1).markov(30), m.markov(30))
    assert not s.present[1, 0] and s.present.sum() == 3
    assert np.isnan(s.eta[1, 0]) and np.isnan(s.alpha[1, 0]) and np.isnan(s.beta[1, 0])
    assert s.sigma[1, 0] == 0 and s.h0_peak[1, 0] == 0
    assert s.alpha[0, 0] == pytest.approx(0.1)


# ----------------------------------------------------------------- raw values and errors
def test_signatures_from_raw_values():
    t = PAPER["tables"]["2"]
    s = Signatures(
        eta=np.reshape(t["eta"], (2, 2)),
        sigma=np.reshape(t["sigma"], (2, 2)),
        alpha=np.reshape(t["alpha"], (2, 2)),
        beta=np.reshape(t["beta"], (2, 2)),
        h0_peak=[[1.0, 2.0], [0.5, 0.25]],
    )
    assert s.shape == (2, 2) and s.sigma.dtype.kind == "i" and s.lam is None
    np.testing.assert_array_equal(s.beta, np.reshape(t["beta"], (2, 2)))
    with pytest.raises(ValueError, match="read-only"):
        s.eta[0, 0] = 1.0


def _sig(**kw):
    base = dict(eta=[[0.1]], sigma=[[0]], alpha=[[0.0]], beta=[[0.0]], h0_peak=[[1.0]])
    base.update(kw)
    return Signatures(**base)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"eta": [[np.nan]]}, r"eta of p11 is nan; it must be finite"),
        ({"alpha": [[0.1, 0.2]]}, r"alpha: has shape \(1, 2\), expected \(1, 1\)"),
        ({"sigma": [[0.5]]}, r"sigma of p11 is 0.5; it must be a whole number of lags"),
        ({"h0_peak": [[-1.0]]}, r"h0_peak of p11 is -1.0; it must be >= 0"),
        ({"eta": [[-0.1]]}, r"eta of p11 is -0.1; η of Eq. \(18\) is >= 0"),
        ({"beta": [[np.inf]]}, r"beta of p11 is inf; it must be finite"),
        ({"beta": "x"}, r"beta: expected a numeric \(outputs, inputs\) matrix"),
        ({"h0_peak": [1.0]}, r"h0_peak: expected an \(outputs, inputs\) matrix, got shape \(1,\)"),
        ({"lags": 1}, r"lags = 1; it must be a whole number >= 2"),
        ({"lag_rule": 0.5}, r"lag_rule: expected a LagRule"),
    ],
    ids=["nan", "shape", "sigma", "peak", "eta<0", "inf", "text", "1d", "lags", "rule"],
)
def test_signatures_reject_bad_values(kw, match):
    with pytest.raises(DiagnoseError, match=match):
        _sig(**kw)


def test_signatures_function_errors():
    h0 = wood_berry().markov(20)
    with pytest.raises(DiagnoseError, match=r"h: has shape \(19, 2, 2\), expected \(20, 2, 2\) to match h0"):
        signatures(h0[:19], h0)
    bad = h0.copy()
    bad[3, 1, 0] = np.nan
    with pytest.raises(DiagnoseError, match=r"h\[3\] of p21 is nan; all entries must be finite"):
        signatures(bad, h0)
    with pytest.raises(
        DiagnoseError, match=r"h0: expected a \(lags, outputs, inputs\) array, got shape \(20,\)"
    ):
        signatures(h0[:, 0, 0], h0[:, 0, 0])
    with pytest.raises(DiagnoseError, match=r"noise_level\[0\] of p11 is -1.0; standard errors must be >= 0"):
        signatures(h0, h0, noise_level=-np.ones(h0.shape))
    with pytest.raises(DiagnoseError, match=r"noise_level: has shape \(20, 1, 1\)"):
        signatures(h0, h0, noise_level=np.ones((20, 1, 1)))
    late = np.zeros((5, 1, 1))
    late[-1] = 1.0
    with pytest.raises(DiagnoseError, match=r"p11: the aligned window has 1 lag \(λ = 5, λ0 = 5, N = 5\)"):
        signatures(late, late)
    with pytest.raises(DiagnoseError, match=r"rule: expected a LagRule"):
        first_nonzero_lag(h0, rule="half")


def test_an_estimate_whose_only_coefficient_is_the_last_lag_shows_no_onset():
    """Its onset leaves no window to align (a weak channel's noise on a large plant's record): the
    channel gets λ = λ0, as an all-zero estimate does, instead of the run failing."""
    h0 = np.zeros((20, 1, 1))
    h0[3:, 0, 0] = 0.5 ** np.arange(17)
    late = np.zeros_like(h0)
    late[-1] = 0.2
    sig = signatures(late, h0)
    assert sig.sigma[0, 0] == 0 and sig.lam[0, 0] == sig.lam0[0, 0] == 4
    zero = signatures(np.zeros_like(h0), h0)
    assert sig.alpha[0, 0] == pytest.approx(zero.alpha[0, 0], abs=0.2)
    assert np.isfinite(sig.eta[0, 0]) and np.isfinite(sig.beta[0, 0])


def test_diagnose_depends_on_arrays_only():
    """Dependencies point one way: diagnose must not import sim, mpc or identify."""
    import subprocess
    import sys

    code = (
        "import sys, mpm_testbed.diagnose; "
        "others = {f'mpm_testbed.{m}' for m in ('sim', 'mpc', 'identify', 'scenarios')}; "
        "print(sorted(others & set(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
