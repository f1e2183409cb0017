"""identify: exact recovery on noise-free open-loop FIR data, numerics against independent oracles,
and every user-facing error.

Closed-loop consistency lives in ``test_identify_closed_loop.py``.
"""

from __future__ import annotations

import numpy as np
import pytest
from records import FIR_LAGS as LAGS
from records import convolve, fir_record

from mpm_testbed import identify
from mpm_testbed.identify import (
    METHODS,
    IdentifyError,
    InsufficientExcitation,
    MarkovEstimate,
    check_excitation,
    estimate,
    kernel,
    subspace,
    varx,
)


@pytest.mark.parametrize(
    ("fn", "tol", "kw"),
    [
        (subspace, 1e-6, {}),
        (subspace, 1e-6, {"readout": "column"}),
        (varx, 1e-6, {}),
        # kernel: the TC/DC prior biases the estimate by O(σ²/signal); with σ² -> its floor the
        # bias is far below this tolerance, which states it.
        (kernel, 1e-4, {"structure": "varx", "kernel": "tc"}),
        (kernel, 1e-4, {"structure": "fir", "kernel": "tc"}),
        (kernel, 1e-4, {}),
        (kernel, 1e-4, {"structure": "varx", "kernel": "dc"}),
        (kernel, 1e-4, {"route": "per_output"}),
    ],
    ids=[
        "subspace-diag",
        "subspace-col",
        "varx",
        "kernel-varx",
        "kernel-fir",
        "kernel-fir-dc (default)",
        "kernel-varx-dc",
        "kernel-fir-dc per output",
    ],
)
def test_noise_free_fir_recovered(fn, tol, kw):
    u, _, y, h = fir_record()
    est = fn(u, u, y, lags=LAGS, **kw)
    assert isinstance(est, MarkovEstimate)
    assert est.h.shape == (LAGS, 2, 2)
    np.testing.assert_allclose(est.h, h, atol=tol)
    assert est.n_samples == 600 and est.settings["lags"] == LAGS and est.elapsed > 0


# the estimators that need nothing but the data (foptd refits a given structure: its own tests)
STRUCTURE_FREE = {k: v for k, v in METHODS.items() if k != "foptd"}


@pytest.mark.parametrize("method", sorted(STRUCTURE_FREE))
def test_measured_disturbance_is_a_channel(method):
    u, m, y, h = fir_record(nm=1, seed=3)
    est = estimate(method, u, u, y, lags=LAGS, measured=m, measured_names=["F"])
    assert est.h.shape == (LAGS, 2, 3)
    assert est.input_names == ("u1", "u2", "F")
    np.testing.assert_allclose(est.h, h, atol=1e-4)


def test_lags_longer_than_the_fir_give_zeros():
    u, _, y, h = fir_record()
    est = varx(u, u, y, lags=LAGS + 5)
    np.testing.assert_allclose(est.h[:LAGS], h, atol=1e-6)
    np.testing.assert_allclose(est.h[LAGS:], 0.0, atol=1e-6)


def test_caller_arrays_untouched():
    u, _, y, _ = fir_record()
    u0, y0 = u.copy(), y.copy()
    for fn in STRUCTURE_FREE.values():
        fn(u, u, y, lags=LAGS)
    np.testing.assert_array_equal(u, u0)
    np.testing.assert_array_equal(y, y0)


def test_estimate_resolves_names_and_module_paths():
    u, _, y, h = fir_record()
    est = estimate("mpm_testbed.identify.varx:varx", u, u, y, lags=LAGS)
    np.testing.assert_allclose(est.h, h, atol=1e-6)
    assert identify.resolve("kernel") is kernel
    with pytest.raises(IdentifyError, match=r"method = 'pem'; use one of subspace, varx, kernel"):
        estimate("pem", u, u, y)
    with pytest.raises(IdentifyError, match=r"method = 'nowhere.mod:fn' cannot be loaded"):
        estimate("nowhere.mod:fn", u, u, y)
    with pytest.raises(IdentifyError, match=r"returned int, expected a MarkovEstimate"):
        estimate("test_identify:not_an_estimator", u, u, y)


def not_an_estimator(r, u, y, **kw):
    return 0


# ------------------------------------------------------------------------ saturation
def test_saturation_share_and_warning():
    u, _, y, _ = fir_record()
    uc = np.clip(u, -1.5, 1.5)
    y = convolve(fir_record()[3], uc)
    share = float(np.mean(np.any(np.abs(uc) >= 1.5, axis=1)))
    est = varx(uc, uc, y, lags=LAGS, u_limits=([-1.5, -1.5], [1.5, 1.5]))
    assert est.saturation == pytest.approx(share)
    assert share > 0.05 and "inputs at a bound in" in est.warnings[0]
    quiet = varx(uc, uc, y, lags=LAGS, u_limits=([-1.5, None], [1.5, None]), saturation_warn_share=0.5)
    assert quiet.warnings == () and quiet.saturation < share
    assert varx(uc, uc, y, lags=LAGS).saturation is None


