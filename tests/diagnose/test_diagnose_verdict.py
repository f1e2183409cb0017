"""Tolerances and verdicts (paper Sections 4.3 and 5); Eq. (19) itself is in test_diagnose_significance.py.

Oracles: the paper's own Tables 1-8, the levels quoted in the text of Section 5
and its conclusions (``data/paper_tables.json``), and closed forms for the
tolerances (a pure gain change by g has η = |g|, α = g).
"""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path

import numpy as np
import pytest
from plants import two_by_two, wood_berry

from mpm_testbed.diagnose import (
    ChannelVerdict,
    DelayVerdict,
    DiagnoseError,
    Diagnosis,
    GainVerdict,
    LagRule,
    PerturbableModel,
    Signatures,
    Thresholds,
    TimeConstantVerdict,
    Tolerance,
    diagnose,
    signatures,
)

PAPER = json.loads((Path(__file__).parents[1] / "data" / "paper_tables.json").read_text())
TABLES = sorted(PAPER["tables"])
N = 80


def tolerance_of(model, lags=N, gain=0.10, tc=0.20, delay=1):
    """Maintenance tolerance mapped through the model perturbed by exactly that much.

    The hand-built computation is the oracle of
    test_tolerance_from_model_is_from_markov_of_the_perturbed_model below.
    """
    return Tolerance.from_model(model, lags, gain=gain, time_constant=tc, delay=delay)


def table_signatures(table: str) -> Signatures:
    t = PAPER["tables"][table]
    return Signatures(
        **{k: np.reshape(t[k], (2, 2)) for k in ("eta", "sigma", "alpha", "beta")},
        h0_peak=np.abs(wood_berry().markov(N)).max(axis=0),
    )


@pytest.fixture(scope="module")
def wb_tolerance():
    return tolerance_of(wood_berry())


# ----------------------------------------------------------------- significance (Eq. 19) in diagnose
def test_quoted_levels_also_come_out_of_diagnose(wb_tolerance):
    d = diagnose(table_signatures("3"), baseline=table_signatures("1"), tolerance=wb_tolerance)
    p12 = d.channels["p12"]
    assert (round(p12.I_eta, 2), round(p12.I_alpha, 2), round(p12.I_beta, 2)) == (0.56, 0.85, 0.85)


# ----------------------------------------------------------------- the paper's verdicts
@pytest.mark.parametrize("relative", [True, False], ids=["relative", "raw"])
@pytest.mark.parametrize("table", TABLES, ids=lambda t: f"table{t}")
def test_paper_tables_give_the_paper_conclusions(table, relative, wb_tolerance):
    thr = Thresholds(relative_to_baseline=relative)
    d = diagnose(
        table_signatures(table), baseline=table_signatures("1"), tolerance=wb_tolerance, thresholds=thr
    )
    assert d.conclusions() == PAPER["conclusions"][table]
    assert d.baseline_used and d.absent == ()


@pytest.mark.parametrize("table", TABLES, ids=lambda t: f"table{t}")
@pytest.mark.parametrize("lags", [60, 100], ids=["N60", "N100"])
def test_noise_free_plants_without_baseline_give_the_paper_conclusions(table, lags):
    """Exact Markov parameters of the perturbed plant: only the tolerances decide."""
    m = wood_berry()
    mm = {k: np.reshape(v, (2, 2)) for k, v in PAPER["tables"][table]["mismatch"].items()}
    sig = signatures(m.perturbed(**mm).markov(lags), m.markov(lags))
    d = diagnose(sig, tolerance=tolerance_of(m, lags))
    assert d.conclusions() == PAPER["conclusions"][table]
    assert not d.baseline_used


