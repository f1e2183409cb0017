"""Reading scenario TOML files: parsing, ``extends`` inheritance and key checking."""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mpm_testbed.sim._validate import show

from .errors import ScenarioError, reading

__all__ = ["check_keys", "deep_merge", "read_bytes", "read_toml", "show"]

_MAX_EXTENDS = 16


def read_bytes(path: Path, what: str) -> bytes:
    """The bytes of ``path``, or a one-line :class:`ScenarioError` (``what``: e.g. "a .toml file")."""
    with reading(path, what):
        return path.read_bytes()


def _parse(path: Path) -> dict[str, Any]:
    raw = read_bytes(path, "a .toml file")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a UTF-8 text file") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: invalid TOML: {exc}") from None
    if not doc:
        raise ScenarioError(f"{path}: empty scenario file")
    model = doc.get("model")
    if isinstance(model, dict) and isinstance(model.get("file"), str) and model["file"]:
        # a step-response file is named relative to the TOML file that names it (extends included)
        model["file"] = str(path.parent / model["file"])
    return doc


def deep_merge(base: Mapping[str, Any], child: Mapping[str, Any]) -> dict[str, Any]:
    """``child`` over ``base``: tables merge key by key, everything else is replaced."""
    out = dict(base)
    for k, v in child.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse ``path`` and resolve its ``extends = "base.toml"`` chain (relative to each file).

    Tables merge key by key, the extending file winning; ``name`` is never inherited.
    """
    path = Path(path)
    chain: list[Path] = []
    doc = _parse(path)
    merged: dict[str, Any] = {}
    docs = [doc]
    here = path
    while "extends" in doc:
        ext = doc["extends"]
        if not isinstance(ext, str) or not ext:
            raise ScenarioError(f"{here}: extends must be a file name string, got {ext!r}")
        base = (here.parent / ext).resolve()
        if base in chain or base == path.resolve():
            raise ScenarioError(f"{here}: extends {ext!r} forms a cycle")
        chain.append(base)
        if len(chain) > _MAX_EXTENDS:
            raise ScenarioError(f"{path}: extends chain longer than {_MAX_EXTENDS} files")
        doc = _parse(base)
        docs.append(doc)
        here = base
    # a file's name is its own: a file that extends another without a name of its own takes the
    # caller's default (its file name), not its base's name
    for d in reversed(docs):
        merged = deep_merge(merged, {k: v for k, v in d.items() if k != "extends" and k != "name"})
    if "name" in docs[0]:
        merged["name"] = docs[0]["name"]
    return merged


def check_keys(where: str, table: Any, allowed: set[str] | frozenset[str]) -> dict[str, Any]:
    """Require ``table`` to be a TOML table whose keys are all in ``allowed``."""
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{where}: expected a table, got {type(table).__name__} {table!r}")
    for k in table:
        if k not in allowed:
            raise ScenarioError(f"{where}: unknown key {k!r}; allowed: {', '.join(sorted(allowed))}")
    return dict(table)