# ------------------------------------------------------------------------ user errors
@pytest.fixture
def rec():
    u, _, y, _ = fir_record()
    return u, u, y


@pytest.mark.parametrize("fn", list(METHODS.values()), ids=list(METHODS))
def test_shape_errors(fn, rec):
    r, u, y = rec
    with pytest.raises(IdentifyError, match=r"r: has 599 samples but y has 600"):
        fn(r[1:], u, y, lags=LAGS)
    with pytest.raises(
        IdentifyError, match=r"u: expected a \(samples, channels\) array, got shape \(600, 2, 1\)"
    ):
        fn(r, u[:, :, None], y, lags=LAGS)
    with pytest.raises(IdentifyError, match=r"r: 1 setpoints cannot instrument 2 inputs"):
        fn(r[:, :1], u, y, lags=LAGS)
    with pytest.raises(IdentifyError, match=r"lags = 0; it must be a whole number >= 1"):
        fn(r, u, y, lags=0)


@pytest.mark.parametrize("fn", list(METHODS.values()), ids=list(METHODS))
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_data(fn, rec, bad):
    r, u, y = rec
    y = y.copy()
    y[17, 1] = bad
    with pytest.raises(IdentifyError, match=rf"y: {bad} at sample 17, channel 1; remove or interpolate"):
        fn(r, u, y, lags=LAGS)


@pytest.mark.parametrize("fn", list(METHODS.values()), ids=list(METHODS))
def test_unknown_option(fn, rec):
    with pytest.raises(IdentifyError, match=r"unknown option 'horizon'; valid options are"):
        fn(*rec, lags=LAGS, horizon=3)


def test_bad_option_values(rec):
    with pytest.raises(IdentifyError, match=r"readout = 'mean'; use 'diagonal' or 'column'"):
        subspace(*rec, lags=LAGS, readout="mean")
    with pytest.raises(IdentifyError, match=r"criterion = 'hqc'; use 'bic' or 'aic'"):
        varx(*rec, lags=LAGS, criterion="hqc")
    with pytest.raises(IdentifyError, match=r"varx: order = 0; it must be a whole number >= 1"):
        varx(*rec, lags=LAGS, order=0)
    with pytest.raises(IdentifyError, match=r"structure = 'oe'; use 'fir' or 'varx'"):
        kernel(*rec, lags=LAGS, structure="oe")
    with pytest.raises(IdentifyError, match=r"kernel: kernel = 'ss'; use 'tc' or 'dc'"):
        kernel(*rec, lags=LAGS, kernel="ss")
    with pytest.raises(IdentifyError, match=r"kernel: lead = -1; it must be a whole number >= 0"):
        kernel(*rec, lags=LAGS, structure="fir", lead=-1)
    with pytest.raises(IdentifyError, match=r"u_limits: need u_min <= u_max per input"):
        varx(*rec, lags=LAGS, u_limits=([1, 1], [0, 0]))
    with pytest.raises(IdentifyError, match=r"output_names: expected 2 non-empty strings"):
        varx(*rec, lags=LAGS, output_names=["yT"])


@pytest.mark.parametrize("fn", list(METHODS.values()), ids=list(METHODS))
def test_too_short_record(fn, rec):
    r, u, y = (x[:15] for x in rec)
    with pytest.raises(InsufficientExcitation, match=r"y: 15 samples are too few for lags = 8; at least 18"):
        fn(r, u, y, lags=LAGS)


def test_too_short_for_the_horizons(rec):
    r, u, y = (x[:60] for x in rec)
    with pytest.raises(
        InsufficientExcitation, match=r"subspace: 60 samples are too few for past = 8, future = 9"
    ):
        subspace(r, u, y, lags=LAGS, past=8)
    with pytest.raises(
        InsufficientExcitation, match=r"kernel: order = 20 needs more than 100 samples, got 60"
    ):
        kernel(r, u, y, lags=LAGS, structure="varx")
    with pytest.raises(
        InsufficientExcitation,
        match=r"kernel: 25 samples are too few for a VARX prewhitening stage",
    ):
        kernel(r[:25], u[:25], y[:25], lags=LAGS)