def test_channel_details_of_table_8(wb_tolerance):
    d = diagnose(table_signatures("8"), baseline=table_signatures("1"), tolerance=wb_tolerance)
    p11, p12, p22 = d.channels["p11"], d.channels["p12"], d.channels["p22"]
    assert (p11.mismatch, p11.gain, p11.time_constant, p11.delay) == (
        True,
        "increased",
        "unchanged",
        "unchanged",
    )
    assert (p12.mismatch, p12.gain, p12.time_constant, p12.delay) == (
        True,
        "undetermined",
        "changed",
        "increased",
    )
    assert (p22.mismatch, p22.gain, p22.time_constant, p22.delay) == (
        False,
        "unchanged",
        "unchanged",
        "unchanged",
    )
    assert d.mismatched == ("p11", "p12", "p21")
    assert p12.beta == -0.0662 and p12.sigma == 1


def test_as_dict_has_exactly_the_json_keys(wb_tolerance):
    d = diagnose(table_signatures("7"), baseline=table_signatures("1"), tolerance=wb_tolerance)
    rec = d.channels["p12"].as_dict()
    assert list(rec) == [
        "eta", "sigma", "alpha", "beta", "I_eta", "I_alpha", "I_beta",
        "mismatch", "delay", "time_constant", "gain", "status", "detectable",
    ]  # fmt: skip
    assert rec["delay"] == "increased" and rec["time_constant"] == "changed" and rec["gain"] == "undetermined"
    assert type(rec["sigma"]) is int and type(rec["eta"]) is float and type(rec["mismatch"]) is bool
    json.dumps(d.as_dict())
    assert list(d.as_dict()) == ["p11", "p12", "p21", "p22"]


def test_decreases_are_reported():
    m = wood_berry()
    p = m.perturbed(gain=[[-0.3, 0], [0, 0]], delay_samples=[[0, -2], [0, 0]])
    d = diagnose(signatures(p.markov(N), m.markov(N)), tolerance=tolerance_of(m))
    assert d.channels["p11"].gain == "decreased" and d.channels["p12"].delay == "decreased"
    assert d.conclusions() == {"p11": ["gain"], "p12": ["delay"]}


def test_without_baseline_significance_is_against_zero():
    m = wood_berry()
    d = diagnose(signatures(m.perturbed(gain=0.2).markov(N), m.markov(N)), tolerance=tolerance_of(m))
    v = d.channels["p11"]
    assert v.I_eta == 1.0 and v.I_alpha == 1.0  # every nonzero value is beyond a zero noise floor
    assert abs(v.beta) < 1e-12 and v.time_constant == "unchanged"  # the tolerance still applies


# ----------------------------------------------------------------- thresholds and tolerance
def test_thresholds_are_overridable(wb_tolerance):
    strict = Thresholds.from_dict({"eta": 0.30})  # Table 2: I^η11 = 0.29, I^η21 = 0.33
    d = diagnose(
        table_signatures("2"), baseline=table_signatures("1"), tolerance=wb_tolerance, thresholds=strict
    )
    assert d.conclusions() == {"p21": ["gain"]}
    assert d.thresholds == Thresholds(eta=0.30, alpha=0.15, beta=0.15)


def test_the_noise_floor_matters():
    """A tolerance-only η check (thresholds 0, no attribution) flags Table 3's 5 % channels p21/p22."""
    tol = Tolerance(eta=0.1, alpha_hi=0.1, alpha_lo=-0.1, beta_hi=0.02, beta_lo=-0.02)
    args = dict(baseline=table_signatures("1"), tolerance=tol)
    loose = diagnose(table_signatures("3"), thresholds=Thresholds(0, 0, 0, attribution=False), **args)
    assert {"p21", "p22"} <= set(loose.mismatched)
    assert diagnose(table_signatures("3"), **args).mismatched == ("p12",)
    no_floor = Thresholds(0, 0, 0, attribution=False, relative_to_baseline=True)
    assert {"p21", "p22"} <= set(diagnose(table_signatures("3"), thresholds=no_floor, **args).mismatched)


