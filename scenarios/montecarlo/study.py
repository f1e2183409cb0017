"""Monte Carlo studies: N independent runs of a scenario on any ``concurrent.futures.Executor``.

Seeds.  Run ``k`` of root seed ``root`` (the scenario's ``seed`` or ``--seed``)
simulates its monitored record from ``SeedSequence(root, spawn_key=(k,))`` and
its own nominal baseline record from ``SeedSequence(root, spawn_key=(k, 1_000_000))``
(:data:`BASELINE_KEY`), an independent child: today's data are compared with an
older nominal window, not with the same noise realisation.  Inside each,
:func:`mpm_testbed.scenarios.run.simulate_record` takes streams 0, 1, 2 (setpoints,
disturbance, noise) and 3 (the dither of an ``[excitation]`` table).  Any run can
therefore be recomputed alone (:func:`run_one`), and records do not depend on the
worker count, the executor or the completion order.

Records.  One :class:`.record.RunRecord` per run (:func:`run_one`), appended
and flushed to a JSON-lines file as each run finishes, after a header line
naming the study (:class:`RecordFile`); ``resume=True`` reads the file back (a
truncated last line from a crash is dropped), and only the missing runs are
computed.  A run that raises is recorded with its ``error`` and the study goes on.

What binds a record file to its study.  The header holds the scenario's name,
path, root seed, method and mismatch variant, the tool's version and a digest of
the *resolved* scenario (after ``extends``, with every default filled in; see
:func:`scenario_digest`), with one digest per part so a refusal can say what
changed.  Resuming after the scenario file was edited would otherwise mix runs
of two scenarios and score the old ones against the new truth; such a resume is
refused, as is one of a file written by another version.  Every record line is
validated (:meth:`.record.RunRecord.from_json`): a line that is not a record of
this study (not an object, a field missing or of the wrong type, a negative run
index, a seed not the study's) makes the resume fail with the file and line
number, since a damaged file cannot be trusted for the runs it seems to hold.
Records of run indices at or beyond ``runs`` (from a longer study of the same
scenario) stay in the file and are left out of the result.
"""

from __future__ import annotations

import json
import os
import time
import traceback
import warnings
from collections.abc import Iterator, Mapping
from concurrent.futures import Executor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mpm_testbed import diagnose
from mpm_testbed._warnings import MPMWarning

from ..digest import digest, floor_parts, scenario_digest, tool_version
from ..errors import FLOATING_POINT_WARNINGS, ScenarioError
from ..schema import Scenario, scenario_from_dict
from ..toml_io import read_toml
from .record import BASELINE_KEY, SIGNATURE_KEYS, RecordError, RunRecord

__all__ = [
    "BASELINE_KEY",
    "FORMAT",
    "RecordFile",
    "Study",
    "load_variant",
    "run_one",
    "run_seeds",
    "run_study",
    "scenario_digest",
    "strip_timings",
    "study_header",
    "tool_version",
]

# /2: the header binds the file to the resolved scenario's digest and the tool version;
# /3: a run tested against the study's noise floor keeps its verdict statistics (re-decidable offline)
FORMAT = "mpm-montecarlo/3"


def run_seeds(root: int, k: int) -> tuple[np.random.SeedSequence, np.random.SeedSequence]:
    """Seeds of run ``k``: monitored ``SeedSequence(root, spawn_key=(k,))``, baseline ``(k, 1_000_000)``."""
    return (
        np.random.SeedSequence(root, spawn_key=(k,)),
        np.random.SeedSequence(root, spawn_key=(k, BASELINE_KEY)),
    )


def _variant_key(mismatch: Mapping[str, Any] | None) -> str | None:
    return None if mismatch is None else json.dumps(mismatch, sort_keys=True)


_VALIDATED: dict[tuple[str, str], Scenario] = {}
_VALIDATED_MAX = 64


def load_variant(path: str | Path, mismatch: Mapping[str, Any] | None = None) -> Scenario:
    """The scenario at ``path``, its ``[mismatch]`` table replaced by ``mismatch`` when given.

    The files are read on every call and only the validation is cached, by content: a
    file edited between two calls (the two halves of a resumed study) is never served
    from the cache.
    """
    doc = read_toml(path)
    doc.setdefault("name", Path(path).stem)
    if mismatch is not None:
        doc["mismatch"] = json.loads(json.dumps(mismatch, sort_keys=True))
    key = (str(path), json.dumps(doc, sort_keys=True, default=repr))
    scn = _VALIDATED.get(key)
    if scn is None:
        scn = scenario_from_dict(doc, source=str(path))
        if len(_VALIDATED) >= _VALIDATED_MAX:
            _VALIDATED.clear()
        _VALIDATED[key] = scn
    return scn


