"""Monte Carlo studies: N independent runs of a scenario on any ``concurrent.futures.Executor``.

Seeds.  Run ``k`` of root seed ``root`` (the scenario's ``seed`` or ``--seed``)
simulates its monitored record from ``SeedSequence(root, spawn_key=(k,))`` and
its own nominal baseline record from ``SeedSequence(root, spawn_key=(k, 1_000_000))``
(:data:`BASELINE_KEY`), an independent child: today's data are compared with an
older nominal window, not with the same noise realisation.  Inside each,
:func:`mpm_testbed.scenarios.run.simulate_record` takes streams 0, 1, 2 (setpoints,
disturbance, noise).  Any run can therefore be recomputed alone
(:func:`run_one`), and records do not depend on the worker count, the executor
or the completion order.

Records.  One JSON object per run (:func:`run_one`), appended and flushed to a
JSON-lines file as each run finishes, after a header line naming the study
(:class:`RecordFile`); ``resume=True`` reads the file back (a truncated last
line from a crash is dropped), and only the missing runs are computed.  A run
that raises is recorded with its ``error`` and the study goes on.
"""

from __future__ import annotations

import json
import os
import time
import traceback
from collections.abc import Mapping
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError
from ..schema import Scenario, scenario_from_dict
from ..toml_io import read_toml

__all__ = [
    "BASELINE_KEY",
    "FORMAT",
    "RecordFile",
    "Study",
    "load_variant",
    "run_one",
    "run_seeds",
    "run_study",
    "strip_timings",
]

BASELINE_KEY = 1_000_000
FORMAT = "mpm-montecarlo/1"
_SIG_KEYS = ("eta", "sigma", "alpha", "beta")


def run_seeds(root: int, k: int) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """Seeds of run ``k``: monitored ``SeedSequence(root, spawn_key=(k,))``, baseline ``(k, 1_000_000)``."""
    return (
        np.random.SeedSequence(root, spawn_key=(k,)),
        np.random.SeedSequence(root, spawn_key=(k, BASELINE_KEY)),
    )


def _variant_key(mismatch: Mapping[str, Any] | None) -> str | None:
    return None if mismatch is None else json.dumps(mismatch, sort_keys=True)


@lru_cache(maxsize=64)
def _load_cached(path: str, variant: str | None) -> Scenario:
    doc = read_toml(path)
    doc.setdefault("name", Path(path).stem)
    if variant is not None:
        doc["mismatch"] = json.loads(variant)
    return scenario_from_dict(doc, source=path)


def load_variant(path: str | Path, mismatch: Mapping[str, Any] | None = None) -> Scenario:
    """The scenario at ``path``, its ``[mismatch]`` table replaced by ``mismatch`` when given (cached)."""
    return _load_cached(str(path), _variant_key(mismatch))