def test_attribution_needs_a_parameter_beyond_tolerance():
    """η beyond its tolerance that no gain, time-constant or delay change explains is not a mismatch."""
    m = wood_berry()
    h0 = m.markov(N)
    noisy_tail = h0.copy()
    noisy_tail[40:, 1, 0] += 0.3 * np.abs(h0[:, 1, 0]).max() * np.sin(np.arange(N - 40)) * 0.5
    sig = signatures(noisy_tail, h0)
    assert sig.eta[1, 0] > 0.1 and abs(sig.alpha[1, 0]) < 0.1  # η beyond tolerance, α within
    tol = Tolerance(eta=0.1, alpha_hi=0.1, alpha_lo=-0.1, beta_hi=0.05, beta_lo=-0.05)
    assert abs(sig.beta[1, 0] / sig.h0_peak[1, 0]) < 0.05
    assert diagnose(sig, tolerance=tol).mismatched == ()
    assert diagnose(sig, tolerance=tol, thresholds=Thresholds(attribution=False)).mismatched == ("p21",)
    gain = signatures(m.perturbed(gain=[[0, 0], [0.3, 0]]).markov(N), h0)
    assert diagnose(gain, tolerance=tol).conclusions() == {"p21": ["gain"]}


def test_the_tolerance_matters():
    """A better estimator sees 5 % gain changes clearly; the tolerance keeps them unflagged."""
    m = wood_berry()
    sig = signatures(m.perturbed(gain=0.05).markov(N), m.markov(N))
    assert diagnose(sig, tolerance=tolerance_of(m)).conclusions() == {}
    tight = tolerance_of(m, gain=0.02)
    assert diagnose(sig, tolerance=tight).conclusions() == {c: ["gain"] for c in ("p11", "p12", "p21", "p22")}


def test_plain_number_tolerance_broadcasts_and_matrices_work(wb_tolerance):
    wide = Tolerance(eta=0.1, alpha_hi=[[0.5, 0.1], [0.1, 0.1]], alpha_lo=-0.1, beta_hi=0.05, beta_lo=-0.05)
    d = diagnose(table_signatures("2"), baseline=table_signatures("1"), tolerance=wide)
    assert not d.channels["p11"].mismatch  # its 20 % gain change is within the 50 % tolerance
    assert d.conclusions() == {"p21": ["gain"]}
    eta_only = Thresholds(attribution=False)
    d = diagnose(table_signatures("2"), baseline=table_signatures("1"), tolerance=wide, thresholds=eta_only)
    assert d.channels["p11"].mismatch and d.channels["p11"].gain == "unchanged"


def test_tolerance_from_markov_closed_forms():
    m = wood_berry()
    tol = tolerance_of(m)
    np.testing.assert_allclose(tol.alpha_hi, 0.1, atol=1e-12)
    np.testing.assert_allclose(tol.alpha_lo, -0.1, atol=1e-12)
    np.testing.assert_allclose(tol.eta, 0.1, atol=1e-12)  # the gain change is the smallest in η
    assert np.all(tol.beta_hi > 0) and np.all(tol.beta_lo < 0) and tol.delay == 1
    one_sided = Tolerance.from_markov(
        m.markov(N),
        gain_up=m.perturbed(gain=0.2).markov(N),
        tc_down=m.perturbed(time_constant=-0.2).markov(N),
    )
    np.testing.assert_allclose(one_sided.alpha_lo, -0.2, atol=1e-12)  # mirrored
    np.testing.assert_allclose(one_sided.beta_hi, -one_sided.beta_lo)


