"""The import rules of the layout, checked on the source of every package module.

* No module imports another module's private (``_``-prefixed) names: what two modules share is
  public in the module that owns it.  (Importing a public name from a ``_module`` is fine.)
* The project's packages are imported as ``mpm_testbed.<package>`` (or relatively), never as a
  top-level ``sim``/``mpc``/``identify``/``diagnose``/``scenarios``, which would shadow or be
  shadowed by other distributions (PyPI's ``identify``, for one).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("sim", "mpc", "identify", "diagnose", "scenarios")

# Known offenders in packages this change did not own, as "path:line: import" strings.  Empty it as
# they are fixed; a listed entry that no longer occurs fails too, so the list cannot go stale.
ALLOWED: frozenset[str] = frozenset()


def offences(source: str, where: str) -> list[str]:
    """Every private-name import and every top-level project import in ``source``."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            mod = "." * node.level + (node.module or "")
            for alias in node.names:
                name = alias.name
                if name.startswith("_") and not (name.startswith("__") and name.endswith("__")):
                    out.append(f"{where}:{node.lineno}: from {mod} import {name}")
            if node.level == 0 and (node.module or "").split(".")[0] in PACKAGES:
                out.append(f"{where}:{node.lineno}: from {mod} import ... (use mpm_testbed.{mod})")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in PACKAGES:
                    out.append(f"{where}:{node.lineno}: import {alias.name} (use mpm_testbed.{alias.name})")
    return out


def _modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def test_every_package_has_modules():
    for pkg in PACKAGES:
        assert (ROOT / pkg / "__init__.py").is_file(), pkg
    assert len(_modules()) > 40


def test_no_private_or_top_level_imports_across_modules():
    found = {o for p in _modules() for o in offences(p.read_text(), str(p.relative_to(ROOT)))}
    assert sorted(found - ALLOWED) == []
    assert sorted(ALLOWED - found) == [], "fixed: remove these from ALLOWED"


@pytest.mark.parametrize(
    ("source", "count"),
    [
        ("from .schema import _model", 1),
        ("from mpm_testbed.scenarios.run import _estimate, run_scenario", 1),
        ("from ..plots import pyplot as _pyplot", 0),  # the alias is private, the name is not
        ("import sim", 1),
        ("import identify.kernel", 1),
        ("from diagnose import signatures", 1),
        ("from mpm_testbed.sim._validate import show", 0),
        ("from mpm_testbed import diagnose, sim", 0),
        ("from . import __version__", 0),
        ("def f():\n    from scenarios.cli import main\n", 1),  # function-level imports count
    ],
    ids=[
        "relative-private",
        "absolute-private",
        "private-alias",
        "top-level-import",
        "top-level-dotted",
        "top-level-from",
        "public-name-of-private-module",
        "namespaced",
        "dunder",
        "nested",
    ],
)
def test_the_checker_flags_what_it_should(source, count):
    assert len(offences(source, "x.py")) == count


SCENARIO_PACKAGES = ("", ".cli", ".montecarlo", ".recorded", ".paper", ".report")


@pytest.mark.parametrize("sub", SCENARIO_PACKAGES, ids=[s or "scenarios" for s in SCENARIO_PACKAGES])
def test_every_public_name_of_the_scenarios_packages_resolves(sub):
    import importlib

    pkg = importlib.import_module("mpm_testbed.scenarios" + sub)
    assert pkg.__all__, "a package without a public API"
    for name in pkg.__all__:
        value = getattr(pkg, name)
        assert not isinstance(value, type(pkg)), f"{name} resolves to a module, not the public object"
    assert set(pkg.__all__) <= set(dir(pkg))
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        pkg.not_a_name


LAZY_PACKAGES = ("", ".montecarlo", ".recorded", ".paper", ".report")


@pytest.mark.parametrize("sub", LAZY_PACKAGES, ids=[s or "scenarios" for s in LAZY_PACKAGES])
def test_a_lazy_package_exports_exactly_its_type_checking_imports(sub):
    import importlib
    from pathlib import Path

    from mpm_testbed.scenarios._lazy import type_checking_imports

    pkg = importlib.import_module("mpm_testbed.scenarios" + sub)
    owners = type_checking_imports(Path(pkg.__file__).read_text(encoding="utf-8"))
    assert sorted(owners) == sorted(pkg.__all__)


def test_type_checking_imports_reads_only_the_type_checking_block():
    from mpm_testbed.scenarios._lazy import type_checking_imports

    source = (
        "from .a import not_exported\n"
        "if TYPE_CHECKING:\n"
        "    from .b import x, y as z\n"
        "    from ..c import w\n"
        "    import os\n"
    )
    assert type_checking_imports(source) == {"x": (".b", "x"), "z": (".b", "y"), "w": ("..c", "w")}


def test_the_cli_and_the_executors_import_without_numpy():
    # the CLI and the worker set-up set BLAS thread variables, which only work before numpy loads
    import subprocess
    import sys

    code = (
        "import sys, mpm_testbed.scenarios.cli, mpm_testbed.scenarios.montecarlo.executors;"
        "print('numpy' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


# A function longer than this does more than one job (STYLE.md: functions of one job); the schema's
# declarative tables are data, not functions, and do not count.
MAX_FUNCTION_LINES = 80


def long_functions(source: str, where: str, limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """``where:line name (n lines)`` for every function or method of ``source`` over ``limit`` lines."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            if n > limit:
                out.append(f"{where}:{node.lineno} {node.name} ({n} lines)")
    return out


def test_long_functions_are_found():
    body = "\n".join(f"    x{k} = {k}" for k in range(81))
    assert long_functions(f"def f():\n{body}\n", "m.py") == ["m.py:1 f (82 lines)"]
    assert long_functions("class C:\n    def g(self):\n        return 1\n", "m.py") == []


@pytest.mark.parametrize("package", ["sim", "mpc", "identify", "diagnose", "scenarios"])
def test_no_function_is_over_80_lines(package):
    found = [
        o
        for p in sorted((ROOT / package).rglob("*.py"))
        for o in long_functions(p.read_text(), str(p.relative_to(ROOT)))
    ]
    assert found == []
