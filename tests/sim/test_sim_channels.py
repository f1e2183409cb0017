"""Channel types and ChannelModel: exact ZOH against python-control, perturbations, validation.

Oracle: python-control's own ``c2d(..., 'zoh')``, ``step_response`` and
``impulse_response`` of transfer functions written here from the parameters
(never from the code under test).  Timing: the model's ``s_k`` is the output
``k`` samples after the step, sampled just before the input moves, so for a
channel ``G e^{-d Ts s}`` it equals ``G``'s sampled step response at ``k - d``
for ``k > d`` (and 0 before): a feed-through jump at the delayed step shows
one sample after it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mixed_plants import channels, mixed_2x2, mixed_models, one_of_each
from plants import wood_berry

from mpm_testbed import sim
from mpm_testbed.sim import ModelError

FAST = settings(max_examples=40, deadline=None)
N = 60


def oracle_tf(ch: sim.Channel) -> control.TransferFunction:
    """The channel's continuous transfer function (delay left out), written from its parameters."""
    k = ch.gain
    if isinstance(ch, sim.FOPTD):
        return control.tf([k], [ch.time_constant, 1])
    if isinstance(ch, sim.SOPTD):
        t1, t2 = ch.time_constant, ch.time_constant2
        return control.tf([k], [t1 * t2, t1 + t2, 1])
    if isinstance(ch, sim.Underdamped):
        w, z = ch.natural_frequency, ch.damping
        return control.tf([k * w**2], [1, 2 * z * w, w**2])
    if isinstance(ch, sim.LeadLag):
        den = control.tf([1], [ch.time_constant, 1])
        if ch.time_constant2:
            den = den * control.tf([1], [ch.time_constant2, 1])
        return control.tf([k * ch.lead, k], [1]) * den
    if isinstance(ch, sim.Integrating):
        return control.tf([k], [1, 0])
    if isinstance(ch, sim.IntegratingLag):
        return control.tf([k], [ch.time_constant, 1, 0])
    raise AssertionError(type(ch))


def oracle_step(g, d: int, ts: float, n: int) -> np.ndarray:
    """``s_k``, k = 1..n, of ``g e^{-d ts s}`` under the model's timing, from python-control."""
    gd = control.c2d(g, ts, "zoh")
    _, s = control.step_response(gd, T=np.arange(n + 1) * ts)
    out = np.zeros(n)
    out[d:] = s[1 : n - d + 1]
    return out


def oracle_markov(g, d: int, ts: float, n: int) -> np.ndarray:
    """``h_k``, k = 1..n, from python-control's impulse response (unit-area pulse: times ts)."""
    gd = control.c2d(g, ts, "zoh")
    _, gi = control.impulse_response(gd, T=np.arange(n + 1) * ts)
    gi = gi * ts
    h = np.zeros(n)
    h[d] = gi[0] + gi[1]  # the feed-through g_0 is seen with the first sample after the delayed step
    h[d + 1 :] = gi[2 : n - d + 1]
    return h


@pytest.mark.parametrize("ch", [c for _, c in one_of_each()], ids=[i for i, _ in one_of_each()])
def test_each_type_matches_python_control(ch):
    m = sim.ChannelModel([[ch]])
    d = round(ch.delay)
    g = oracle_tf(ch)
    np.testing.assert_allclose(m.step_response(N)[:, 0, 0], oracle_step(g, d, 1.0, N), rtol=0, atol=1e-9)
    np.testing.assert_allclose(m.markov(N)[:, 0, 0], oracle_markov(g, d, 1.0, N), rtol=0, atol=1e-9)
    assert m.delay_samples[0, 0] == d


@FAST
@given(ch=channels(max_delay=6), ts=st.sampled_from([0.5, 1.0, 2.0]))
def test_random_channels_match_python_control(ch, ts):
    d = round(ch.delay)
    ch = replace(ch, delay=d * ts)  # the strategy draws whole samples at Ts = 1; keep them whole at ts
    m = sim.ChannelModel([[ch]], sample_time=ts)
    g = oracle_tf(ch)
    s = oracle_step(g, d, ts, N)
    scale = max(1.0, np.abs(s).max())
    np.testing.assert_allclose(m.step_response(N)[:, 0, 0], s, rtol=0, atol=1e-9 * scale)


@FAST
@given(m=mixed_models(max_size=3))
def test_state_space_export_reproduces_markov(m):
    sys = m.to_control()
    _, y = control.impulse_response(sys, T=np.arange(N + 1))
    y = y.reshape(m.n_outputs, m.n_inputs, N + 1)
    np.testing.assert_allclose(np.moveaxis(y[..., 1:], 2, 0), m.markov(N), rtol=0, atol=1e-9)
    assert np.all(y[..., 0] == 0)  # strictly proper: no feed-through in the export
    _, h = m.to_dlti().impulse(n=N + 1)  # scipy: one (samples, outputs) array per input
    np.testing.assert_allclose(np.stack([hj[1:] for hj in h], axis=2), m.markov(N), rtol=0, atol=1e-9)


