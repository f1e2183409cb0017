"""The blocked routes of ``kernel`` (long records) against the in-memory ones and explicit matrices.

Records longer than ``identify._gram.LONG_RECORD`` samples never form a lagged
regressor: the lag Gram's first block row, the QR fallbacks and the stage-1
filtered outputs are accumulated over blocks of rows.  Here the threshold is set
to 0 and the block size made small and odd so that a short record crosses many
block boundaries; a row dropped or counted twice at a boundary moves the sums
by far more than the 1e-10 tolerance.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from plants import PI, two_by_two
from records import assert_close, closed_loop_record

from mpm_testbed import identify
from mpm_testbed.identify import _blocks as blocks
from mpm_testbed.identify import _gram as gram
from mpm_testbed.identify._tc import Marginal
from mpm_testbed.identify.hankel import past

kmod = sys.modules["mpm_testbed.identify.kernel"]  # the module (the package re-exports the function)
s1mod = sys.modules["mpm_testbed.identify._kernel_stage1"]  # stage 1, where the lagged regressors are built


@settings(max_examples=60, deadline=None)
@given(
    q=st.integers(0, 3),
    n_extra=st.integers(1, 200),
    m=st.integers(1, 4),
    lags=st.integers(1, 12),
    slack=st.integers(0, 5),
    p=st.integers(1, 3),
    entries=st.integers(1, 400),
    seed=st.integers(0, 2**32 - 1),
)
def test_blocked_lag_gram_equals_the_explicit_cross_products(q, n_extra, m, lags, slack, p, entries, seed):
    rng = np.random.default_rng(seed)
    start = lags + slack
    n = start + n_extra
    s = rng.standard_normal((max(q, 1), n, m)) * rng.uniform(0.1, 10.0, m)
    y = rng.standard_normal((max(q, 1), n - start, p))
    H = np.vstack([past(si, lags, start, n) for si in s])
    Y = y.reshape(-1, p)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(gram, "BLOCK_ENTRIES", entries)  # blocks of 1 .. n rows
        if q == 0:
            G, Hy = gram.lag_gram(s[0], lags, start, y[0], blocked=True)
        else:
            G, Hy = gram.lag_gram(s, lags, start, y, blocked=True)
    np.testing.assert_allclose(G, H.T @ H, rtol=0, atol=1e-12 * np.max(np.abs(H.T @ H)))
    np.testing.assert_allclose(Hy, H.T @ Y, rtol=0, atol=1e-12 * np.max(np.abs(H.T @ Y)))


@pytest.mark.parametrize("step", [1, 7, 50, 1000])
def test_blocked_qr_gives_the_gram_projection_and_residual_of_the_whole_matrix(step):
    rng = np.random.default_rng(step)
    X = rng.standard_normal((300, 9)) * np.logspace(0, 3, 9)
    Y = X @ rng.standard_normal((9, 2)) + rng.standard_normal((300, 2))
    R, Z, EE = gram.qr_parts_blocked(((X[a : a + step], Y[a : a + step]) for a in range(0, 300, step)), 9)
    E = Y - X @ np.linalg.lstsq(X, Y, rcond=None)[0]
    assert_close(R.T @ R, X.T @ X, 1e-12)
    assert_close(R.T @ Z, X.T @ Y, 1e-12)
    assert_close(EE, E.T @ E, 1e-10)


def _record():
    res = closed_loop_record(two_by_two(False), PI((0.4, 0.3), (4.0, 3.0)), 900, 3, dwell=(10, 40))
    return res.r, res.u, res.y


def _spy(monkeypatch) -> list:
    """The full stage-2 problem (all channels at the stage-1 starts) handed to the block search."""
    seen, search = [], blocks.block_search

    def spy(p, skip, lo, *rest):
        rr = blocks.runs(p.offs, lo, p.n_fir, skip, range(skip.size))
        seen.append(
            Marginal(
                blocks.take(p.Gk, rr, rr), p.bk[blocks.cols(rr)], p.zz, p.perp, p.n_eq, p.n_fir - skip, p.kern
            )
        )
        return search(p, skip, lo, *rest)

    monkeypatch.setattr(kmod, "block_search", spy)
    return seen


def _stage1_spy(monkeypatch) -> list:
    seen, stage1 = [], kmod.stage1

    def spy(*a, **k):
        seen.append(stage1(*a, **k))
        return seen[-1]

    monkeypatch.setattr(kmod, "stage1", spy)  # kernel calls stage 1 by this name
    return seen


def _output_spy(monkeypatch) -> list:
    seen, build = [], kmod.output_problem

    def spy(*a, **k):
        seen.append(build(*a, **k))
        return seen[-1]

    monkeypatch.setattr(kmod, "output_problem", spy)
    return seen


@pytest.mark.parametrize("route", ["coupled", "per_output"])
@pytest.mark.parametrize("qr_fallback", [False, True], ids=["gram", "qr fallback"])
def test_blocked_and_in_memory_routes_agree(qr_fallback, route, monkeypatch):
    """Order, stage 1 and the stage-2 problems to 1e-10; h to the search's own tolerance.

    ``qr_fallback``: GRAM_TOL < 0 sends the order search, stage 1 and stage 2 down
    the (blocked or one-piece) QR route.
    """
    r, u, y = _record()
    lags = 20
    if qr_fallback:
        monkeypatch.setattr(gram, "GRAM_TOL", -1.0)
    seen, s1, outs = _spy(monkeypatch), _stage1_spy(monkeypatch), _output_spy(monkeypatch)
    ref = identify.kernel(r, u, y, lags=lags, route=route)
    monkeypatch.setattr(gram, "LONG_RECORD", 0)
    monkeypatch.setattr(gram, "BLOCK_ENTRIES", 1234)  # blocks of 7 .. 617 rows (1234 // columns)
    blk = identify.kernel(r, u, y, lags=lags, route=route)
    assert len(s1) == 2
    a, b = s1
    assert a.order == b.order and a.t0 == b.t0
    for name in ("A", "Sigma", "yF", "h1", "se1"):
        assert_close(getattr(b, name), getattr(a, name), 1e-10)
    np.testing.assert_array_equal(b.skip, a.skip)
    if route == "coupled":
        assert len(seen) == 2 and not outs
        (p, q) = seen
        assert p.sizes == q.sizes
        assert_close(q.RtR, p.RtR, 1e-10)
        assert_close(q.Pty, p.Pty, 1e-10)
        assert q.yty == pytest.approx(p.yty, rel=1e-10)
        assert q.zres == pytest.approx(p.zres, rel=1e-8)
    else:
        assert len(outs) == 2 * y.shape[1] and not seen
        for p, q in zip(outs[: y.shape[1]], outs[y.shape[1] :], strict=True):
            assert_close(q.G, p.G, 1e-10)
            assert_close(q.g, p.g, 1e-10)
            assert q.zz == pytest.approx(p.zz, rel=1e-10)
            assert q.perp == pytest.approx(p.perp, rel=1e-8)
            assert q.n_eq == p.n_eq
    # end to end only to L-BFGS-B's loose stopping point (rounding-level inputs move it)
    assert_close(blk.h, ref.h, 1e-4)


def test_long_records_take_the_blocked_route(monkeypatch):
    """The switch is by record length: the one-piece lagged regressor is never built beyond LONG_RECORD."""
    r, u, y = _record()
    calls = []
    real = s1mod.past
    monkeypatch.setattr(s1mod, "past", lambda x, lags, a, b: calls.append(b - a) or real(x, lags, a, b))
    monkeypatch.setattr(gram, "LONG_RECORD", 0)
    monkeypatch.setattr(gram, "BLOCK_ENTRIES", 500)  # <= 250 rows per block of 2 or more columns
    identify.kernel(r, u, y, lags=20)
    assert calls and max(calls) <= 250
