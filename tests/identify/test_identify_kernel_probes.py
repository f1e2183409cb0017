"""Option ``probes`` of the kernel estimator: the expected change of each channel's estimate.

Oracle: the estimate itself.  At held hyperparameters the per-output posterior mean is linear in
the outputs, so adding a channel's noise-free response change to the recorded output and
estimating again (held) moves that channel's estimate by what ``info["probe_response"]`` says.
"""

from __future__ import annotations

import numpy as np
import pytest
from plants import PI, three_by_three
from scipy.signal import lfilter

from mpm_testbed import identify, sim

LAGS = 16


@pytest.fixture(scope="module")
def record():
    rng = np.random.default_rng(11)
    r = sim.random_steps(1200, [1.0] * 3, (10, 40), rng)
    res = sim.closed_loop(three_by_three(), PI((0.4, 0.4, 0.3), (4.0, 3.0, 5.0)), r, noise_std=0.05, rng=rng)
    return res.r, res.u, res.y


def _kernel(rec, **kw):
    return identify.kernel(*rec, lags=LAGS, route="per_output", **kw)


def _probes():
    """A gain +30 % on every channel, and every delay one sample longer (the model's response shifted)."""
    h0 = three_by_three().markov(LAGS)
    later = np.zeros_like(h0)
    later[1:] = h0[:-1]
    return np.stack([0.3 * h0, later - h0])


@pytest.mark.parametrize("k", [0, 1])
@pytest.mark.parametrize("channel", [(0, 0), (1, 2), (2, 1)])
def test_probe_response_is_the_held_estimate_of_the_changed_record(record, k, channel):
    r, u, y = record
    probes = _probes()
    tuned = _kernel(record)
    hold = tuned.info["hold"]
    shown = _kernel(record, hold=hold, probes=probes).info["probe_response"]
    assert shown.shape == probes.shape
    i, j = channel
    y2 = y.copy()
    y2[:, i] += lfilter(np.concatenate([[0.0], probes[k, :, i, j]]), [1.0], u[:, j])
    moved = np.asarray(_kernel((r, u, y2), hold=hold).h) - np.asarray(_kernel(record, hold=hold).h)
    scale = np.abs(probes[k, :, i, j]).max()
    # within 2 % of the probe's peak (the stage-1 noise model, refitted on the changed record, moves
    # a little too); the whole probe itself misses the delay shift's estimate by 70-94 % here
    np.testing.assert_allclose(shown[k, :, i, j], moved[:, i, j], atol=0.02 * scale)
    # the regularised estimate shows less than the whole change (it is shrunk), never more than ~all
    assert np.abs(shown[k, :, i, j]).sum() <= 1.05 * np.abs(probes[k, :, i, j]).sum()


def test_probes_leave_the_estimate_as_it_is(record):
    est = _kernel(record)
    probed = _kernel(record, probes=_probes())
    np.testing.assert_array_equal(probed.h, est.h)
    assert "probe_response" not in est.info


@pytest.mark.parametrize(
    "probes, kw, match",
    [
        (np.zeros((2, LAGS, 3, 2)), {}, "probes has shape"),
        (np.zeros((0, LAGS, 3, 3)), {}, "probes has shape"),
        (np.full((1, LAGS, 3, 3), np.nan), {}, "probes holds NaN"),
        (np.zeros((1, LAGS, 3, 3)), {"route": "coupled"}, "per-output route"),
        (np.zeros((1, LAGS, 3, 3)), {"structure": "varx"}, "structure='fir'"),
    ],
)
def test_bad_probes_are_refused_by_name(record, probes, kw, match):
    opts = {"route": "per_output", **kw}
    with pytest.raises(identify.IdentifyError, match=match):
        identify.kernel(*record, lags=LAGS, probes=probes, **opts)


@pytest.mark.parametrize(
    "channel, size, moves", [((1, 1), 1.0, True), ((1, 0), 1.0, False), ((1, 1), 0.02, False)]
)
def test_a_shorter_delay_is_shown_where_the_record_would_move_the_held_start(record, channel, size, moves):
    """One sample less delay: on p22 (gain 0.8) the held start moves earlier on the changed record,
    and the probe is taken as shown whole; on p21 (gain 0.2, delay 3) and on p22 at 2 % of the size
    the start stays, nothing before it is shown, and the rest is what the held estimate of that
    record shows."""
    r, u, y = record
    i, j = channel
    h0 = three_by_three().markov(LAGS)
    earlier = np.zeros_like(h0)
    earlier[:-1] = h0[1:]
    probes = size * (earlier - h0)[None]
    hold = _kernel(record).info["hold"]
    shown = _kernel(record, hold=hold, probes=probes).info["probe_response"][0, :, i, j]
    y2 = y.copy()
    y2[:, i] += lfilter(np.concatenate([[0.0], probes[0, :, i, j]]), [1.0], u[:, j])
    held = _kernel((r, u, y2), hold=hold)
    start, start0 = held.info["skipped_lags"][i, j], hold["skip"][i][j]
    assert (start < start0) == moves
    if moves:
        np.testing.assert_array_equal(shown, probes[0, :, i, j])
    else:
        assert np.all(shown[:start0] == 0.0) and np.abs(probes[0, :start0, i, j]).max() > 0
        moved = np.asarray(held.h)[:, i, j] - np.asarray(_kernel(record, hold=hold).h)[:, i, j]
        np.testing.assert_allclose(shown, moved, atol=0.02 * np.abs(probes[0, :, i, j]).max())