@FAST
@given(m=mixed_models(max_size=3))
def test_simulate_equals_stepping_the_plant(m):
    u = np.random.default_rng(0).standard_normal((80, m.n_inputs))
    p = sim.Plant(m)
    stepped = np.array([p.output()] + [p.step(uk) for uk in u[:-1]])
    scale = max(1.0, np.abs(stepped).max())
    np.testing.assert_allclose(m.simulate(u), stepped, rtol=0, atol=1e-9 * scale)


def test_foptd_channels_realise_exactly_as_foptd_model():
    wb = wood_berry()
    rows = [
        [sim.FOPTD(wb.gain[i, j], wb.time_constant[i, j], wb.delay[i, j]) for j in range(2)] for i in range(2)
    ]
    cm = sim.ChannelModel(rows, 1.0, wb.input_names, wb.output_names)
    for a, b in zip(cm.state_space(), sim.realise(wb), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(cm.markov(80), wb.markov(80), rtol=1e-13, atol=1e-15)


def test_steady_state_gain_and_integrating_flags():
    m = mixed_2x2()
    g = m.steady_state_gain
    assert g[0, 0] == math.inf  # K/s with K > 0: the step response ramps up
    assert g[0, 1] == 1.0 and g[1, 0] == 0.8 and g[1, 1] == 2.0
    assert m.integrating.tolist() == [[True, False], [False, False]]
    neg = sim.ChannelModel([[sim.IntegratingLag(-0.4, 6.0)]])
    assert neg.steady_state_gain[0, 0] == -math.inf
    # the ramp's slope: K Ts per sample once the lag has settled
    h = neg.markov(400)[:, 0, 0]
    assert h[-1] == pytest.approx(-0.4, rel=1e-12)


def test_step_response_channel_and_from_markov():
    wb = wood_berry()
    h = wb.markov(120)
    sr = sim.from_markov(h, sample_time=1.0, input_names=wb.input_names, output_names=wb.output_names)
    np.testing.assert_allclose(sr.markov(120), h, rtol=0, atol=1e-14)
    np.testing.assert_allclose(sr.step_response(150)[-1], sr.step_response(120)[-1], rtol=0, atol=0)
    assert sr.delay_samples.tolist() == [[1, 3], [7, 3]]
    ch = sim.StepResponse.from_impulse([0, 0, 1.0, 0.5])
    np.testing.assert_array_equal(ch.step, [0, 0, 1.0, 1.5])
    u = np.random.default_rng(1).standard_normal((300, 2))
    long = sim.from_markov(wb.markov(700))  # the FOPTD tails are below 1e-11 after 700 lags
    np.testing.assert_allclose(long.simulate(u), wb.simulate(u), rtol=0, atol=1e-9)


def test_step_response_perturbations():
    base = sim.StepResponse([0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 4.0])  # a ramp after 2 samples of delay
    assert base.perturbed(gain=0.5).step.tolist() == [0, 0, 1.5, 3.0, 4.5, 6.0, 6.0]
    late = base.shifted(2, 1.0)
    assert late.step.tolist() == [0, 0, 0, 0, 1.0, 2.0, 3.0, 4.0, 4.0]
    slow = base.perturbed(time_constant=1.0)  # time axis after the delay twice as long
    np.testing.assert_allclose(slow.step, [0, 0, 0.5, 1.0, 1.5, 2.0, 2.5])
    with pytest.raises(ModelError, match=r"step_response has no parameter 'lead'"):
        base.perturbed(lead=0.1)
    with pytest.raises(ModelError, match=r"makes the delay -1; it must be >= 0"):
        base.shifted(-3, 1.0)


CHANGES = [
    ("foptd_gain", sim.FOPTD(2.0, 4.0, 1.0), {"gain": 0.3}, sim.FOPTD(2.6, 4.0, 1.0)),
    ("foptd_tau", sim.FOPTD(2.0, 4.0, 1.0), {"time_constant": -0.5}, sim.FOPTD(2.0, 2.0, 1.0)),
    ("soptd_tau2", sim.SOPTD(1.0, 3.0, 6.0), {"time_constant2": 0.5}, sim.SOPTD(1.0, 3.0, 9.0)),
    ("under_wn", sim.Underdamped(1.0, 0.5, 0.2), {"natural_frequency": 0.2}, sim.Underdamped(1.0, 0.6, 0.2)),
    ("under_zeta", sim.Underdamped(1.0, 0.5, 0.2), {"damping": 1.0}, sim.Underdamped(1.0, 0.5, 0.4)),
    ("lead", sim.LeadLag(1.0, -4.0, 3.0, 2.0), {"lead": 0.5}, sim.LeadLag(1.0, -6.0, 3.0, 2.0)),
    ("lag2", sim.LeadLag(1.0, -4.0, 3.0, 2.0), {"time_constant2": 1.0}, sim.LeadLag(1.0, -4.0, 3.0, 4.0)),
    ("int_gain", sim.Integrating(0.5), {"gain": 0.3}, sim.Integrating(0.65)),
    ("int_tau", sim.IntegratingLag(0.5, 2.0), {"time_constant": 0.5}, sim.IntegratingLag(0.5, 3.0)),
]


@pytest.mark.parametrize(("ch", "change", "expected"), [c[1:] for c in CHANGES], ids=[c[0] for c in CHANGES])
def test_every_parameter_can_be_perturbed(ch, change, expected):
    got = ch.perturbed(**change)
    assert got == expected
    m = sim.ChannelModel([[ch]]).perturbed(**change, delay_samples=2)
    np.testing.assert_allclose(
        m.markov(40), sim.ChannelModel([[expected.shifted(2, 1.0)]]).markov(40), rtol=0, atol=0
    )


def test_model_perturbed_matrix_and_scalar_changes():
    m = mixed_2x2()
    p = m.perturbed(gain=[[0.3, 0.0], [0.0, 0.0]], lead=0.5)
    assert p.channel(0, 0) == sim.Integrating(0.26, 2.0)
    assert p.channel(1, 0).lead == -4.5  # a scalar applies to every channel that has the parameter
    assert p.channel(0, 1) == m.channel(0, 1)
    d = m.perturbed(delay=[[0.5, 0.0], [0.0, 0.0]], delay_samples=[[0, 0], [0, 2]]).delay_samples
    assert d.tolist() == [[3, 1], [1, 3]]


BAD = [
    (
        "fractional_delay",
        lambda: sim.ChannelModel([[sim.FOPTD(1, 2, 1), sim.SOPTD(1, 2, 3, 2.5)]]),
        r"^p12 \(soptd\): delay = 2.5 is not a whole number of samples \(sample_time = 1\); use a multiple",
    ),
    (
        "nan_gain",
        lambda: sim.ChannelModel([[{"kind": "integrating", "gain": float("nan")}]]),
        r"^p11: integrating.gain = nan; it must be finite",
    ),
    (
        "negative_tau",
        lambda: sim.ChannelModel(
            [[0, {"kind": "soptd", "gain": 1, "time_constant": 2, "time_constant2": -1}]]
        ),
        r"^p12: soptd.time_constant2 = -1; it must be > 0",
    ),
    (
        "zero_wn",
        lambda: sim.Underdamped(1.0, 0.0, 0.5),
        r"^underdamped.natural_frequency = 0; it must be > 0",
    ),
    (
        "unknown_kind",
        lambda: sim.ChannelModel([[{"kind": "pid"}]]),
        r"^p11: kind = 'pid'; use one of foptd, ",
    ),
    (
        "missing_param",
        lambda: sim.ChannelModel([[{"kind": "foptd", "gain": 1.0}]]),
        r"^p11 \(foptd\): .*time_constant.*; see sim.FOPTD for its parameters",
    ),
    ("ragged", lambda: sim.ChannelModel([[sim.Integrating(1)], []]), r"^entries: rows have lengths \[1, 0\]"),
    (
        "perturb_unknown",
        lambda: mixed_2x2().perturbed(lead=[[0.5, 0], [0, 0]]),
        r"^lead change of p11 = \+0.5, but a integrating channel has no lead; its parameters are gain",
    ),
    (
        "perturb_impossible",
        lambda: mixed_2x2().perturbed(time_constant=[[0, -1.0], [0, 0]]),
        r"^p12 \(foptd\): foptd.time_constant = 0; it must be > 0",
    ),
    (
        "perturb_negative_delay",
        lambda: mixed_2x2().perturbed(delay_samples=[[0, -2], [0, 0]]),
        r"^p12 \(foptd\): delay change of -2 samples makes the delay -1; it must be >= 0",
    ),
    (
        "nan_step",
        lambda: sim.ChannelModel([[sim.StepResponse([0, 1, float("nan")])]]),
        r"^step_response: coefficient s_3 = nan; every coefficient must be finite",
    ),
]


@pytest.mark.parametrize(("make", "message"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_bad_models_are_one_line_errors(make, message):
    with pytest.raises(ModelError, match=message) as err:
        make()
    assert "\n" not in str(err.value)
    assert isinstance(err.value, ValueError)


def test_both_model_classes_meet_the_protocol():
    assert isinstance(wood_berry(), sim.Model)
    assert isinstance(mixed_2x2(), sim.Model)
    assert not isinstance([[1.0]], sim.Model)
    with pytest.raises(
        sim.SignalError, match=r"^plant: expected an FOPTDModel, got TransferFunction .*sim.from_control"
    ):
        sim.closed_loop(control.tf([1.0], [1.0, 1.0]), None, np.zeros((5, 1)))
