"""The examples users read must run: every docstring example of the package and the README's Python.

The package's modules are found by walking the *installed* ``mpm_testbed`` (editable or not), so
this checks what users import; ``pytest --doctest-modules`` would import the repository's files
under another name, since the repository root is itself the ``mpm_testbed`` package.
"""

from __future__ import annotations

import doctest
import importlib
import pkgutil
import re
from pathlib import Path

import pytest

import mpm_testbed

README = Path(__file__).resolve().parents[1] / "README.md"
FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def _modules() -> list[str]:
    found = pkgutil.walk_packages(mpm_testbed.__path__, "mpm_testbed.")
    return sorted(m.name for m in found if not m.name.endswith("__main__"))


def _examples(name: str) -> list[doctest.DocTest]:
    module = importlib.import_module(name)
    return [t for t in doctest.DocTestFinder(exclude_empty=True).find(module, name) if t.examples]


def _run(tests: list[doctest.DocTest]) -> str:
    runner = doctest.DocTestRunner(optionflags=FLAGS)
    report: list[str] = []
    for t in tests:
        runner.run(t, out=report.append)
    return "".join(report)


MODULES = _modules()


def test_the_walk_finds_every_package_and_the_examples():
    for pkg in ("sim", "mpc", "identify", "diagnose", "scenarios", "scenarios.montecarlo"):
        assert f"mpm_testbed.{pkg}" in MODULES
    assert sum(len(t.examples) for name in MODULES for t in _examples(name)) >= 20


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples_run(name):
    report = _run(_examples(name))
    assert report == "", report


def _readme_blocks() -> list[tuple[int, str]]:
    text = README.read_text(encoding="utf-8")
    return [
        (text[: m.start()].count("\n") + 2, m.group(1))
        for m in re.finditer(r"^```python\n(.*?)^```", text, flags=re.M | re.S)
    ]


def test_readme_starts_with_the_pipeline_as_a_doctest():
    line, first = _readme_blocks()[0]
    assert ">>>" in first
    for step in ("sim.closed_loop", "identify.", "diagnose.diagnose", ".conclusions()"):
        assert step in first, f"README line {line}: the first example lacks {step}"


@pytest.mark.parametrize(
    "line,block", _readme_blocks(), ids=lambda v: f"line{v}" if isinstance(v, int) else ""
)
def test_readme_python_runs(line, block):
    if ">>>" in block:
        test = doctest.DocTestParser().get_doctest(block, {}, f"README.md:{line}", str(README), line)
        report = _run([test])
        assert report == "", report
    else:
        exec(compile(block, f"README.md:{line}", "exec"), {})
