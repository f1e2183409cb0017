"""sim._copy_split: dense rows plus copies reproduce the fused product; the low-rank check its slacks."""

from __future__ import annotations

import numpy as np

from mpm_testbed.sim._copy_split import copy_split


def register_map(rng, n_reg=100, n_dense=6, n_cols=None):
    """A fused-like map: ``n_reg`` shift rows (a single 1.0) and a few dense rows, shuffled."""
    n_cols = n_cols or n_reg + 10
    rows = np.zeros((n_reg + n_dense, n_cols))
    rows[np.arange(n_reg), rng.permutation(n_cols)[:n_reg]] = 1.0
    rows[n_reg:] = rng.standard_normal((n_dense, n_cols))
    return rows[rng.permutation(rows.shape[0])]


def test_gather_reproduces_the_product_exactly_and_slacks_to_rounding():
    rng = np.random.default_rng(0)
    fused = register_map(rng)
    cols = fused.shape[1]
    moves = rng.standard_normal((4, cols))  # slacks are affine in 4 move variables: rank 4
    slack = np.hstack([(rng.standard_normal((12, 4)) @ moves).T, np.ones((cols, 1))])
    split = copy_split(fused, cols + 3, slack)
    assert split is not None and split.n_dense == 6 and split.rows.shape[0] == 6 + 4 + 1
    for _ in range(5):
        v = rng.standard_normal(cols)
        row = np.concatenate([v, np.zeros(3), split.rows @ v])
        np.testing.assert_array_equal(row[split.gather], fused @ v)
        checks = row[cols + 3 + split.n_dense :] @ split.slack
        np.testing.assert_allclose(checks, v @ slack, rtol=0, atol=1e-12 * np.abs(v @ slack).max())


def test_small_or_dense_maps_are_not_split():
    rng = np.random.default_rng(1)
    assert copy_split(register_map(rng, n_reg=20), 40, np.ones((30, 1))) is None  # below 64 rows
    dense = rng.standard_normal((100, 100))
    assert copy_split(dense, 100, np.ones((100, 1))) is None
    scaled = register_map(rng) * 2.0  # single entries of 2.0 are not copies
    assert copy_split(scaled, scaled.shape[1], np.ones((scaled.shape[1], 1))) is None
