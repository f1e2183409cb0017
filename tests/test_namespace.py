"""The install lives under one import namespace, ``mpm_testbed``, and shadows no other distribution."""

from __future__ import annotations

import subprocess
import sys
from importlib.metadata import packages_distributions

import pytest


def test_only_top_level_name_is_mpm_testbed():
    ours = sorted(name for name, dists in packages_distributions().items() if "mpm-testbed" in dists)
    assert ours == ["mpm_testbed"]


@pytest.mark.parametrize("sub", ["sim", "mpc", "identify", "diagnose", "scenarios"])
def test_subpackages_import_from_outside_the_source_tree(sub, tmp_path):
    code = f"import mpm_testbed.{sub} as m; print(m.__name__)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == f"mpm_testbed.{sub}"


def test_pypi_identify_and_ours_import_side_by_side(tmp_path):
    """PyPI's ``identify`` (a pre-commit dependency) is in the test extra: both import in one process."""
    code = (
        "import identify.identify as theirs, mpm_testbed.identify as ours; "
        "print(callable(theirs.tags_from_path), callable(ours.kernel))"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True True"


def test_python_dash_m_runs_the_cli(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "mpm_testbed", "--version"], cwd=tmp_path, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("mpm ")
