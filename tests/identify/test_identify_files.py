"""MarkovEstimate.save / load: NPZ, CSV and MATLAB files round trip, read back by independent readers."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from scipy.io import loadmat

from mpm_testbed.identify import MarkovEstimate
from mpm_testbed.identify.errors import IdentifyError


def _estimate(stderr=True):
    rng = np.random.default_rng(4)
    h = rng.normal(size=(6, 2, 3))
    return MarkovEstimate(
        h=h,
        stderr=rng.uniform(0.1, 1.0, size=h.shape) if stderr else None,
        method="kernel",
        settings={},
        n_samples=100,
        elapsed=0.0,
        input_names=("R", "S", "F"),
        output_names=("yT", "yB"),
    )


@pytest.mark.parametrize("suffix", [".npz", ".csv", ".mat"])
@pytest.mark.parametrize("with_se", [True, False], ids=["stderr", "no-stderr"])
def test_round_trip(tmp_path, suffix, with_se):
    est = _estimate(with_se)
    back = MarkovEstimate.load(est.save(tmp_path / f"e{suffix}"))
    np.testing.assert_array_equal(back.h, est.h)
    if with_se:
        np.testing.assert_array_equal(back.stderr, est.stderr)
    else:
        assert back.stderr is None
    if suffix != ".csv":  # the CSV holds numbers only
        assert (back.input_names, back.output_names, back.method) == (
            est.input_names,
            est.output_names,
            "kernel",
        )


def test_csv_layout_one_column_per_channel(tmp_path):
    est = _estimate()
    with open(est.save(tmp_path / "e.csv"), newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][:7] == ["lag", "p11", "p12", "p13", "p21", "p22", "p23"]
    assert rows[0][7] == "p11_stderr"
    assert [r[0] for r in rows[1:]] == ["1", "2", "3", "4", "5", "6"]
    assert float(rows[2][6]) == est.h[1, 1, 2]  # lag 2, p23


def test_mat_file_reads_in_scipy(tmp_path):
    est = _estimate()
    d = loadmat(est.save(tmp_path / "e.mat"))
    np.testing.assert_array_equal(d["h"], est.h)
    np.testing.assert_array_equal(d["stderr"], est.stderr)
    assert [str(x[0]) for x in d["inputs"].ravel()] == ["R", "S", "F"]


def test_npz_reads_without_pickles(tmp_path):
    est = _estimate()
    with np.load(est.save(tmp_path / "e.npz"), allow_pickle=False) as z:
        assert z["h"].shape == (6, 2, 3)
        assert z["outputs"].tolist() == ["yT", "yB"]


def test_bad_suffix_and_directory(tmp_path):
    with pytest.raises(IdentifyError, match=r"unknown format '.txt'; use .npz, .csv or .mat"):
        _estimate().save(tmp_path / "e.txt")
    with pytest.raises(IdentifyError, match="cannot write"):
        _estimate().save(tmp_path / "missing" / "e.npz")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("shape", [(11, 2), (2, 11), (12, 10)], ids=["11x2", "2x11", "12x10"])
def test_csv_round_trip_past_nine_channels(tmp_path, shape):
    """Column names of an index >= 10 carry an underscore (p10_1, p1_10) and read back by name."""
    rng = np.random.default_rng(5)
    h = rng.normal(size=(4, *shape))
    est = MarkovEstimate(h=h, stderr=None, method="kernel", settings={}, n_samples=100, elapsed=0.0)
    path = est.save(tmp_path / "e.csv")
    with open(path, newline="") as f:
        header = next(csv.reader(f))
    ny, nu = shape
    assert header[-1] == f"p{ny}_{nu}" and len(set(header)) == len(header)
    np.testing.assert_array_equal(MarkovEstimate.load(path).h, h)


def test_csv_column_that_is_no_channel_name_is_refused(tmp_path):
    path = tmp_path / "e.csv"
    path.write_text("lag,p11,p1_2\n1,0.1,0.2\n")
    with pytest.raises(IdentifyError, match=r"column 'p1_2' is no channel name"):
        MarkovEstimate.load(path)