def test_changes_relative_to_baseline(wb_tolerance):
    """Table 2 against Table 1: the gain ratio (1+α)/(1+α0) - 1 is close to the true 20, 5, 50, 2 %."""
    t1, t2 = PAPER["tables"]["1"], PAPER["tables"]["2"]
    relative = Thresholds(relative_to_baseline=True)
    d = diagnose(
        table_signatures("2"), baseline=table_signatures("1"), tolerance=wb_tolerance, thresholds=relative
    )
    got = [d.channels[c].alpha_change for c in PAPER["channels"]]
    want = [(1 + a) / (1 + a0) - 1 for a, a0 in zip(t2["alpha"], t1["alpha"], strict=True)]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    np.testing.assert_allclose(got, [0.20, 0.05, 0.50, 0.02], atol=0.03)
    peak = table_signatures("1").h0_peak.ravel()
    b_change = [d.channels[c].beta_change for c in PAPER["channels"]]
    a2, a1 = 1 + np.array(t2["alpha"]), 1 + np.array(t1["alpha"])
    want_b = (np.array(t2["beta"]) / a2 - np.array(t1["beta"]) / a1) / peak  # β per fitted channel size
    np.testing.assert_allclose(b_change, want_b, rtol=1e-12)
    raw = diagnose(table_signatures("2"), baseline=table_signatures("1"), tolerance=wb_tolerance)
    assert raw.channels["p11"].alpha_change == t2["alpha"][0]  # the default compares raw values
    raw_b = [raw.channels[c].beta_change for c in PAPER["channels"]]
    np.testing.assert_allclose(raw_b, np.array(t2["beta"]) / a2 / peak, rtol=1e-12)


def test_beta_shape_ignores_a_gain_change():
    """β of a time-constant change grows with the gain; β / ((1 + α) max|h0|), the beta_change
    compared with the tolerance (no baseline: nothing subtracted), does not."""
    m = wood_berry()
    h0 = m.markov(N)
    tol = Tolerance(eta=0.1, alpha_hi=0.1, alpha_lo=-0.1, beta_hi=0.02, beta_lo=-0.02)
    tc = signatures(m.perturbed(time_constant=0.2).markov(N), h0)
    both = signatures(m.perturbed(time_constant=0.2, gain=0.5).markov(N), h0)
    np.testing.assert_allclose(both.beta, 1.5 * tc.beta, rtol=1e-9)
    changes = [
        [d.channels[c].beta_change for c in PAPER["channels"]]
        for d in (diagnose(tc, tolerance=tol), diagnose(both, tolerance=tol))
    ]
    np.testing.assert_allclose(changes[1], changes[0], rtol=1e-9)
    np.testing.assert_allclose(changes[0], (tc.beta / ((1 + tc.alpha) * tc.h0_peak)).ravel(), rtol=1e-12)
    flipped = Signatures(eta=[[2.0]], sigma=[[0]], alpha=[[-1.5]], beta=[[0.1]], h0_peak=[[1.0]])
    v = diagnose(flipped, tolerance=tol).channels["p11"]
    assert np.isnan(v.beta_change) and v.beta == 0.1
    assert v.mismatch and v.time_constant == "unchanged" and v.gain == "decreased"


def test_relative_change_needs_a_positive_nominal_gain_ratio(wb_tolerance):
    bad = table_signatures("1")
    bad = Signatures(
        eta=bad.eta, sigma=bad.sigma, alpha=[[-1.0, 0], [0, 0]], beta=bad.beta, h0_peak=bad.h0_peak
    )
    with pytest.raises(
        DiagnoseError, match=r"baseline: alpha of p11 is -1.0; a nominal gain ratio 1 \+ α <= 0"
    ):
        diagnose(
            table_signatures("2"),
            baseline=bad,
            tolerance=wb_tolerance,
            thresholds=Thresholds(relative_to_baseline=True),
        )
    ok = diagnose(
        table_signatures("2"),
        baseline=bad,
        tolerance=wb_tolerance,
        thresholds=Thresholds(relative_to_baseline=False),
    )
    assert ok.baseline_used


def test_baseline_delay_offset_is_corrected(wb_tolerance):
    base, mon = table_signatures("1"), table_signatures("4")
    shifted = Signatures(
        eta=base.eta, sigma=[[0, 1], [0, 0]], alpha=base.alpha, beta=base.beta, h0_peak=base.h0_peak
    )
    d = diagnose(mon, baseline=shifted, tolerance=wb_tolerance)  # σ - σ0 = 0 for p12
    assert d.channels["p12"].delay == "unchanged" and d.channels["p12"].sigma == 1


