"""Scenario files shipped inside the package, found by name from any directory and from a wheel.

``mpm run table3`` resolves ``table3`` against the packaged files through
:mod:`importlib.resources`; an existing path always wins, so a user's own ``table3.toml``
in the working directory is never shadowed.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

from .errors import ScenarioError

__all__ = ["PackagedScenario", "packaged_scenarios", "resolve_scenario"]

# Where the packaged files live, in the order `mpm list` shows them: (folder, prefix of the names).
# The paper's tables keep their bare names (``table3``); files in data folders are named with
# their folder (``suite/s04_3x2``, ``models/step_tables/table3``) so no two names collide.
_FOLDERS: tuple[tuple[str, str], ...] = (
    ("", ""),
    ("paper", ""),
    ("models", "models/"),
    ("models/step_tables", "models/step_tables/"),
    ("suite", "suite/"),
)
# TOML files there that are not scenarios: the suite's plant list
_NOT_SCENARIOS = {"suite/suite"}


@dataclass(frozen=True)
class PackagedScenario:
    """A shipped TOML file: its name (the file stem), path, description, and whether it is a model file."""

    name: str
    path: Path
    description: str
    kind: str  # "scenario" | "model"


def _describe(path: Path) -> tuple[str, str]:
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return "", "scenario"
    kind = "model" if "columns" in doc or path.stem.endswith("_model") else "scenario"
    return str(doc.get("description", "")), kind


def packaged_scenarios() -> list[PackagedScenario]:
    """Every packaged scenario and model file, sorted by name within its folder."""
    out = []
    root = files("mpm_testbed.scenarios")
    for folder, prefix in _FOLDERS:
        where = root.joinpath(*folder.split("/")) if folder else root
        for entry in sorted(where.iterdir(), key=lambda e: e.name):
            path = Path(str(entry))
            if entry.name.endswith(".toml") and prefix + path.stem not in _NOT_SCENARIOS:
                desc, kind = _describe(path)
                out.append(PackagedScenario(prefix + path.stem, path, desc, kind))
    return out


def resolve_scenario(name: str | Path) -> Path:
    """``name`` itself when it is an existing file; else the packaged file of that name.

    ``table3``, ``table3.toml`` and ``paper/table3.toml`` all name the packaged Table 3;
    ``models/step_tables/table3`` its step-response version, ``suite/s04_3x2`` a suite plant.

    Raises
    ------
    ScenarioError
        Neither a file nor a packaged name; the message lists the packaged names.
    """
    path = Path(name)
    if path.exists() or path.is_absolute():
        return path
    wanted = str(path.as_posix()).removesuffix(".toml")
    for s in packaged_scenarios():  # the full name first (models/step_tables/table3), then the bare one
        if s.name == wanted:
            return s.path
    stem = path.name.removesuffix(".toml")
    for s in packaged_scenarios():
        if s.name == stem:
            return s.path
    known = ", ".join(s.name for s in packaged_scenarios() if s.kind == "scenario")
    raise ScenarioError(f"{name}: no such file, and no packaged scenario of that name (mpm list: {known})")