def run_one(
    scenario_path: str,
    run_index: int,
    root_seed: int,
    method: str | None = None,
    mismatch: Mapping[str, Any] | None = None,
    null: Mapping[str, Any] | None = None,
    null_runs: int | None = None,
) -> RunRecord:
    """Run ``run_index`` of a study: simulate, identify, diagnose; its :class:`.record.RunRecord`.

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
    null : mapping, optional
        The study's measured noise floor (:meth:`diagnose.NullSpread.to_dict`, from
        :func:`study_null`); None measures it here (once per process) unless the
        scenario's ``null_runs`` is 0 (then the paper's levels I decide).
    null_runs : int, optional
        Override of the scenario's ``[diagnosis] null_runs`` (``mpm montecarlo --null-runs``).

    Returns
    -------
    RunRecord
        A failed run has its ``error`` (``"Type: message (file:line)"``) and no channels.
    """
    from ..run import run_scenario

    t0 = time.perf_counter()
    ss, bs = run_seeds(root_seed, run_index)
    head: dict[str, Any] = {
        "run": run_index,
        "root_seed": root_seed,
        "spawn_key": list(ss.spawn_key),
        "baseline_spawn_key": list(bs.spawn_key),
        "scenario": None,
        "method": method,
    }
    try:
        scn = load_variant(scenario_path, mismatch).with_overrides(method=method, null_runs=null_runs)
        head.update(scenario=scn.name, method=scn.method)
        with study_warnings():
            if null is None:  # a run recomputed alone measures the study's floor (cached per process)
                null = study_null(scenario_path, seed=root_seed, method=scn.method, null_runs=null_runs)
            floor = None if null is None else diagnose.NullSpread.from_dict(null)
            res = run_scenario(scn, seed=ss, baseline_seed=bs, null=floor)
        return _record(head, scn, res, t0)
    except Exception as exc:  # a failing run is a result of the study, not its end
        last = traceback.extract_tb(exc.__traceback__)[-1]
        err = f"{type(exc).__name__}: {exc} ({Path(last.filename).name}:{last.lineno})"
        return RunRecord(**head, error=err, timings={"total": round(time.perf_counter() - t0, 6)})


def _record(head: dict[str, Any], scn: Scenario, res, t0: float) -> RunRecord:
    """The :class:`RunRecord` of a finished run ``res`` (a :class:`..run.RunResult`)."""
    diag = res.diagnosis
    names = list(diag.channels)
    sig, base = res.signatures, res.baseline_signatures
    idx = {n: scn.model.channel_index(n) for n in names}
    warns = list(getattr(res.estimate, "warnings", ()))
    if res.baseline_estimate is not None:
        warns += [f"baseline: {w}" for w in getattr(res.baseline_estimate, "warnings", ())]
    timings = {k: round(v, 6) for k, v in res.timings.items()}
    timings["total"] = round(time.perf_counter() - t0, 6)
    return RunRecord(
        **head,
        channels={name: v.as_dict() for name, v in diag.channels.items()},
        h0_peak={n: float(sig.h0_peak[idx[n]]) for n in names},
        baseline=(
            None
            if base is None
            else {n: {k: _num(getattr(base, k)[idx[n]]) for k in SIGNATURE_KEYS} for n in names}
        ),
        conclusions=diag.conclusions(),
        # channels the model lacks: kept apart, so that every "channels" entry has signatures
        absent={name: a.as_dict() for name, a in diag.absent_channels.items()},
        warnings=warns,
        timings=timings,
        statistics=_floor_statistics(scn, res),
    )


def _floor_statistics(scn: Scenario, res) -> dict[str, Any] | None:
    """What the floor verdicts of ``res`` tested (None when the paper's levels I decided)."""
    if res.diagnosis.null is None or res.statistics is None:
        return None
    from ..record import structure_hints

    dc = structure_hints(scn.model, np.asarray(res.estimate.h)).get("dc_change")
    listed = None if dc is None else [[_finite(x) for x in row] for row in np.asarray(dc, float)]
    return {**res.statistics.as_dict(), "dc_change": listed}


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