def test_absent_channel_is_not_diagnosed():
    m = two_by_two(with_zero=True)
    sig = signatures(m.perturbed(gain=[[0.3, 0], [0, 0]]).markov(30), m.markov(30))
    d = diagnose(sig, baseline=signatures(m.markov(30), m.markov(30)), tolerance=tolerance_of(m, 30))
    assert d.absent == ("p21",) and "p21" not in d.channels
    assert d.conclusions() == {"p11": ["gain"]}
    assert isinstance(d, Diagnosis) and isinstance(d.channels["p11"], ChannelVerdict)
    assert np.isinf(tolerance_of(m, 30).eta[1, 0])


# ----------------------------------------------------------------- errors
@pytest.mark.parametrize(
    ("mapping", "match"),
    [
        (
            {"gamma": 0.1},
            r"Thresholds: unknown key 'gamma'; allowed keys: eta, alpha, beta, relative_to_baseline,"
            r" attribution, false_alarm, power, critical_values$",
        ),
        ({"eta": 1.0}, r"thresholds.eta = 1.0; it must be a number in \[0, 1\)"),
        ({"beta": "x"}, r"thresholds.beta = 'x'; it must be a number in \[0, 1\)"),
        ({"alpha": True}, r"thresholds.alpha = True"),
        ({"relative_to_baseline": "yes"}, r"thresholds.relative_to_baseline = 'yes'; give true or false"),
        ([("eta", 0.1)], r"Thresholds: expected a table of settings"),
    ],
    ids=["unknown", "range", "text", "bool", "relative", "list"],
)
def test_thresholds_errors(mapping, match):
    with pytest.raises(DiagnoseError, match=match):
        Thresholds.from_dict(mapping)


def test_lag_rule_settings():
    assert LagRule.from_dict({"peak_fraction": 0.4}) == LagRule(0.4, 3.0)
    with pytest.raises(
        DiagnoseError, match=r"LagRule: unknown key 'fraction'; allowed keys: peak_fraction, noise"
    ):
        LagRule.from_dict({"fraction": 0.4})
    with pytest.raises(DiagnoseError, match=r"lag_rule.peak_fraction = 0; it must be a number in \(0, 1\]"):
        LagRule(peak_fraction=0)
    with pytest.raises(DiagnoseError, match=r"lag_rule.noise_multiple = -1"):
        LagRule(noise_multiple=-1)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"eta": 0.0}, r"tolerance.eta = 0.0; it must be > 0"),
        ({"alpha_lo": 0.1}, r"tolerance.alpha_lo = 0.1; it must be < 0"),
        ({"beta_hi": np.nan}, r"tolerance.beta_hi = nan; it must be > 0"),
        ({"beta_lo": [0.1, -0.1]}, r"tolerance.beta_lo: expected a number or an \(outputs, inputs\) matrix"),
        ({"delay": 0}, r"tolerance.delay = 0; give a whole number of samples >= 1"),
        ({"delay": 1.5}, r"tolerance.delay = 1.5"),
    ],
    ids=["eta", "alpha-sign", "nan", "1d", "delay0", "delay-frac"],
)
def test_tolerance_errors(kw, match):
    base = dict(eta=0.1, alpha_hi=0.1, alpha_lo=-0.1, beta_hi=0.05, beta_lo=-0.05)
    base.update(kw)
    with pytest.raises(DiagnoseError, match=match):
        Tolerance(**base)


