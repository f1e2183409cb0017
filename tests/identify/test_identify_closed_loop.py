"""identify under feedback: the closed-loop estimators are consistent where plain least squares is not.

Plant: ``plants.two_by_two(with_zero=False)`` (time constants 2.5-7, delays 0-4)
under a decoupled velocity-form PI controller, so the loop really is closed;
an unmeasured disturbance of white noise through first-order lags (a coloured,
stationary disturbance) plus white measurement noise.  Seeds are fixed.
"""

from __future__ import annotations

import numpy as np
import pytest
from plants import PI, two_by_two
from records import closed_loop_record

from mpm_testbed.identify import METHODS
from mpm_testbed.identify.hankel import past

LAGS = 35  # > 4 of the slowest time constant (7) plus its delay (2)
PLANT = two_by_two(with_zero=False)
H0 = PLANT.markov(LAGS)


def record(n, seed=1):
    return closed_loop_record(PLANT, PI(), n, seed)


def fir_least_squares(res):
    """The naive estimate: regress y on the past LAGS inputs (open-loop thinking)."""
    X = past(res.u, LAGS, LAGS, res.n_samples)
    theta = np.linalg.lstsq(X, res.y[LAGS:], rcond=None)[0]
    return theta.reshape(LAGS, 2, 2).transpose(0, 2, 1)


def rel_error(h):
    return float(np.linalg.norm(h - H0) / np.linalg.norm(H0))


@pytest.fixture(scope="module")
def records():
    return {n: record(n) for n in (2000, 12000)}


def test_least_squares_fir_stays_biased(records):
    # measured (seed 1): 0.99 at 2000 samples, 0.91 at 12000 - the bias does not go away
    short, long = (rel_error(fir_least_squares(records[n])) for n in (2000, 12000))
    assert long > 0.5
    assert long > 0.7 * short


# measured (seed 1) relative errors at 2000 / 12000 samples:
#   varx 0.31 / 0.14, kernel (fir + DC) 0.096 / 0.042, subspace 0.56 / 0.22  (shrinking ~ 1/sqrt(N));
#   kernel structure="varx" + TC: 0.13 / 0.072
@pytest.mark.parametrize(("method", "bound"), [("varx", 0.2), ("kernel", 0.07), ("subspace", 0.3)])
def test_closed_loop_estimators_converge(records, method, bound):
    short, long = (
        rel_error(METHODS[method](records[n].r, records[n].u, records[n].y, lags=LAGS).h)
        for n in (2000, 12000)
    )
    assert long < 0.6 * short
    assert long < bound


def test_varx_stderr_is_calibrated():
    # z = (h - h0) / stderr over all coefficients of 4 independent 2000-sample records:
    # rms near 1 means the delta-method errors describe the actual scatter (measured: 0.95)
    z = []
    for seed in range(10, 14):
        res = record(2000, seed)
        est = METHODS["varx"](res.r, res.u, res.y, lags=LAGS)
        z.append((est.h - H0) / est.stderr)
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.7 < rms < 1.5


def test_kernel_fir_delay_search_keeps_a_weak_first_coefficient(records):
    # p12 (gain -0.8, T 7, delay 2) starts with a weak coefficient that the stage-1 VARX
    # finds insignificant at 12000 samples; without the marginal-likelihood search the DC
    # prior starts one lag late and drops it (measured: rel. error 0.138 vs 0.042)
    res = records[12000]
    kw = {"lags": LAGS, "structure": "fir", "kernel": "dc", "stderr": False}
    fixed = METHODS["kernel"](res.r, res.u, res.y, delay_search=0, **kw)
    searched = METHODS["kernel"](res.r, res.u, res.y, **kw)
    assert fixed.info["skipped_lags"][0, 1] == PLANT.delay_samples[0][1] + 1
    np.testing.assert_array_equal(searched.info["skipped_lags"], PLANT.delay_samples)
    assert rel_error(searched.h) < 0.07 < rel_error(fixed.h)