@contextmanager
def study_warnings() -> Iterator[None]:
    """The warnings of a study's work on any executor: inf or NaN out of arithmetic is an error (a
    failed run, the same everywhere); the project's own warnings are ignored (a run's record keeps
    them as its warnings)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message=FLOATING_POINT_WARNINGS, category=RuntimeWarning)
        warnings.simplefilter("ignore", MPMWarning)
        yield


def null_one(
    scenario_path: str, k: int, root_seed: int, method: str | None = None, hold=None
) -> dict[str, Any]:
    """Nominal record ``k`` of a study's noise floor: its verdict statistics, as JSON-able lists.

    A top-level function of plain arguments, so it pickles to any worker; seeded by
    :func:`..floor.null_seed` from the study's root seed, so every executor gives the same floor;
    estimated with the floor's ``hold`` (:func:`hold_one`) when it has one."""
    from ..floor import null_draw, null_seed

    scn = load_variant(scenario_path).with_overrides(method=method)
    with study_warnings():
        return null_draw(scn, null_seed(root_seed, k), scn.method, hold).as_dict()


def hold_one(scenario_path: str, root_seed: int, method: str | None = None) -> dict[str, Any] | None:
    """The held hyperparameters of a study's noise floor (:func:`..floor.floor_hold`), None where its
    estimator holds none; a top-level function of plain arguments, as :func:`null_one`."""
    from ..floor import floor_hold, holds

    scn = load_variant(scenario_path).with_overrides(method=method)
    if not holds(scn, scn.method):
        return None
    with study_warnings():
        return floor_hold(scn, root_seed, scn.method)


# Floors already measured in this process, by what they depend on: the nominal and mismatch variants
# of one plant share theirs.
_NULLS: dict[str, dict[str, Any]] = {}


def _null_key(scn: Scenario, root: int, method: str) -> str:
    return digest(floor_parts(scn, root, method))


def study_null(
    scenario_path: str | Path,
    *,
    executor: Executor | None = None,
    seed: int | None = None,
    method=None,
    null_runs: int | None = None,
) -> dict[str, Any] | None:
    """The measured noise floor of a study (:meth:`diagnose.NullSpread.to_dict`), None without one.

    ``[diagnosis] null_runs`` nominal records, spread over ``executor``; shared by every run of the
    study (the floor is a property of the control loop and the estimator, not of a run).
    ``null_runs`` overrides the scenario's."""
    from ..floor import floor_estimator

    path = str(Path(scenario_path).resolve())
    scn = load_variant(path).with_overrides(seed=seed, method=method, null_runs=null_runs)
    if scn.null_runs == 0:
        return None
    key = _null_key(scn, scn.seed, scn.method)
    if key not in _NULLS:
        ks = range(scn.null_runs)
        if executor is None:
            hold = hold_one(path, scn.seed, scn.method)
            draws = [null_one(path, k, scn.seed, scn.method, hold) for k in ks]
        else:
            hold = executor.submit(hold_one, path, scn.seed, scn.method).result()
            futs = [executor.submit(null_one, path, k, scn.seed, scn.method, hold) for k in ks]
            draws = [f.result() for f in futs]
        stats = [diagnose.VerdictStatistics.from_dict(d) for d in draws]
        _NULLS[key] = diagnose.NullSpread.from_statistics(stats, floor_estimator(hold)).to_dict()
    return _NULLS[key]


def _num(v) -> float | int:
    return int(v) if isinstance(v, (np.integer, int)) else float(v)


def strip_timings(record: RunRecord) -> dict[str, Any]:
    """``record``'s JSON without its ``timings`` (the part that must be identical across executors)."""
    return record.to_json(timings=False)


