"""The significance level of Eq. (19): the levels quoted in the paper's Section 5, and its invariants.

Oracle: the levels quoted in the text of Section 5 against the paper's own Tables 1-5
(``data/paper_tables.json``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mpm_testbed.diagnose import DiagnoseError, significance

PAPER = json.loads((Path(__file__).parents[1] / "data" / "paper_tables.json").read_text())


@pytest.mark.parametrize("table", ["2", "3", "4", "5"], ids=lambda t: f"table{t}")
def test_quoted_significance_levels(table):
    """Every level quoted in Section 5, to the paper's rounding (±0.5 %)."""
    base, mon = PAPER["tables"]["1"], PAPER["tables"][table]
    chans = PAPER["channels"]
    for key, per_channel in PAPER["quoted_significance_levels"][table].items():
        x = key.split("_")[1]
        for ch, level in per_channel.items():
            k = chans.index(ch)
            assert float(significance(mon[x][k], base[x][k])) == pytest.approx(level, abs=0.005), (key, ch)


def test_significance_zero_over_zero_and_signs():
    np.testing.assert_array_equal(significance([0.0, 0.0, 1.0], [0.0, 1.0, 0.0]), [0.0, -1.0, 1.0])
    assert float(significance(-0.372, -0.0292)) == pytest.approx((0.372 - 0.0292) / (0.372 + 0.0292))


finite = st.floats(-1e6, 1e6, allow_subnormal=False)


@settings(max_examples=100, deadline=None)
@given(x=finite, x0=finite)
def test_significance_bounded_and_antisymmetric(x, x0):
    i = float(significance(x, x0))
    assert -1.0 <= i <= 1.0
    assert i == -float(significance(x0, x))


def test_significance_rejects_nan():
    with pytest.raises(DiagnoseError, match=r"significance: x0 contains nan; values must be finite"):
        significance([1.0], [np.nan])
    with pytest.raises(DiagnoseError, match=r"significance: x and x0 must be broadcastable"):
        significance([1.0, 2.0], [1.0, 2.0, 3.0])