def test_tolerance_from_markov_errors():
    m = wood_berry()
    h0 = m.markov(N)
    with pytest.raises(DiagnoseError, match=r"tolerance: give gain_up or gain_down"):
        Tolerance.from_markov(h0, tc_up=m.perturbed(time_constant=0.2).markov(N))
    with pytest.raises(DiagnoseError, match=r"tolerance: give tc_up or tc_down"):
        Tolerance.from_markov(h0, gain_up=m.perturbed(gain=0.1).markov(N))
    with pytest.raises(DiagnoseError, match=r"tolerance: gain_up leaves p11 unchanged \(η = 0\)"):
        Tolerance.from_markov(h0, gain_up=h0, tc_up=m.perturbed(time_constant=0.2).markov(N))
    delayed = m.perturbed(delay_samples=1).markov(N)  # changes η but neither α nor β
    with pytest.raises(DiagnoseError, match=r"the gain perturbations leave α of p11 at 0"):
        Tolerance.from_markov(h0, gain_up=delayed, tc_up=m.perturbed(time_constant=0.2).markov(N))
    with pytest.raises(DiagnoseError, match=r"tc_down: has shape \(79, 2, 2\), expected \(80, 2, 2\)"):
        Tolerance.from_markov(h0, gain_up=delayed, tc_down=h0[:79])


def test_diagnose_errors(wb_tolerance):
    sig = table_signatures("2")
    with pytest.raises(DiagnoseError, match=r"sig: expected a Signatures, got dict"):
        diagnose({}, tolerance=wb_tolerance)
    with pytest.raises(DiagnoseError, match=r"tolerance: expected a Tolerance, got float"):
        diagnose(sig, tolerance=0.1)
    with pytest.raises(DiagnoseError, match=r"thresholds: expected a Thresholds, got dict"):
        diagnose(sig, tolerance=wb_tolerance, thresholds={"eta": 0.1})
    with pytest.raises(DiagnoseError, match=r"baseline: expected Signatures or None, got str"):
        diagnose(sig, baseline="table1", tolerance=wb_tolerance)
    small = Signatures(eta=[[0.1]], sigma=[[0]], alpha=[[0.0]], beta=[[0.0]], h0_peak=[[1.0]])
    with pytest.raises(DiagnoseError, match=r"baseline: has \(1, 1\) channels, expected \(2, 2\)"):
        diagnose(sig, baseline=small, tolerance=wb_tolerance)
    with pytest.raises(DiagnoseError, match=r"tolerance.eta: has shape \(2, 2\), expected \(1, 1\)"):
        diagnose(small, tolerance=wb_tolerance)
    gone = Signatures(
        eta=[[np.nan, 0.1], [0.1, 0.1]], sigma=np.zeros((2, 2)), alpha=np.zeros((2, 2)),
        beta=np.zeros((2, 2)), h0_peak=[[0.0, 1.0], [1.0, 1.0]],
    )  # fmt: skip
    with pytest.raises(DiagnoseError, match=r"baseline: channel p11 is absent in one model and present"):
        diagnose(sig, baseline=gone, tolerance=wb_tolerance)


# ----------------------------------------------------------------- tolerances from a model object
class DoublePole:
    """Not an FOPTD model: ``h_k = K (1 - a)² k a^(k-1)`` (two equal poles), offering only the two
    methods of ``diagnose.PerturbableModel``."""

    def __init__(self, gain, time_constant):
        self.gain, self.time_constant = np.asarray(gain, float), np.asarray(time_constant, float)

    def perturbed(self, *, gain=0.0, time_constant=0.0):
        return DoublePole(self.gain * (1 + gain), self.time_constant * (1 + time_constant))

    def markov(self, lags):
        a = np.exp(-1.0 / self.time_constant)
        k = np.arange(1, lags + 1)[:, None, None]
        return self.gain * (1 - a) ** 2 * k * a ** (k - 1)


