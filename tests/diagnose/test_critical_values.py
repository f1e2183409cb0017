"""Per-channel critical values: they replace the family-wise level for the channels they name only."""

from __future__ import annotations

import numpy as np
import pytest
from test_null import K, _estimate, _floor, _h, _stats, _tolerance

from mpm_testbed import diagnose
from mpm_testbed.diagnose.critical import floor_levels
from mpm_testbed.diagnose.null import power_level


@pytest.fixture(scope="module")
def floor():
    rng = np.random.default_rng(21)
    e = 0.004
    null = _floor(rng, 40, e)
    gain = K.copy()
    gain[0, 0] *= 1.3
    gain[1, 1] *= 1.3
    sig, stats = _stats(_estimate(rng, _h(gain=gain), e))
    return null, sig, stats


def _diag(floor, **thr):
    null, sig, stats = floor
    return diagnose.diagnose(
        sig, tolerance=_tolerance(), null=null, statistics=stats, thresholds=diagnose.Thresholds(**thr)
    )


def test_the_family_wise_values_given_per_channel_change_nothing(floor):
    null = floor[0]
    q = null.levels(0.01)
    given = {}
    for i, j in np.ndindex(null.shape):
        given[f"p{i + 1}{j + 1}"] = {k: float(v[i, j]) for k, v in q.items()}
    a, b = _diag(floor), _diag(floor, critical_values=given)
    assert a.as_dict() == b.as_dict()
    assert a.conclusions() == {"p11": ["gain"], "p22": ["gain"]}


def test_a_channel_given_a_high_level_loses_its_flag_and_the_others_keep_theirs(floor):
    d = _diag(floor, critical_values={"p11": {"gain": 1e6}})
    assert d.conclusions() == {"p22": ["gain"]}
    # the detectability figure follows the level the channel is tested at; the gain is then not
    # resolvable, so a flag needs (q + z) spreads and 95 % power (q + 2 z)
    null = floor[0]
    want = (1e6 + 2 * power_level(0.95)) * null.spread["gain"][0, 0]
    assert d.channels["p11"].detectable["gain"] == pytest.approx(want)
    assert d.channels["p11"].gain == "inconclusive"  # no tolerance-sized change shows at that level


def test_a_per_statistic_value_replaces_only_that_statistic(floor):
    null, thr = floor[0], diagnose.Thresholds(critical_values={"p22": {"gain": 7.5}})
    q, base = floor_levels(null, thr), null.levels(0.01)
    assert q["gain"][1, 1] == 7.5
    assert q["delay"][1, 1] == base["delay"][1, 1] and q["gain"][0, 0] == base["gain"][0, 0]
    assert _diag(floor, critical_values={"p22": {"delay": 1e6}}).conclusions()["p22"] == ["gain"]
    assert "p22" not in _diag(floor, critical_values={"p22": {"gain": 1e6}}).conclusions()


def test_a_level_of_zero_flags_every_change_beyond_its_tolerance(floor):
    null = floor[0]
    q0 = {f"p{i + 1}{j + 1}": 0.0 for i, j in np.ndindex(null.shape)}
    d = _diag(floor, critical_values=q0)
    assert set(d.conclusions()) >= {"p11", "p22"}


def test_a_channel_the_model_lacks_is_refused(floor):
    with pytest.raises(diagnose.DiagnoseError, match=r"critical_values\.p31: no such channel .* 2x2"):
        _diag(floor, critical_values={"p31": 3.0})


@pytest.mark.parametrize(
    "table, match",
    [
        ({"p11": -1.0}, r"critical_values\.p11 = -1\.0; give a finite number >= 0"),
        ({"p11": float("nan")}, r"critical_values\.p11 = nan"),
        ({"p11": "high"}, r"critical_values\.p11 = 'high'"),
        ({"p11": {"gian": 3.0}}, r"critical_values\.p11: unknown statistic 'gian'"),
        ({"p11": {"gain": True}}, r"critical_values\.p11\.gain = True"),
        ({"x11": 3.0}, r"'x11' is not a channel name"),
        ({"p1_2": 3.0}, r"'p1_2' is not a channel name"),
        ([3.0], r"expected a table"),
    ],
    ids=["negative", "nan", "text", "statistic", "bool", "name", "long-name", "list"],
)
def test_bad_critical_values_are_one_line_errors(table, match):
    with pytest.raises(diagnose.DiagnoseError, match=match):
        diagnose.Thresholds(critical_values=table)


def test_critical_values_come_from_a_thresholds_table():
    thr = diagnose.Thresholds.from_dict({"critical_values": {"p12": 4.0, "p10_3": {"delay": 2.0}}})
    assert thr.critical_values["p12"]["gain"] == 4.0 and dict(thr.critical_values["p10_3"]) == {"delay": 2.0}
    assert diagnose.Thresholds().critical_values is None