def run_one(
    scenario_path: str,
    run_index: int,
    root_seed: int,
    method: str | None = None,
    mismatch: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Run ``run_index`` of a study: simulate, identify, diagnose; the JSON-able record.

    A top-level function of plain arguments, so it pickles to any worker; the
    scenario is loaded there (cached per process).

    Parameters
    ----------
    scenario_path : str
        Scenario TOML file (readable by the worker).
    run_index : int
        k >= 0; seeds from :func:`run_seeds`.
    root_seed : int
        The study's root seed.
    method : str, optional
        Identification method (default: the scenario's).
    mismatch : mapping, optional
        A ``[mismatch]`` table replacing the file's (power curves).

    Returns
    -------
    dict
        ``run``, ``root_seed``, ``spawn_key``, ``baseline_spawn_key``, ``scenario``,
        ``method``, ``error`` (None, or ``"Type: message"``), and, without error,
        ``channels`` (per channel η, σ, α, β, I^η, I^α, I^β and the four verdicts),
        ``baseline`` (per channel η, σ, α, β of the nominal run, or None),
        ``h0_peak``, ``conclusions``, ``warnings``; ``timings`` in seconds.
    """
    from ..run import run_scenario

    t0 = time.perf_counter()
    ss, bs = run_seeds(root_seed, run_index)
    rec: dict[str, Any] = {
        "run": run_index,
        "root_seed": root_seed,
        "spawn_key": list(ss.spawn_key),
        "baseline_spawn_key": list(bs.spawn_key),
        "scenario": None,
        "method": method,
        "error": None,
    }
    try:
        scn = load_variant(scenario_path, mismatch).with_overrides(method=method)
        rec.update(scenario=scn.name, method=scn.method)
        res = run_scenario(scn, seed=ss, baseline_seed=bs)
        diag = res.diagnosis
        rec["channels"] = {name: v.as_dict() for name, v in diag.channels.items()}
        names = list(diag.channels)
        sig, base = res.signatures, res.baseline_signatures
        idx = {n: scn.model.channel_index(n) for n in names}
        rec["h0_peak"] = {n: float(sig.h0_peak[idx[n]]) for n in names}
        rec["baseline"] = (
            None
            if base is None
            else {n: {k: _num(getattr(base, k)[idx[n]]) for k in _SIG_KEYS} for n in names}
        )
        rec["conclusions"] = diag.conclusions()
        warns = list(getattr(res.estimate, "warnings", ()))
        if res.baseline_estimate is not None:
            warns += [f"baseline: {w}" for w in getattr(res.baseline_estimate, "warnings", ())]
        rec["warnings"] = warns
        rec["timings"] = {k: round(v, 6) for k, v in res.timings.items()}
    except Exception as exc:  # a failing run is a result of the study, not its end
        last = traceback.extract_tb(exc.__traceback__)[-1]
        rec["error"] = f"{type(exc).__name__}: {exc} ({Path(last.filename).name}:{last.lineno})"
        rec["timings"] = {}
    rec["timings"]["total"] = round(time.perf_counter() - t0, 6)
    return rec


def _num(v) -> float | int:
    return int(v) if isinstance(v, (np.integer, int)) else float(v)


def strip_timings(record: Mapping[str, Any]) -> dict[str, Any]:
    """``record`` without its ``timings`` (the part that must be identical across executors)."""
    return {k: v for k, v in record.items() if k != "timings"}


class RecordFile:
    """The JSON-lines file of a study: a header line, then one record per finished run.

    Parameters
    ----------
    path : Path
        The file.
    header : dict
        What identifies the study (scenario, source, root seed, method, mismatch);
        resuming a file with another header is an error.
    """

    def __init__(self, path: str | Path, header: dict[str, Any]) -> None:
        self.path = Path(path)
        self.header = {"format": FORMAT, **header}

    def read(self) -> dict[int, dict[str, Any]]:
        """Finished records by run index; a truncated last line is dropped (and cut from the file)."""
        raw = self.path.read_bytes()
        lines = raw.split(b"\n")
        good_end = len(raw) if raw.endswith(b"\n") else len(raw) - len(lines[-1])
        if not raw.endswith(b"\n"):
            lines = lines[:-1]  # the run being written when the study died
        lines = [ln for ln in lines if ln.strip()]
        if not lines:
            raise ScenarioError(f"{self.path}: empty record file; remove it and start again")
        docs = []
        for n, ln in enumerate(lines, 1):
            try:
                docs.append(json.loads(ln))
            except json.JSONDecodeError:
                raise ScenarioError(
                    f"{self.path}: line {n} is not JSON; the file is damaged, remove it or use another --out"
                ) from None
        head = docs[0].get("header") if isinstance(docs[0], dict) else None
        if head != self.header:
            raise ScenarioError(
                f"{self.path}: written by another study ({head}); use another --out or remove the file"
            )
        if good_end != len(raw):
            with open(self.path, "r+b") as fh:
                fh.truncate(good_end)
        out: dict[int, dict[str, Any]] = {}
        for d in docs[1:]:
            out.setdefault(int(d["run"]), d)
        return out

    def start(self) -> None:
        """Create the file with its header (the directory too)."""
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "x", encoding="utf-8") as fh:
                fh.write(json.dumps({"header": self.header}) + "\n")
        except FileExistsError:
            raise ScenarioError(
                f"{self.path}: exists; pass --resume to complete that study or choose another --out"
            ) from None
        except OSError as exc:
            raise ScenarioError(f"{self.path}: cannot write ({exc.strerror})") from None

    def append(self, record: dict[str, Any]) -> None:
        """Append one record and flush it to disk (a crash loses no finished run)."""
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(record, allow_nan=True) + "\n")
            fh.flush()
            os.fsync(fh.fileno())


@dataclass(frozen=True, eq=False)
class Study:
    """A finished (or interrupted) study.

    Attributes
    ----------
    scenario : Scenario
        As loaded (with the method override and mismatch variant).
    root_seed : int
    method : str
    records : list of dict
        One per run, sorted by run index.
    computed : int
        Runs computed by this call (the others were read back by ``resume``).
    elapsed : float
        Wall-clock seconds of this call.
    path : Path or None
        The record file.
    """

    scenario: Scenario
    root_seed: int
    method: str
    records: list[dict[str, Any]]
    computed: int
    elapsed: float
    path: Path | None = None

    @property
    def errors(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r["error"] is not None]


def run_study(
    scenario_path: str | Path,
    runs: int,
    *,
    executor: Executor | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    seed: int | None = None,
    method: str | None = None,
    mismatch: Mapping[str, Any] | None = None,
    progress: bool = False,
) -> Study:
    """Runs ``0 .. runs-1`` of a scenario, in parallel on ``executor`` (None: in this process).

    Parameters
    ----------
    scenario_path : str or Path
        Scenario TOML file.
    runs : int
        Number of runs N >= 1.
    executor : concurrent.futures.Executor, optional
        Where the runs execute (see :mod:`.executors`); None runs them here, in order.
    out : str or Path, optional
        The JSON-lines record file; None keeps records in memory only.
    resume : bool
        Complete an existing ``out`` file: only missing run indices are computed.
    seed, method : optional
        Override the scenario's root seed and identification method.
    mismatch : mapping, optional
        Replace the scenario's ``[mismatch]`` table.
    progress : bool
        Show a tqdm progress bar on stderr.

    Returns
    -------
    Study

    Raises
    ------
    ScenarioError
        Bad ``runs``, an ``out`` file of another study, or one that exists without ``resume``.
    """
    t_start = time.perf_counter()
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ScenarioError(f"runs = {runs!r}; give a whole number >= 1")
    path = str(Path(scenario_path).resolve())
    scn = load_variant(path, mismatch).with_overrides(seed=seed, method=method)
    root, meth = scn.seed, scn.method
    done: dict[int, dict[str, Any]] = {}
    rf = None
    if out is not None:
        header = {
            "scenario": scn.name,
            "source": path,
            "root_seed": root,
            "method": meth,
            "mismatch": None if mismatch is None else json.loads(json.dumps(mismatch, sort_keys=True)),
        }
        rf = RecordFile(out, header)
        if resume and rf.path.exists():
            done = {k: v for k, v in rf.read().items() if k < runs}
        else:
            rf.start()
    todo = [k for k in range(int(runs)) if k not in done]
    bar = _bar(progress, int(runs), len(done), scn.name)
    try:
        for rec in _execute(executor, todo, path, root, meth, mismatch):
            if rf is not None:
                rf.append(rec)
            done[rec["run"]] = rec
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    records = [done[k] for k in sorted(done)]
    elapsed = time.perf_counter() - t_start
    return Study(scn, root, meth, records, len(todo), elapsed, None if rf is None else rf.path)


def _execute(executor, todo, path, root, method, mismatch):
    if executor is None:
        for k in todo:
            yield run_one(path, k, root, method, mismatch)
        return
    futures = [executor.submit(run_one, path, k, root, method, mismatch) for k in todo]
    try:
        for fut in as_completed(futures):
            yield fut.result()
    finally:
        for fut in futures:
            fut.cancel()


def _bar(progress, total: int, initial: int, name: str):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=name, unit="run", dynamic_ncols=True, leave=True)