@pytest.mark.parametrize("fn", list(METHODS.values()), ids=list(METHODS))
def test_no_excitation(fn, rec):
    r, u, y = rec
    n = y.shape[0]
    steps = np.zeros((n, 2))
    steps[:, 0] = r[:, 0]
    steps[200:, 1] = 1.0
    steps[400:, 1] = -1.0
    with pytest.raises(
        InsufficientExcitation, match=r"r: setpoint yB changes 2 times in 600 samples; at least 5 needed"
    ):
        fn(steps, u, y, lags=LAGS, output_names=["yT", "yB"])
    flat = u.copy()
    flat[:, 1] = 0.3
    with pytest.raises(InsufficientExcitation, match=r"u: u2 is constant over 600 samples"):
        fn(r, flat, y, lags=LAGS)
    with pytest.raises(InsufficientExcitation, match=r"measured: F is constant over 600 samples"):
        fn(r, u, y, lags=LAGS, measured=np.ones((n, 1)), measured_names=["F"])


def test_check_excitation_report_and_rank_failure(rec):
    r, u, y = rec
    rep = check_excitation(r, u, y, lags=LAGS)
    assert rep["n_samples"] == 600 and min(rep["setpoint_changes"]) > 500
    # u2 an exact copy of u1: the data matrices are rank deficient
    u2 = np.column_stack([u[:, 0], u[:, 0]])
    with pytest.raises(
        InsufficientExcitation, match=r"varx: the order-\d+ VARX regressor matrix is numerically"
    ):
        varx(r, u2, y, lags=LAGS, order=LAGS)
    with pytest.raises(
        InsufficientExcitation, match=r"kernel: the order-20 input-lag regressor matrix is numerically"
    ):
        kernel(r, u2, y, lags=LAGS, structure="varx")
    with pytest.raises(
        InsufficientExcitation, match=r"kernel: the order-\d+ VARX regressor matrix is numerically"
    ):
        kernel(r, u2, y, lags=LAGS)
    with pytest.raises(InsufficientExcitation, match=r"subspace: L_ur is rank deficient"):
        subspace(r, u2, y, lags=LAGS, past=LAGS)


@pytest.mark.parametrize("lead", [0, 1])
def test_fir_prior_starts_lead_lags_before_the_dead_time(lead):
    # open-loop Wood-Berry (integer delays 1, 3, 7, 3 samples), small noise: the first
    # significant stage-1 coefficient is the first nonzero one, lag delay_samples + 1
    from mpm_testbed import sim

    model = sim.wood_berry()
    rng = np.random.default_rng(5)
    u = sim.random_steps(1500, [1.0, 1.0], (5, 20), rng)
    y = model.simulate(u) + 0.01 * rng.standard_normal((1500, 2))
    est = kernel(u, u, y, lags=80, structure="fir", kernel="dc", lead=lead, stderr=False)
    np.testing.assert_array_equal(est.info["skipped_lags"], np.asarray(model.delay_samples) - lead)
    assert est.settings["lead"] == lead and est.settings["kernel"] == "DC"
    assert set(est.info["hyperparameters"]) >= {"c", "lambda", "rho", "sigma2"}
    # measured η0 (lead 0 / 1): p11 0.011 / 0.013, p12 0.027 / 0.027, p21 0.003 / 0.010, p22 0.008 / 0.009
    h0 = model.markov(80)
    assert np.all(np.abs(est.h - h0).sum(0) / np.abs(h0).sum(0) < 0.04)


def test_kernel_fir_estimates_past_the_requested_lags():
    """A response that outlives ``lags`` must not leak into the prewhitening model (tail shrinkage).

    Noise-free open-loop data from a slowly decaying FIR 1.4x longer than the requested lags: the
    default (1.5x internal lags) recovers the requested ones to the kernel's stated 1e-4; estimating
    only the requested lags (the old behaviour) cannot, since the FIR then misses part of the plant.
    """
    rng = np.random.default_rng(11)
    n_true, want = 42, 30
    h = rng.standard_normal((n_true, 1, 1)) * 0.2 + np.exp(-np.arange(n_true) / 25.0)[:, None, None]
    u = rng.standard_normal((900, 1))
    y = convolve(h, u)
    est = kernel(u, u, y, lags=want)
    assert est.h.shape == (want, 1, 1) and est.settings["fir_lags"] == 45
    np.testing.assert_allclose(est.h, h[:want], atol=1e-4)
    short = kernel(u, u, y, lags=want, fir_lags=want)
    assert np.abs(short.h - h[:want]).max() > 1e-2
    with pytest.raises(IdentifyError, match=r"fir_lags = 20; it must be a whole number >= 30"):
        kernel(u, u, y, lags=want, fir_lags=20)