def _changed(old: Any, new: Mapping[str, Any]) -> str:
    """What differs between two headers, in words (for the refusal of a resume)."""
    if not isinstance(old, dict):
        return f"its header is {old!r:.60}"
    if old.get("format") != new["format"]:
        return f"format {old.get('format')!r}, this version writes {new['format']!r}"
    what = []
    for key in ("scenario", "source", "root_seed", "method", "mismatch"):
        if old.get(key) != new[key]:
            what.append(f"{key} {old.get(key)!r} -> {new[key]!r}")
    od, nd = old.get("digest"), new["digest"]
    if isinstance(od, dict) and od != nd:
        op = od.get("parts")
        oparts: dict[str, Any] = op if isinstance(op, dict) else {}
        diff = sorted(k for k in set(oparts) | set(nd["parts"]) if oparts.get(k) != nd["parts"].get(k))
        what.append(
            "scenario content differs from the study's" + (f" (changed: {', '.join(diff)})" if diff else "")
        )
    elif od != nd:
        what.append("scenario content differs from the study's")
    if old.get("version") != new["version"]:
        what.append(f"written by mpm {old.get('version')}, this is mpm {new['version']}")
    return "; ".join(what) or "header differs"


def _header(scn: Scenario, path: str, mismatch: Mapping[str, Any] | None) -> dict[str, Any]:
    return {
        "scenario": scn.name,
        "source": path,
        "root_seed": scn.seed,
        "method": scn.method,
        "mismatch": None if mismatch is None else json.loads(json.dumps(mismatch, sort_keys=True)),
        "version": tool_version(),
        "digest": scenario_digest(scn),
    }


def study_header(
    scenario_path: str | Path,
    *,
    seed: int | None = None,
    method: str | None = None,
    mismatch: Mapping[str, Any] | None = None,
    null_runs: int | None = None,
) -> dict[str, Any]:
    """The header line a study of these arguments writes (and expects on resume)."""
    path = str(Path(scenario_path).resolve())
    scn = load_variant(path, mismatch).with_overrides(seed=seed, method=method, null_runs=null_runs)
    return {"format": FORMAT, **_header(scn, path, mismatch)}


