"""A plant suite: a TOML index of plants, each a nominal and a mismatch scenario, and its summary.

::

    [[plant]]
    name = "s09_4x4"
    nominal = "s09_4x4.toml"            # paths relative to the suite file
    mismatch = "s09_4x4_mismatch.toml"

:func:`plant_summary` turns a plant's two Monte Carlo studies into the figures
a detector must hold on any plant: the share of nominal runs with no flag on
any channel, the detection rate of every injected change with the right
verdict, the share of channels called inconclusive, and the cost per run.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from ..toml_io import check_keys, read_toml, show
from .truth import NO_FLAG, VERDICTS, expected_verdicts, verdict_matches

__all__ = ["SuitePlant", "load_suite", "plant_summary", "run_flagged"]

_KEYS = {"name", "nominal", "mismatch"}


@dataclass(frozen=True)
class SuitePlant:
    """One plant of a suite: its name and its two scenario files."""

    name: str
    nominal: Path
    mismatch: Path


def load_suite(path: str | Path) -> tuple[SuitePlant, ...]:
    """The plants of a suite file, every scenario path checked to exist.

    Raises
    ------
    ScenarioError
        One line naming the file and the plant: a missing key, a duplicate name or a missing file.
    """
    path = Path(path)
    doc = check_keys(str(path), read_toml(path), {"plant"})
    plants = doc.get("plant")
    if not isinstance(plants, list) or not plants:
        raise ScenarioError(f"{path}: expected [[plant]] tables with name, nominal and mismatch")
    out: list[SuitePlant] = []
    seen: set[str] = set()
    for n, t in enumerate(plants, 1):
        t = check_keys(f"{path}: plant {n}", t, _KEYS)
        for key in sorted(_KEYS):
            if not isinstance(t.get(key), str) or not t[key]:
                raise ScenarioError(
                    f"{path}: plant {n}: {key} must be a non-empty string, got {show(t.get(key))}"
                )
        if t["name"] in seen:
            raise ScenarioError(f"{path}: plant {t['name']!r} is listed twice")
        seen.add(t["name"])
        files = {}
        for key in ("nominal", "mismatch"):
            f = (path.parent / t[key]).resolve()
            if not f.is_file():
                raise ScenarioError(f"{path}: plant {t['name']!r}: {key} = {t[key]!r} is not a file")
            files[key] = f
        out.append(SuitePlant(t["name"], files["nominal"], files["mismatch"]))
    return tuple(out)


_NULL = NO_FLAG


def run_flagged(record) -> bool:
    """Whether a finished run (a :class:`.record.RunRecord`) flagged anything on any channel, a channel
    the model lacks reported appeared included."""
    chans = [*record.channels.values(), *record.absent.values()]
    return any(_flags(ch) for ch in chans)


def _flags(ch: Mapping[str, Any]) -> bool:
    return any(ch.get(v) not in _NULL for v in VERDICTS) or ch.get("status") == "appeared"


def _resolvability(scenario, channel: str, expected: Mapping[str, Any], records) -> dict[str, Any]:
    """The injected change's parameter and size X, the runs' median detectability figure for it and
    whether the channel was called resolvable for X (figure <= X): the calibration check of the
    detectability figures (among resolvable changes the detection rate should reach the power)."""
    import numpy as np

    i, j = scenario.model.channel_index(channel)
    if expected["delay"] != "unchanged":
        param, size = "delay", float(abs(scenario.delay_shift[i, j]))
    elif expected["time_constant"] != "unchanged":
        param, size = "time_constant", float(abs(scenario.mismatch["time_constant"][i, j]))
    else:
        param, size = "gain", float(abs(scenario.mismatch["gain"][i, j]))
    raw = [(r.channels[channel].get("detectable") or {}).get(param) for r in records]
    # None: no figure (no floor), or none finite (a delay that is never flagged there): infinite
    figs = [np.inf if f is None else float(f) for f in raw]
    median = float(np.median(figs)) if figs else np.inf
    figure = median if np.isfinite(median) else None
    return {
        "parameter": param,
        "size": size,
        "figure": figure,
        "resolvable": figure is not None and figure <= size,
    }


def _cost(records: Sequence[Any]) -> float:  # RunRecords
    t = [r.timings["total"] for r in records if "total" in r.timings]
    return sum(t) / len(t) if t else float("nan")


def plant_summary(nominal, mismatch) -> dict[str, Any]:
    """The suite figures of one plant from its nominal and mismatch :class:`.study.Study`.

    Returns
    -------
    dict
        ``clean``: share of nominal runs without error and with no flag on any channel;
        ``changes``: per changed channel ``{"expected": verdicts, "rate": share of mismatch runs
        whose four verdicts equal them}``; ``false_alarm_mismatch``: share of mismatch runs flagging a
        channel that was not changed; ``inconclusive``: share of channel verdicts (both variants)
        with status "inconclusive"; ``cost``: mean seconds per run; ``runs``, ``errors``.
    """
    nom, mis = nominal.records, mismatch.records
    ok_nom = [r for r in nom if r.error is None]
    ok_mis = [r for r in mis if r.error is None]
    expected = expected_verdicts(mismatch.scenario)
    changed = {c: e for c, e in expected.items() if e["mismatch"]}
    changes = {}
    for c, e in changed.items():
        hits = sum(all(verdict_matches(r.channels[c][v], e[v]) for v in VERDICTS) for r in ok_mis)
        changes[c] = {"expected": e, "rate": hits / len(mis) if mis else float("nan")}
        changes[c].update(_resolvability(mismatch.scenario, c, e, ok_mis))
    fa_mis = sum(
        any(_flags(ch) for c, ch in r.channels.items() if c not in changed)
        or any(_flags(ch) for ch in r.absent.values())
        for r in ok_mis
    )
    statuses = [ch.get("status") for r in ok_nom + ok_mis for ch in r.channels.values()]
    return {
        "runs": {"nominal": len(nom), "mismatch": len(mis)},
        "errors": {"nominal": len(nom) - len(ok_nom), "mismatch": len(mis) - len(ok_mis)},
        "first_error": next((r.error for r in nom + mis if r.error is not None), None),
        "clean": sum(not run_flagged(r) for r in ok_nom) / len(nom) if nom else float("nan"),
        "changes": changes,
        "false_alarm_mismatch": fa_mis / len(mis) if mis else float("nan"),
        "inconclusive": statuses.count("inconclusive") / len(statuses) if statuses else float("nan"),
        "cost": _cost(nom + mis),
    }
