"""Packaged scenarios by name (`mpm run table3`), `mpm list` and the `mpm init` template."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from mpm_testbed import scenarios
from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.cli.init import TEMPLATE
from mpm_testbed.scenarios.errors import ScenarioError
from mpm_testbed.scenarios.packaged import packaged_scenarios, resolve_scenario
from mpm_testbed.scenarios.recorded.model_file import load_model_file

ROOT = Path(__file__).resolve().parents[2]


def test_every_shipped_toml_is_listed_with_its_description(capsys):
    top = [p.stem for p in [*ROOT.glob("scenarios/*.toml"), *ROOT.glob("scenarios/paper/*.toml")]]
    data = [
        p.relative_to(ROOT / "scenarios").with_suffix("").as_posix()
        for d in ("models", "suite")
        for p in (ROOT / "scenarios" / d).rglob("*.toml")
    ]
    shipped = sorted([*top, *(n for n in data if n != "suite/suite")])
    assert sorted(s.name for s in packaged_scenarios()) == shipped
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for p in ROOT.glob("scenarios/paper/*.toml"):
        desc = tomllib.loads(p.read_text())["description"]
        assert f"{p.stem}" in out and desc in out


@pytest.mark.parametrize("name", ["table3", "table3.toml", "paper/table3.toml"])
def test_bare_names_resolve_to_the_packaged_file(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    found = resolve_scenario(name).resolve()
    # the installed package's copy (the source tree itself under an editable install)
    assert found == (Path(scenarios.__file__).resolve().parent / "paper" / "table3.toml")
    assert found.read_bytes() == (ROOT / "scenarios/paper/table3.toml").read_bytes()


@pytest.mark.parametrize(
    ("name", "where"),
    [
        ("models/step_tables/table3", "models/step_tables/table3.toml"),
        ("suite/s04_3x2", "suite/s04_3x2.toml"),
    ],
)
def test_data_folder_names_resolve_to_their_file(name, where, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    found = resolve_scenario(name).resolve()
    assert found.read_bytes() == (ROOT / "scenarios" / where).read_bytes()
    assert found.relative_to(Path(scenarios.__file__).resolve().parent).as_posix() == where


def test_a_real_path_wins_over_a_packaged_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "table3").write_text("mine")
    assert resolve_scenario("table3") == Path("table3")


def test_unknown_name_lists_the_packaged_ones(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioError, match=r"nosuch: no such file, and no packaged scenario .*table3"):
        resolve_scenario("nosuch")
    assert main(["run", "nosuch"]) == 2


def test_mpm_run_by_name_from_another_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "table3"]) == 0
    assert "conclusions: p12: time_constant" in capsys.readouterr().out


def test_init_template_loads_as_written_and_after_filling_the_columns(tmp_path, capsys):
    path = tmp_path / "model.toml"
    assert main(["init", str(path)]) == 0
    mf = load_model_file(path)
    assert mf.name == "model" and mf.model.shape == (2, 2) and mf.columns.time == "time"
    filled = (
        path.read_text()
        .replace('"u_R", "u_S"', '"FIC101.OUT", "TIC202.OUT"')
        .replace('time = "time"', 'time = "Timestamp"')
    )
    path.write_text(filled)
    mf = load_model_file(path)
    assert mf.columns.inputs == ("FIC101.OUT", "TIC202.OUT") and mf.columns.time == "Timestamp"
    # every optional key the template shows commented out is valid when switched on
    on = (
        filled.replace("# delimiter", "delimiter")
        .replace("# decimal", "decimal")
        .replace("# missing", "missing")
    )
    on = (
        on.replace("# time_unit", "time_unit")
        .replace("# resample", "resample")
        .replace("# max_gap", "max_gap")
    )
    on = on.replace("# [limits]", "[limits]").replace("# u_min", "u_min").replace("# u_max", "u_max")
    path.write_text(on)
    mf = load_model_file(path)
    assert mf.resample and mf.table_format.decimal == "," and mf.u_limits is not None
    assert "{" not in TEMPLATE.format(name="x", stem="x").split("tolerance")[0]


def test_init_refuses_to_overwrite(tmp_path, capsys):
    path = tmp_path / "model.toml"
    path.write_text("keep")
    assert main(["init", str(path)]) == 2
    assert path.read_text() == "keep"
    assert "exists; pick another name or pass --force" in capsys.readouterr().err
    assert main(["init", str(path), "--force"]) == 0 and path.read_text() != "keep"


@pytest.mark.slow
def test_wheel_install_runs_a_packaged_scenario_from_another_directory(tmp_path):
    """The wheel carries the scenario files: build it, install it alone and run `mpm run table3` elsewhere."""
    import os
    import subprocess
    import sys

    whl = tmp_path / "whl"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "-q", "-w", str(whl)],
        check=True,
        capture_output=True,
    )
    (wheel,) = whl.glob("mpm_testbed-*.whl")
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(wheel)],
        check=True,
        capture_output=True,
    )
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}
    code = (
        "import mpm_testbed, sys; from mpm_testbed.scenarios.cli import main;"
        " print(mpm_testbed.__file__); sys.exit(main(sys.argv[1:]))"
    )
    p = subprocess.run(
        [sys.executable, "-c", code, "run", "table3", "--json", "o.json"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines()[0].startswith(str(site))  # the wheel's copy ran, not the source tree
    assert "conclusions: p12: time_constant" in p.stdout and (work / "o.json").exists()
