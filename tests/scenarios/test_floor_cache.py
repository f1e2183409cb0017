"""The noise-floor cache of ``mpm run`` and the floor measured on worker processes.

The floor depends on the nominal scenario, the estimator, the root seed, ``null_runs`` and the
tool, never on the mismatch: a changed mismatch must reuse a cached floor, any nominal change
must measure it again, and a cache file that cannot be trusted is measured again with a warning.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from mpm_testbed import FloorCacheWarning
from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.floor_cache import FloorCache, floor_key
from mpm_testbed.scenarios.montecarlo.executors import open_executor
from mpm_testbed.scenarios.montecarlo.study import load_variant, run_study
from mpm_testbed.scenarios.run import run_scenario
from mpm_testbed.scenarios.schema import load_scenario

DATA = Path(__file__).parents[1] / "data"
FLOOR = str((DATA / "mc_floor.toml").resolve())  # 600 samples, 30 lags, varx, null_runs = 6
OTHER_MISMATCH = {"p22": {"gain": 0.3}}


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    """A run that measured its floor into an empty cache: ``(cache, result)``."""
    cache = FloorCache(tmp_path_factory.mktemp("cache"))
    return cache, run_scenario(load_variant(FLOOR), floor_cache=cache)


def test_a_first_run_measures_its_floor_and_stores_it(first):
    cache, res = first
    assert res.floor_origin.how == "computed"
    assert [str(p) for p in cache.directory.glob("floor-*.json")] == [res.floor_origin.path]
    origin = res.to_json()["noise_floor"]["origin"]
    assert origin == {"how": "computed", "cache_file": res.floor_origin.path, "notes": []}
    assert "stored in the floor cache" in res.noise_floor_description()


def test_a_changed_mismatch_reuses_the_floor_and_gives_the_verdicts_of_a_fresh_one(first):
    cache, res = first
    other = load_variant(FLOOR, OTHER_MISMATCH)
    assert not np.array_equal(other.plant.gain, res.scenario.plant.gain)
    again = run_scenario(other, floor_cache=cache)
    assert again.floor_origin.how == "loaded" and again.floor_origin.path == res.floor_origin.path
    assert again.diagnosis.null.to_dict() == res.diagnosis.null.to_dict()
    assert "loaded from the floor cache" in again.noise_floor_description()
    fresh = run_scenario(other)  # no cache: the floor measured here
    assert fresh.floor_origin.how == "computed" and fresh.floor_origin.path is None
    assert again.to_json()["channels"] == fresh.to_json()["channels"]


def test_a_changed_nominal_part_measures_the_floor_again(first, tmp_path):
    cache, res = first
    f = tmp_path / "noisier.toml"
    f.write_text(f'extends = "{FLOOR}"\n[noise]\nstd = 0.05\n')
    other = run_scenario(load_variant(str(f)), floor_cache=cache)
    assert other.floor_origin.how == "computed"
    assert other.floor_origin.path != res.floor_origin.path
    assert other.diagnosis.null.to_dict() != res.diagnosis.null.to_dict()


# Edits of the scenario file and whether the floor's key must change (it must for every part the
# nominal records depend on, and must not for the others).
KEY_EDITS = [
    ("[noise]\nstd = 0.05\n", True),
    ("samples = 640\n", True),
    ("[identification]\nlags = 25\n", True),
    ("[identification]\noptions = { order = 12 }\n", True),
    ("[mpc]\nprediction_horizon = 25\n", True),
    ("[setpoints]\ndwell = [40, 90]\n", True),
    ("[disturbance]\nsignal = { kind = 'random_steps', amplitude = 0.2, dwell = [50, 200] }\n", True),
    ("[excitation]\nkind = 'prbs'\namplitude = 0.3\nclock = 2\n", True),
    ("[diagnosis]\nnull_runs = 7\n", True),
    ("[model]\ndelay = [[1.0, 3.0], [7.0, 4.0]]\n", True),
    ('description = "another"\n', False),
    ("seed = 99\n", False),  # the file's seed: the run's root seed is what counts (given apart)
    ("[diagnosis]\nbaseline = 'model'\n", False),
    ("[diagnosis]\ntolerance = { gain = 0.2 }\n", False),
    ("[diagnosis]\nthresholds = { false_alarm = 0.05 }\n", False),
    ("[mismatch]\np21 = { delay_samples = 2 }\n", False),
]


@pytest.mark.parametrize(("edit", "changes"), KEY_EDITS, ids=[e.split("\n")[-2][:30] for e, _ in KEY_EDITS])
def test_the_floor_key_changes_with_exactly_the_nominal_parts(tmp_path, edit, changes):
    base = load_variant(FLOOR)
    f = tmp_path / "edited.toml"
    f.write_text(f'extends = "{FLOOR}"\nname = "edited"\n{edit}')
    edited = load_scenario(f)
    assert (floor_key(edited, 5, base.method)[0] != floor_key(base, 5, base.method)[0]) is changes


def test_the_floor_key_changes_with_the_root_seed_the_estimator_and_the_tool(monkeypatch):
    from mpm_testbed.scenarios import digest

    scn = load_variant(FLOOR)
    key = floor_key(scn, 5, scn.method)[0]
    assert floor_key(scn, 6, scn.method)[0] != key
    assert floor_key(scn, 5, "subspace")[0] != key
    monkeypatch.setattr(digest, "tool_version", lambda: "99.0")
    assert floor_key(scn, 5, scn.method)[0] != key
    monkeypatch.undo()
    monkeypatch.setattr(digest, "code_digest", lambda: "0" * 64)
    assert floor_key(scn, 5, scn.method)[0] != key


def _corrupt_truncated(p: Path) -> None:
    p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])


def _corrupt_number(p: Path) -> None:  # still valid JSON, one spread changed: caught by the digest
    doc = json.loads(p.read_text())
    spread = doc["null"]["spread"]["gain"]
    spread[0][0] = spread[0][0] * 0.5
    p.write_text(json.dumps(doc))


def _corrupt_renamed(p: Path) -> None:  # another floor's file under this key
    doc = json.loads(p.read_text())
    doc["parts"]["noise"] = "0" * 16
    p.write_text(json.dumps(doc))


def _corrupt_shape(p: Path) -> None:  # the digest rewritten too: the floor itself is of another plant
    from mpm_testbed.scenarios.digest import digest

    doc = json.loads(p.read_text())
    for table in ("mean", "spread", "dof"):
        for k in doc["null"][table]:
            doc["null"][table][k] = [row[:1] for row in doc["null"][table][k]]
    doc["null_sha256"] = digest(doc["null"])
    p.write_text(json.dumps(doc))


def _corrupt_negative(p: Path) -> None:
    from mpm_testbed.scenarios.digest import digest

    doc = json.loads(p.read_text())
    doc["null"]["spread"]["gain"][0][0] = -1.0
    doc["null_sha256"] = digest(doc["null"])
    p.write_text(json.dumps(doc))


CORRUPTIONS = [_corrupt_truncated, _corrupt_number, _corrupt_renamed, _corrupt_shape, _corrupt_negative]


@pytest.mark.parametrize("corrupt", CORRUPTIONS, ids=[c.__name__[9:] for c in CORRUPTIONS])
def test_a_damaged_cache_file_is_not_trusted(first, tmp_path, corrupt):
    _, res = first
    copy = FloorCache(tmp_path)
    key, parts = floor_key(res.scenario, res.seed, res.method)
    src = Path(res.floor_origin.path)
    dst = copy.path(key)
    dst.write_bytes(src.read_bytes())
    null, why = copy.load(key, parts, shape=(2, 2), draws=6)
    assert null is not None and why is None  # the intact copy loads
    corrupt(dst)
    with pytest.warns(FloorCacheWarning, match="not a usable cached floor"):
        null, why = copy.load(key, parts, shape=(2, 2), draws=6)
    assert null is None and str(dst) in why


def test_a_damaged_cache_file_is_measured_again_with_a_warning_and_replaced(first, tmp_path):
    _, res = first
    copy = FloorCache(tmp_path)
    dst = copy.path(floor_key(res.scenario, res.seed, res.method)[0])
    dst.write_bytes(Path(res.floor_origin.path).read_bytes())
    _corrupt_number(dst)
    with pytest.warns(FloorCacheWarning):
        again = run_scenario(res.scenario, floor_cache=copy)
    assert again.floor_origin.how == "computed" and again.floor_origin.path == str(dst)
    assert len(again.floor_origin.notes) == 1 and "measured again" in again.floor_origin.notes[0]
    assert again.diagnosis.null.to_dict() == res.diagnosis.null.to_dict()
    assert dst.read_bytes() == Path(res.floor_origin.path).read_bytes()  # the file is whole again


@pytest.mark.parametrize("workers", [1, 2])
def test_the_floor_is_bit_identical_on_any_number_of_workers(first, workers):
    _, res = first
    with open_executor(workers) as ex:
        par = run_scenario(res.scenario, executor=ex)
    assert par.floor_origin.how == "computed"
    assert par.diagnosis.null.to_dict() == res.diagnosis.null.to_dict()
    assert par.to_json()["channels"] == res.to_json()["channels"]


# ------------------------------------------------------------------ the command line


def test_mpm_run_says_where_its_floor_came_from(tmp_path, capsys):
    cache = tmp_path / "floors"
    args = ["run", FLOOR, "--floor-cache", str(cache), "--json", str(tmp_path / "a.json")]
    assert main(args) == 0
    out, err = capsys.readouterr()
    assert "computed, stored in the floor cache" in out
    # said before the wait, on stderr (stdout may be the JSON document): the floor is most of a first run
    said = [ln for ln in err.splitlines() if "measuring the noise floor" in ln]
    assert said == [
        f"mpm: measuring the noise floor: 6 nominal records on worker processes; kept in {cache} for"
        " later runs of this plant, settings and seed, whatever their mismatch ..."
    ]
    stored = json.loads((tmp_path / "a.json").read_text())["noise_floor"]["origin"]
    assert stored["how"] == "computed" and Path(stored["cache_file"]).parent == cache
    assert main([*args[:-1], str(tmp_path / "b.json"), "--workers", "2"]) == 0
    out, err = capsys.readouterr()
    assert "loaded from the floor cache" in out and "measuring" not in err
    b = json.loads((tmp_path / "b.json").read_text())
    assert b["noise_floor"]["origin"] == {**stored, "how": "loaded"}
    a = json.loads((tmp_path / "a.json").read_text())
    assert a["channels"] == b["channels"]
    # the first run measured its floor on the default workers (the CPU count); in this process it is
    # the same floor and the same verdicts
    here = ["run", FLOOR, "--no-floor-cache", "--workers", "0", "--json", str(tmp_path / "c.json")]
    assert main(here) == 0
    assert "6 nominal records in this process; not kept (no floor cache)" in capsys.readouterr().err
    c = json.loads((tmp_path / "c.json").read_text())
    assert c["channels"] == a["channels"]
    assert {k: v for k, v in c["noise_floor"].items() if k != "origin"} == {
        k: v for k, v in a["noise_floor"].items() if k != "origin"
    }


def test_a_floor_being_measured_is_counted_record_by_record(tmp_path):
    said, ticks = [], []

    def on_floor(line):
        said.append(line)
        return lambda: ticks.append(len(ticks))

    cache = FloorCache(tmp_path / "floors")
    scn = load_variant(FLOOR)
    run_scenario(scn, floor_cache=cache, on_floor=on_floor)
    assert len(said) == 1 and ticks == list(range(scn.null_runs))
    run_scenario(scn, floor_cache=cache, on_floor=on_floor)  # loaded: nothing to say or count
    assert len(said) == 1 and len(ticks) == scn.null_runs


def test_mpm_run_on_a_terminal_shows_a_bar_of_the_floors_records(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert main(["run", FLOOR, "--no-floor-cache", "--workers", "0"]) == 0
    err = capsys.readouterr().err
    assert "mpm: measuring the noise floor: 6 nominal records in this process" in err
    assert "noise floor:   0%" in err and "0/6 [" in err  # the bar, of the floor's 6 records


def test_a_tolerance_the_model_refuses_fails_before_the_floor_is_measured(tmp_path, capsys):
    # a gain tolerance of 1e-300 moves no channel: found by test_property_run only after the floor's
    # records had run (and been announced), where it is known before any work
    scn = tmp_path / "s.toml"
    scn.write_text(
        f'extends = "{FLOOR}"\nname = "refused"\n\n[diagnosis]\nnull_runs = 6\n\n'
        "[diagnosis.tolerance]\ngain = 1e-300\n"
    )
    cache = tmp_path / "floors"
    assert main(["run", str(scn), "--floor-cache", str(cache)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["mpm: error: tolerance: gain_up leaves p11 unchanged (η = 0); it must change the channel"]
    assert not list(cache.glob("floor-*.json"))


def test_mpm_run_uses_the_environments_cache_and_no_floor_cache_leaves_it_alone(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.setenv("MPM_FLOOR_CACHE", str(tmp_path / "env"))
    assert main(["run", FLOOR, "--no-floor-cache"]) == 0
    assert "computed (not cached)" in capsys.readouterr().out
    assert not (tmp_path / "env").exists()
    assert main(["run", FLOOR]) == 0
    assert len(list((tmp_path / "env").glob("floor-*.json"))) == 1


def test_a_bad_floor_cache_is_one_line_before_any_work(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("")
    assert main(["run", FLOOR, "--floor-cache", str(f)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [f"mpm: error: --floor-cache {f}: exists and is not a directory"]


def test_a_damaged_cache_file_is_a_warning_line_of_mpm_run(tmp_path, capsys):
    cache = tmp_path / "floors"
    assert main(["run", FLOOR, "--floor-cache", str(cache)]) == 0
    (file,) = cache.glob("floor-*.json")
    _corrupt_truncated(file)
    capsys.readouterr()
    assert main(["run", FLOOR, "--floor-cache", str(cache)]) == 0
    got = capsys.readouterr()
    assert "mpm: warning: " in got.err and "not a usable cached floor" in got.err
    assert "computed, stored in the floor cache" in got.out


# ------------------------------------------------------------------ mpm montecarlo --null-runs


def test_montecarlo_null_runs_overrides_the_scenario_and_binds_the_record_file(tmp_path, capsys):
    out = tmp_path / "mc"
    mc = ["montecarlo", FLOOR, "--runs", "1", "--workers", "0", "--out", str(out), "--no-progress"]
    assert main([*mc, "--null-runs", "5"]) == 0
    (rec,) = (out / "records").glob("*.jsonl")
    first = json.loads(rec.read_text().splitlines()[0])
    assert first["null"]["draws"] == 5
    before = rec.read_bytes()
    capsys.readouterr()
    assert main([*mc[:3], "2", *mc[4:], "--resume", "--null-runs", "6"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "(changed: null_runs)" in err, err
    assert rec.read_bytes() == before
    assert main([*mc[:3], "2", *mc[4:], "--resume", "--null-runs", "5"]) == 0  # the same N resumes


def test_run_study_null_runs_zero_runs_without_a_floor(tmp_path):
    st = run_study(FLOOR, 1, null_runs=0)
    (rec,) = st.records
    assert rec.error is None
    none = {"gain": None, "time_constant": None, "delay": None}
    assert all(ch["detectable"] == none for ch in rec.channels.values())