class RecordFile:
    """The JSON-lines file of a study: a header line, then one record per finished run.

    Parameters
    ----------
    path : Path
        The file.
    header : dict
        What identifies the study (scenario, source, root seed, method, mismatch,
        version, digest); resuming a file with another header is an error.
    """

    def __init__(self, path: str | Path, header: dict[str, Any]) -> None:
        self.path = Path(path)
        self.header = {"format": FORMAT, **header}
        self.null: dict[str, Any] | None = None  # the study's noise floor, once read or written

    def read(self) -> dict[int, RunRecord]:
        """Finished records by run index; a truncated last line is dropped (and cut from the file).

        Raises
        ------
        ScenarioError
            The file is empty, of another study, or a line is not a valid record
            of this study (the message names the file and line number).
        """
        try:
            raw = self.path.read_bytes()
        except OSError as exc:
            raise ScenarioError(f"{self.path}: cannot read ({exc.strerror})") from None
        lines = raw.split(b"\n")
        good_end = len(raw) if raw.endswith(b"\n") else len(raw) - len(lines[-1])
        if not raw.endswith(b"\n"):
            lines = lines[:-1]  # the run being written when the study died
        numbered = [(n, ln) for n, ln in enumerate(lines, 1) if ln.strip()]
        if not numbered:
            raise ScenarioError(f"{self.path}: empty record file; remove it and start again")
        docs = []
        for n, ln in numbered:
            try:
                docs.append((n, json.loads(ln)))
            except (json.JSONDecodeError, UnicodeDecodeError):
                raise ScenarioError(
                    f"{self.path}: line {n} is not JSON; the file is damaged, remove it or use another --out"
                ) from None
        first = docs[0][1]
        head = first.get("header") if isinstance(first, dict) else first
        if head != self.header:
            raise ScenarioError(
                f"{self.path}: written by another study ({_changed(head, self.header)});"
                " use another --out or remove the file"
            )
        out: dict[int, RunRecord] = {}
        if isinstance(first, dict) and isinstance(first.get("null"), dict):
            self.null = first["null"]
        for n, d in docs[1:]:
            try:
                rec = RunRecord.from_json(d)
                self._check_belongs(rec)
            except RecordError as exc:
                raise ScenarioError(
                    f"{self.path}: line {n} is not a record of this study ({exc});"
                    " the file is damaged, remove it or use another --out"
                ) from None
            out.setdefault(rec.run, rec)
        if good_end != len(raw):
            with open(self.path, "r+b") as fh:
                fh.truncate(good_end)
        return out

    def _check_belongs(self, rec: RunRecord) -> None:
        """A valid record of *this* study: its seed, scenario and method (None: failed before loading)."""
        h = self.header
        if rec.root_seed != h["root_seed"]:
            raise RecordError(f"root_seed = {rec.root_seed}, the study's is {h['root_seed']}")
        for key in ("scenario", "method"):
            got = getattr(rec, key)
            if got is not None and got != h[key]:
                raise RecordError(f"{key} = {got!r}, the study's is {h[key]!r}")

    def start(self, null: dict[str, Any] | None = None) -> None:
        """Create the file with its header and the study's measured noise floor (the directory too)."""
        first: dict[str, Any] = {"header": self.header}
        if null is not None:
            first["null"] = null
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "x", encoding="utf-8") as fh:
                fh.write(json.dumps(first, allow_nan=True) + "\n")
            self.null = null
        except FileExistsError:
            raise ScenarioError(
                f"{self.path}: exists; pass --resume to complete that study or choose another --out"
            ) from None
        except OSError as exc:
            raise ScenarioError(f"{self.path}: cannot write ({exc.strerror})") from None

    def append(self, record: RunRecord) -> None:
        """Append one record and flush it to disk (a crash loses no finished run)."""
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(record.to_json(), allow_nan=True) + "\n")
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
    records : list of RunRecord
        One per run, sorted by run index.
    computed : int
        Runs computed by this call (the others were read back by ``resume``).
    elapsed : float
        Wall-clock seconds of this call.
    path : Path or None
        The record file.
    null : dict or None
        The study's measured noise floor (:meth:`diagnose.NullSpread.to_dict`; None: the paper's
        levels I decided), the one every run was tested against.
    """

    scenario: Scenario
    root_seed: int
    method: str
    records: list[RunRecord]
    computed: int
    elapsed: float
    path: Path | None = None
    null: dict[str, Any] | None = None

    @property
    def errors(self) -> list[RunRecord]:
        """The records of failed runs."""
        return [r for r in self.records if r.error is not None]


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
    null_runs: int | None = None,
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
    null_runs : int, optional
        Override ``[diagnosis] null_runs`` (in the file's digest: a resume with another is refused).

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
    scn = load_variant(path, mismatch).with_overrides(seed=seed, method=method, null_runs=null_runs)
    root, meth = scn.seed, scn.method
    done: dict[int, RunRecord] = {}
    rf = None if out is None else RecordFile(out, _header(scn, path, mismatch))
    if rf is not None and resume and rf.path.exists():
        done = {k: v for k, v in rf.read().items() if k < runs}
    elif rf is not None and rf.path.exists():
        rf.start()  # refuses the existing file before any work
    todo = [k for k in range(int(runs)) if k not in done]
    null = None if rf is None else rf.null
    if null is None and todo:
        try:
            null = study_null(path, executor=executor, seed=root, method=meth, null_runs=scn.null_runs)
        except Exception:
            null = None
    if rf is not None and not rf.path.exists():
        rf.start(null)
    bar = _bar(progress, int(runs), len(done), scn.name)
    try:
        for rec in _execute(executor, todo, path, root, meth, mismatch, null, null_runs):
            if rf is not None:
                rf.append(rec)
            done[rec.run] = rec
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    records = [done[k] for k in sorted(done)]
    elapsed = time.perf_counter() - t_start
    return Study(scn, root, meth, records, len(todo), elapsed, None if rf is None else rf.path, null)


def _execute(executor, todo, path, root, method, mismatch, null, null_runs=None):
    # the override of null_runs is passed only when given: without one, the calls are as before it existed
    kw = {} if null_runs is None else {"null_runs": null_runs}
    if executor is None:
        for k in todo:
            yield run_one(path, k, root, method, mismatch, null, **kw)
        return
    # Each future is let go as soon as its record is out: a Dask worker keeps a result in its
    # memory while any reference to its future lives, so holding them all would grow every
    # worker by one record per run until the study ends.
    pending = {executor.submit(run_one, path, k, root, method, mismatch, null, **kw) for k in todo}
    try:
        for fut in as_completed(pending):
            pending.discard(fut)
            rec = fut.result()
            del fut
            yield rec
    finally:
        for fut in pending:
            fut.cancel()


def _bar(progress, total: int, initial: int, name: str):
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=name, unit="run", dynamic_ncols=True, leave=True)
