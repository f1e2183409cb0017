"""Golden files of detection accuracy: stored minimum rates, checked by ``mpm montecarlo --check``.

A golden file holds, per scenario (table), channel and verdict, the observed
rate and a bound: a *minimum* for detection rates and for ``all_match``, a
*maximum* for false-alarm rates.  The bound is the Wilson score bound at
``z`` (default 2) of the observed count, with the effective run count
``n_g n_c / (n_g + n_c)`` of a golden study of ``n_g`` runs and a check of
``n_c`` runs (default ``n_c = n_g``): the difference of two binomial estimates,
so a correct estimator drops below the bound rarely, and a real loss of
accuracy of more than the run count can resolve is caught.  Margins come from
the counts only; they are never widened to make a check pass.

File format (JSON)::

    {"format": "mpm-golden/1", "method": "kernel", "z": 2.0, "check_runs": 20,
     "tables": {"table2": {"runs": 20,
                           "all_match": {"observed": 0.95, "min": 0.71},
                           "channels": {"p11": {"gain": {"kind": "detection",
                                                         "observed": 1.0, "min": 0.83}, ...}}}}}
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from ..report.files import write_json
from .rates import wilson_interval

__all__ = ["FORMAT", "check_golden", "golden_doc", "read_golden", "save_golden"]

FORMAT = "mpm-golden/1"


def _bound(count: int, n: int, kind: str, z: float, check_runs: int) -> dict[str, Any]:
    eff = n * check_runs / (n + check_runs)
    lo, hi = wilson_interval(count * eff / n, eff, z)
    obs = count / n
    if kind == "false_alarm":
        return {"kind": kind, "observed": obs, "max": round(hi, 4)}
    return {"kind": kind, "observed": obs, "min": round(lo, 4)}


def golden_doc(
    rates: Mapping[str, Mapping[str, Any]], *, method: str, z: float = 2.0, check_runs: int | None = None
) -> dict[str, Any]:
    """A golden document from the rates of a study (``{table: study_rates(...)}``).

    Raises ScenarioError when a table has a failed run: a golden file of minimum rates must
    come from a study whose every run was measured.
    """
    if not isinstance(z, (int, float)) or isinstance(z, bool) or not 0 < z < 100:
        raise ScenarioError(f"--z = {z!r}; give a margin in binomial standard deviations, > 0 (e.g. 2)")
    tables = {}
    runs = None
    for name, r in rates.items():
        if r["errors"]:
            raise ScenarioError(
                f"cannot save a golden file: {r['errors']} of the {r['runs']} runs of {name} failed"
            )
        n = r["runs"]
        runs = n if runs is None else runs
        m = n if check_runs is None else check_runs
        chans = {
            c: {v: _bound(cell["count"], cell["n"], cell["kind"], z, m) for v, cell in cells.items()}
            for c, cells in r["channels"].items()
        }
        tables[name] = {
            "runs": n,
            "all_match": _bound(r["all_match_count"], n, "all_match", z, m),
            "channels": chans,
        }
    return {
        "format": FORMAT,
        "method": method,
        "z": z,
        "check_runs": runs if check_runs is None else check_runs,
        "tables": tables,
    }


def save_golden(path: str | Path, doc: Mapping[str, Any]) -> None:
    write_json(path, dict(doc))


def read_golden(path: str | Path) -> dict[str, Any]:
    """Read and check a golden file."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ScenarioError(f"--check {path}: no such file") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise ScenarioError(f"--check {path}: not a readable JSON file ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ScenarioError(f"--check {path}: not a golden file (format {FORMAT!r} expected)")
    problem = _golden_problem(doc)
    if problem:
        raise ScenarioError(f"--check {path}: not a valid golden file: {problem}")
    return doc


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and v == v


def _cell_problem(where: str, cell: Any, kinds: tuple[str, ...]) -> str | None:
    if not isinstance(cell, dict):
        return f"{where} must be an object"
    if cell.get("kind") not in kinds:
        return f"{where}.kind must be one of {', '.join(kinds)}"
    bound = "max" if cell["kind"] == "false_alarm" else "min"
    for key in ("observed", bound):
        if not _is_num(cell.get(key)):
            return f"{where} lacks a number {key!r}"
    return None


def _golden_problem(doc: Mapping[str, Any]) -> str | None:
    """The first structural problem of a golden document (None: it can be checked against)."""
    tables = doc.get("tables")
    if not isinstance(tables, dict) or not tables:
        return "'tables' must be a non-empty object"
    for name, t in tables.items():
        if not isinstance(t, dict):
            return f"tables.{name} must be an object"
        if isinstance(t.get("runs"), bool) or not isinstance(t.get("runs"), int) or t["runs"] < 1:
            return f"tables.{name}.runs must be a whole number >= 1"
        bad = _cell_problem(f"tables.{name}.all_match", t.get("all_match"), ("all_match",))
        if bad:
            return bad
        chans = t.get("channels")
        if not isinstance(chans, dict):
            return f"tables.{name}.channels must be an object"
        for c, cells in chans.items():
            if not isinstance(cells, dict):
                return f"tables.{name}.channels.{c} must be an object"
            for v, cell in cells.items():
                bad = _cell_problem(f"tables.{name}.channels.{c}.{v}", cell, ("detection", "false_alarm"))
                if bad:
                    return bad
    return None


def check_golden(golden: Mapping[str, Any], rates: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Regressions of ``rates`` (``{table: study_rates(...)}``) against ``golden``; empty when none.

    Tables of the golden file missing from ``rates`` are regressions too (nothing
    was measured); tables measured but absent from the file are not checked.
    """
    out = []
    for name, g in golden["tables"].items():
        if name not in rates:
            out.append(f"{name}: in the golden file but not measured")
            continue
        r = rates[name]
        cells = [("all runs match", g["all_match"], r["all_match"])]
        for c, gv in g["channels"].items():
            for v, gcell in gv.items():
                rc = r["channels"].get(c, {}).get(v)
                if rc is None:
                    out.append(f"{name} {c} {v}: not measured")
                    continue
                if rc["kind"] != gcell["kind"]:
                    out.append(f"{name} {c} {v}: the truth changed ({gcell['kind']} -> {rc['kind']})")
                    continue
                cells.append((f"{c} {v} {gcell['kind'].replace('_', ' ')}", gcell, rc["rate"]))
        for label, gcell, got in cells:
            if got is None:
                out.append(f"{name} {label}: not measured ({r['errors']} of {r['runs']} runs failed)")
                continue
            if "min" in gcell and not got >= gcell["min"]:
                out.append(
                    f"{name} {label}: {got:.1%} < minimum {gcell['min']:.1%} "
                    f"(golden {gcell['observed']:.1%}, dropped by {gcell['observed'] - got:.1%})"
                )
            if "max" in gcell and not got <= gcell["max"]:
                out.append(
                    f"{name} {label}: {got:.1%} > maximum {gcell['max']:.1%} "
                    f"(golden {gcell['observed']:.1%}, up by {got - gcell['observed']:.1%})"
                )
    return out
