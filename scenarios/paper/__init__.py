"""The paper's Tables 1-8 (scenario TOML files, transcribed values in ``tables.json``) and their reproduction.

Names are imported from their modules on first use, as the ``TYPE_CHECKING`` imports say
(see :mod:`mpm_testbed.scenarios._lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

if TYPE_CHECKING:
    from .reproduction import PAPER_DIR, ReproduceResult, paper_tables, reproduce

__all__ = [
    "PAPER_DIR",
    "ReproduceResult",
    "paper_tables",
    "reproduce",
]

__getattr__, __dir__ = lazy_exports(__name__)
