"""Lazy re-exports for the ``scenarios`` packages' ``__init__`` modules.

A package's public names are imported from their modules on first access (PEP 562), so importing
``mpm_testbed.scenarios.cli`` or ``...montecarlo.executors`` loads no numpy: the CLI and the
worker set-up must set BLAS environment variables before numpy is first imported.

Each package states where a name comes from once, as the relative imports of its
``if TYPE_CHECKING:`` block: type checkers and editors read them there, and
:func:`lazy_exports` reads them from the package's source, as scientific-python's
``lazy_loader.attach_stub`` reads a stub file, instead of a second table that could drift.
"""

from __future__ import annotations

import ast
import importlib
import sys
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

__all__ = ["lazy_exports", "type_checking_imports"]


def type_checking_imports(source: str) -> dict[str, tuple[str, str]]:
    """Each name imported in the ``if TYPE_CHECKING:`` blocks of ``source``: its module and its name there.

    The module is relative as written (``".schema"``, ``"..errors"``); ``from .b import y as z``
    gives ``{"z": (".b", "y")}``.
    """
    owners: dict[str, tuple[str, str]] = {}
    for node in ast.parse(source).body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for imp in node.body:
                if isinstance(imp, ast.ImportFrom):
                    module = "." * imp.level + (imp.module or "")
                    for alias in imp.names:
                        owners[alias.asname or alias.name] = (module, alias.name)
    return owners


def lazy_exports(package: str) -> tuple[Callable[[str], Any], Callable[[], list]]:
    """``__getattr__`` and ``__dir__`` for ``package``, exporting what its ``TYPE_CHECKING`` block imports."""

    @cache
    def owners() -> dict[str, tuple[str, str]]:
        file = sys.modules[package].__file__
        if file is None:
            raise ImportError(f"{package}: no source file to read its lazy exports from")
        return type_checking_imports(Path(file).read_text(encoding="utf-8"))

    def __getattr__(name: str) -> Any:
        if name not in owners():
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module, attr = owners()[name]
        value = getattr(importlib.import_module(module, package), attr)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list:
        return sorted({*vars(sys.modules[package]), *owners()})

    return __getattr__, __dir__
