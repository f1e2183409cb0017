"""Lazy re-exports for the ``scenarios`` packages' ``__init__`` modules.

A package's public names are imported from their modules on first access (PEP 562), so importing
``mpm_testbed.scenarios.cli`` or ``...montecarlo.executors`` loads no numpy: the CLI and the
worker set-up must set BLAS environment variables before numpy is first imported.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, owners: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list]]:
    """``__getattr__`` and ``__dir__`` for ``package`` exporting each name from ``owners[name]``.

    ``owners`` maps a public name to the relative module that defines it (``".schema"``).
    """

    def __getattr__(name: str) -> Any:
        if name not in owners:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(owners[name], package), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list:
        return sorted({*vars(sys.modules[package]), *owners})

    return __getattr__, __dir__
