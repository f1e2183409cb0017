"""``[model] kind`` files (per-channel types, step-response CSV/NPZ), their errors, the shipped scenarios."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mpm_testbed import sim
from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.montecarlo.truth import expected_conclusions, expected_verdicts
from mpm_testbed.scenarios.schema import load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[2]
MODELS = ROOT / "scenarios" / "models"
_BASE = {"samples": 400, "setpoints": {"kind": "random_steps", "amplitude": 1.0, "dwell": [30, 90]}}


def _doc(model: dict, **extra) -> dict:
    return {**_BASE, "model": model, **extra}


def _tf(channels: dict, **model) -> dict:
    return _doc({"kind": "transfer_function", "sample_time": 1.0, "channels": channels, **model})


def soptd_markov(K, T1, T2, d, n):
    """Closed-form ZOH samples of K e^{-ds} / ((T1 s + 1)(T2 s + 1)): differences of the step response."""
    t = np.arange(n + 1, dtype=float) - d
    s = np.where(t > 0, K * (1 - (T1 * np.exp(-t / T1) - T2 * np.exp(-t / T2)) / (T1 - T2)), 0.0)
    return np.diff(s)


def test_transfer_function_channels_match_closed_forms():
    scn = scenario_from_dict(
        _tf(
            {
                "p11": {
                    "kind": "soptd",
                    "gain": 2.0,
                    "time_constant": 6.0,
                    "time_constant2": 2.0,
                    "delay": 2,
                },
                "p12": {"kind": "integrating", "gain": 0.5, "delay": 1.0},
            },
            inputs=["a", "b"],
            outputs=["y"],
        )
    )
    h = scn.model.markov(30)
    np.testing.assert_allclose(h[:, 0, 0], soptd_markov(2.0, 6.0, 2.0, 2, 30), atol=1e-12)
    np.testing.assert_allclose(h[:, 0, 1], np.r_[0.0, np.full(29, 0.5)], atol=1e-12)
    assert scn.model.kinds.tolist() == [["soptd", "integrating"]]


def test_unlisted_channels_are_absent_and_tf_kind_takes_polynomials():
    scn = scenario_from_dict(
        _tf({"p22": {"kind": "tf", "num": [3.0], "den": [4.0, 1.0], "delay": 1.0}}, inputs=["a", "b"])
    )
    assert scn.model.active.tolist() == [[False, False], [False, True]]
    a = math.exp(-1 / 4)
    np.testing.assert_allclose(
        scn.model.markov(4)[:, 1, 1], [0, 3 * (1 - a), 3 * (1 - a) * a, 3 * (1 - a) * a**2]
    )


@pytest.mark.parametrize(
    ("channels", "match"),
    [
        (
            {"p12": {"kind": "foptd", "gain": 1.0, "time_constant": 5.0, "delay": 2.5}},
            r"p12.*not a whole number",
        ),
        ({"p11": {"kind": "tf", "num": [1.0, 0.0, 0.0], "den": [1.0, 1.0]}}, r"p11: improper"),
        ({"p21": {"kind": "tf", "num": [1.0], "den": [1.0, -0.5]}}, r"p21: unstable .*pole at s = 0.5"),
        ({"p11": {"kind": "tf", "num": [1.0], "den": [1.0, 0.0, 0.0]}}, r"p11: more than one pole at s = 0"),
        ({"p11": {"kind": "soptd", "gain": 1.0, "time_constant": 5.0}}, r"p11.*time_constant2"),
        ({"p11": {"kind": "bogus"}}, r"p11: kind = 'bogus'"),
        (
            {"p11": {"kind": "foptd", "gain": 1.0, "time_constant": 5.0, "lead": 1.0}},
            r"p11: unknown key 'lead'",
        ),
        ({"q11": {"kind": "integrating", "gain": 1.0}}, r"'q11' is not a channel name"),
    ],
    ids=["fractional-delay", "improper", "unstable", "double-integrator", "missing", "kind", "key", "name"],
)
def test_transfer_function_errors_name_the_channel(channels, match):
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(_tf(channels))


def test_foptd_keys_refuse_channels_without_kind():
    with pytest.raises(ScenarioError, match="'channels' needs kind"):
        scenario_from_dict(_doc({"gain": 1.0, "time_constant": 1.0, "delay": 0.0, "channels": {}}))


# ------------------------------------------------------------------ step-response files
def _write_csv(path: Path, header: list[str], rows: np.ndarray) -> Path:
    lines = [",".join(header)] + [",".join(repr(float(v)) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _step_doc(path: Path) -> dict:
    return _doc(
        {
            "kind": "step_response",
            "sample_time": 1.0,
            "inputs": ["R", "S"],
            "outputs": ["yT", "yB"],
            "file": str(path),
        }
    )


@pytest.mark.parametrize("naming", ["pij", "out/in"])
def test_step_response_csv_equals_the_foptd_model(tmp_path, naming):
    wb = sim.wood_berry()
    s = wb.step_response(150)
    names = ["p11", "p12", "p21", "p22"] if naming == "pij" else ["yT/R", "yT/S", "yB/R", "yB/S"]
    order = [3, 0, 2, 1]  # columns in any order
    path = _write_csv(tmp_path / "m.csv", [names[k] for k in order], s.reshape(150, 4)[:, order])
    model = scenario_from_dict(_step_doc(path)).model
    np.testing.assert_allclose(model.markov(150), wb.markov(150), atol=1e-12)
    assert np.all(model.markov(160)[150:] == 0)  # held after s_N: settled, as a DMC model assumes
    assert model.delay_samples.tolist() == wb.delay_samples.tolist()


def test_step_response_npz(tmp_path):
    s = sim.wood_berry().step_response(60)
    np.savez(tmp_path / "m.npz", **{f"p{i + 1}{j + 1}": s[:, i, j] for i in range(2) for j in range(2)})
    model = scenario_from_dict(_step_doc(tmp_path / "m.npz")).model
    np.testing.assert_allclose(model.step_response(60), s, atol=1e-12)


@pytest.mark.parametrize(
    ("header", "edit", "match"),
    [
        (["p11", "p12", "p21"], None, r"3 columns for a 2x2 model; missing channel p22"),
        (["p11", "p12", "p21", "p22", "p33"], None, r"column 'p33' names no channel"),
        (["p11", "p12", "yT/R", "p22"], None, r"channel p11 given twice"),
        (["p11", "p12", "p21", "p22"], (2, 3, "nan"), r"channel p22 has a non-finite coefficient s_3"),
        (["p11", "p12", "p21", "p22"], (1, 0, "x"), r"row 3, column 'p11': 'x' is not a number"),
    ],
    ids=["missing", "extra", "twice", "nan", "text"],
)
def test_step_response_file_errors(tmp_path, header, edit, match):
    rows = np.ones((5, len(header)))
    path = _write_csv(tmp_path / "m.csv", header, rows)
    if edit is not None:
        lines = path.read_text().splitlines()
        r, c, v = edit
        cells = lines[r + 1].split(",")
        cells[c] = v
        lines[r + 1] = ",".join(cells)
        path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(_step_doc(path))


def test_step_file_is_relative_to_the_toml_that_names_it(tmp_path):
    sub = tmp_path / "sub"
    sub.mkdir()
    _write_csv(sub / "m.csv", ["p11"], np.array([[0.0], [1.0], [1.5]]))
    (sub / "base.toml").write_text(
        'samples = 400\n[model]\nkind = "step_response"\ninputs = ["u"]\noutputs = ["y"]\nfile = "m.csv"\n'
        '[setpoints]\nkind = "random_steps"\namplitude = 1.0\ndwell = [30, 90]\n'
    )
    (tmp_path / "child.toml").write_text('extends = "sub/base.toml"\n')
    m = load_scenario(tmp_path / "child.toml").model
    assert m.step_response(3)[:, 0, 0].tolist() == [0.0, 1.0, 1.5]


# ------------------------------------------------------------------ shipped scenarios
SHIPPED = sorted(p.name for p in MODELS.glob("*.toml")) + [f"step_tables/table{k}.toml" for k in range(1, 9)]


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_model_scenarios_load(name):
    scn = load_scenario(MODELS / name)
    assert isinstance(scn.model, sim.ChannelModel)


def test_shipped_step_model_is_wood_berry_coefficients():
    m = load_scenario(MODELS / "wood_berry_step.toml").model
    np.testing.assert_allclose(m.markov(200), sim.wood_berry().markov(200), atol=1e-12)


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("level_inverse_gain.toml", {"p11": ["gain"]}),
        ("level_inverse_zero.toml", {"p21": ["dynamics"]}),
        ("level_inverse_delay.toml", {"p11": ["delay"], "p21": ["delay"]}),
        ("osc_lag_delay.toml", {"p11": ["delay"], "p22": ["delay"]}),
        ("soptd3_tc2.toml", {"p11": ["time_constant"], "p22": ["time_constant"]}),
        ("step_tables/table3.toml", {"p12": ["dynamics"]}),
    ],
    ids=lambda x: x if isinstance(x, str) else "",
)
def test_truth_of_shipped_variants(name, expected):
    assert expected_conclusions(expected_verdicts(load_scenario(MODELS / name))) == expected


def test_zero_moved_truth_leaves_the_gain_undetermined():
    v = expected_verdicts(load_scenario(MODELS / "level_inverse_zero.toml"))["p21"]
    assert v == {
        "mismatch": True,
        "delay": "unchanged",
        "time_constant": "dynamics changed",
        "gain": "undetermined",
    }


# ------------------------------------------------------------------ pipeline pieces
def test_integrated_recovers_markov_parameters_of_an_integrating_output():
    from mpm_testbed.identify import MarkovEstimate
    from mpm_testbed.scenarios.record import integrated

    h = np.stack([np.r_[0.0, np.full(9, 0.2)], np.r_[0.0, 0.5 * 0.8 ** np.arange(9)]], axis=1)[:, None, :]
    g = np.diff(h, axis=0, prepend=0.0)  # what an estimator of Δy's response sees
    se = np.full(g.shape, 0.1)
    est = integrated(
        MarkovEstimate(h=g, stderr=se, method="x", settings={}, n_samples=1, elapsed=0.0), np.array([0])
    )
    np.testing.assert_allclose(est.h, h, atol=1e-15)
    np.testing.assert_allclose(est.stderr[:, 0, 0], 0.1 * np.sqrt(np.arange(1, 11)))


def test_cli_save_markov_and_save_model_round_trip(tmp_path):
    import subprocess
    import sys

    def mpm(*args):
        return subprocess.run(
            [sys.executable, "-m", "mpm_testbed", *args], capture_output=True, text=True, cwd=tmp_path
        )

    r = mpm("simulate", str(ROOT / "scenarios" / "paper" / "table4.toml"), "--out", "d.csv")
    assert r.returncode == 0, r.stderr
    model = str(ROOT / "scenarios" / "wood_berry_model.toml")
    r = mpm(
        "diagnose", "--data", "d.csv", "--model", model, "--save-markov", "h.mat", "--save-model", "m.toml"
    )
    assert r.returncode == 0, r.stderr
    from mpm_testbed.identify import MarkovEstimate
    from mpm_testbed.scenarios.recorded.model_file import load_model_file

    est = MarkovEstimate.load(tmp_path / "h.mat")
    assert est.h.shape == (80, 2, 2) and est.stderr is not None
    refit = load_model_file(tmp_path / "m.toml")
    assert refit.model.delay_samples.tolist() == [[1, 4], [7, 3]]  # Table 4: p12's delay +1 sample
    np.testing.assert_allclose(refit.model.gain, sim.wood_berry().gain, rtol=0.1)
    r = mpm("diagnose", "--data", "d.csv", "--model", "m.toml")
    assert r.returncode == 0, r.stderr
    assert "conclusions: no mismatch" in r.stdout  # the record against its own refit
    r = mpm("diagnose", "--data", "d.csv", "--model", model, "--save-markov", "h.txt")
    assert r.returncode == 2 and "must end in .npz, .csv or .mat" in r.stderr
    assert not (tmp_path / "h.txt").exists()