@pytest.mark.parametrize(
    "model",
    [wood_berry(), two_by_two(with_zero=True), DoublePole([[2.0, -1.0]], [[4.0, 9.0]])],
    ids=["wood-berry", "2x2-absent-channel", "double-pole"],
)
@pytest.mark.parametrize("gain, tc, delay", [(0.10, 0.25, 1), (0.05, 0.4, 2)], ids=["default", "other"])
def test_tolerance_from_model_is_from_markov_of_the_perturbed_model(model, gain, tc, delay):
    """The computation the scenarios do by hand: h0 and the model perturbed by ± each tolerance."""
    want = Tolerance.from_markov(
        model.markov(N),
        gain_up=model.perturbed(gain=gain).markov(N),
        gain_down=model.perturbed(gain=-gain).markov(N),
        tc_up=model.perturbed(time_constant=tc).markov(N),
        tc_down=model.perturbed(time_constant=-tc).markov(N),
        delay=delay,
    )
    got = Tolerance.from_model(model, N, gain=gain, time_constant=tc, delay=delay)
    for name in ("eta", "alpha_hi", "alpha_lo", "beta_hi", "beta_lo"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    assert got.delay == delay
    present = np.abs(model.markov(N)).max(axis=0) > 0
    # closed form: a pure gain change by g has α = g exactly
    np.testing.assert_allclose(got.alpha_hi[present], gain, atol=1e-12)
    np.testing.assert_allclose(got.alpha_lo[present], -gain, atol=1e-12)
    assert np.all(np.isinf(got.alpha_hi[~present]))


def test_tolerance_from_model_defaults_and_protocol():
    m = wood_berry()
    assert isinstance(m, PerturbableModel) and isinstance(DoublePole(1.0, 2.0), PerturbableModel)
    default = Tolerance.from_model(m, N)
    explicit = Tolerance.from_model(m, N, gain=0.10, time_constant=0.25, delay=1)
    np.testing.assert_array_equal(default.beta_hi, explicit.beta_hi)
    assert diagnose(
        signatures(m.perturbed(gain=0.2).markov(N), m.markov(N)), tolerance=default
    ).conclusions() == {c: ["gain"] for c in ("p11", "p12", "p21", "p22")}


@pytest.mark.parametrize(
    "model, kwargs, match",
    [
        (
            np.zeros((3, 2, 2)),
            {},
            r"model: expected an object with perturbed\(\) and markov\(lags\), got ndarray",
        ),
        (wood_berry(), {"gain": 0.0}, r"tolerance gain = 0.0; it must be a number in \(0, 1\)"),
        (wood_berry(), {"gain": 1.0}, r"tolerance gain = 1.0; it must be a number in \(0, 1\)"),
        (wood_berry(), {"time_constant": True}, r"tolerance time_constant = True"),
        (wood_berry(), {"delay": 0}, r"tolerance.delay = 0; give a whole number of samples >= 1"),
    ],
    ids=["not-a-model", "zero-gain", "gain-1", "bool-tc", "delay-0"],
)
def test_tolerance_from_model_rejects_bad_input(model, kwargs, match):
    with pytest.raises(DiagnoseError, match=match):
        Tolerance.from_model(model, N, **kwargs)


# ----------------------------------------------------------------- verdict values
def test_verdicts_are_str_enums_and_serialise_as_their_strings(wb_tolerance):
    d = diagnose(table_signatures("4"), baseline=table_signatures("1"), tolerance=wb_tolerance)
    v = d.channels["p12"]
    assert isinstance(v.delay, DelayVerdict) and isinstance(v.gain, GainVerdict)
    assert isinstance(v.time_constant, TimeConstantVerdict) and isinstance(v.gain, str)
    doc = d.as_dict()
    text = json.dumps(doc)
    plain = {
        c: {k: (str.__str__(x) if isinstance(x, StrEnum) else x) for k, x in r.items()}
        for c, r in doc.items()
    }
    assert text == json.dumps(plain)  # byte-identical to plain strings
    back = json.loads(text)
    for c, r in back.items():
        assert type(r["gain"]) is str
        for key, enum in (
            ("delay", DelayVerdict),
            ("time_constant", TimeConstantVerdict),
            ("gain", GainVerdict),
        ):
            assert enum(r[key]) is getattr(d.channels[c], key)
    assert {m.value for m in GainVerdict} == {
        "unchanged",
        "increased",
        "decreased",
        "undetermined",
        "inconclusive",
    }
    assert {m.value for m in DelayVerdict} == {"unchanged", "increased", "decreased", "inconclusive"}
    assert {m.value for m in TimeConstantVerdict} == {
        "unchanged",
        "changed",
        "dynamics changed",
        "inconclusive",
    }
