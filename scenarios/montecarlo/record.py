"""The record of one Monte Carlo run: a frozen :class:`RunRecord` and its JSON-lines form.

A record is written as one JSON object per line of a study's record file (see
:mod:`.study`) and read back on ``--resume`` and by every consumer of a study
(rates, calibration, threshold sweeps).  :meth:`RunRecord.from_json` validates
every field, so a damaged or hand-edited line is refused with a
:class:`RecordError` naming what is wrong instead of being counted: a record
file is the evidence behind a detection rate, and a line that cannot be trusted
makes the whole file untrustworthy (the caller names the file and line).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from mpm_testbed.diagnose.null import RESPONSE_STATISTICS, STATISTICS

from ..errors import ScenarioError

__all__ = ["BASELINE_KEY", "CHANNEL_KEYS", "SIGNATURE_KEYS", "STATISTIC_KEYS", "RecordError", "RunRecord"]

# spawn key of run k's baseline seed: (k, BASELINE_KEY), an independent child of the root
BASELINE_KEY = 1_000_000

SIGNATURE_KEYS = ("eta", "sigma", "alpha", "beta")
# what diagnose.ChannelVerdict.as_dict() writes per channel
CHANNEL_KEYS = (*SIGNATURE_KEYS, "I_eta", "I_alpha", "I_beta", "mismatch", "delay", "time_constant", "gain")
_VERDICT_KEYS = ("mismatch", "delay", "time_constant", "gain")
# what diagnose.VerdictStatistics.as_dict() writes (each an (outputs, inputs) matrix, NaN as null)
STATISTIC_KEYS = STATISTICS
# written only where they apply: the DC-gain change of the structure check, the record's own delay error
_OPTIONAL_STATISTICS = ("dc_change", "delay_stderr", "stderr_scale")


class RecordError(ScenarioError):
    """A record that is not a valid run record (the message names the field)."""


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    # NaN and inf are legitimate signatures (written with allow_nan)
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _need(ok: bool, msg: str) -> None:
    if not ok:
        raise RecordError(msg)


def _spawn_key(name: str, v: Any, want: list[int]) -> list[int]:
    _need(isinstance(v, list) and all(_is_int(x) for x in v), f"{name} must be a list of whole numbers")
    _need(v == want, f"{name} = {v}, expected {want} for this run")
    return list(v)


def _channels(v: Any) -> dict[str, dict[str, Any]]:
    _need(isinstance(v, dict) and bool(v), "channels must be a non-empty object")
    out: dict[str, dict[str, Any]] = {}
    for name, ch in v.items():
        _need(isinstance(ch, dict), f"channels.{name} must be an object")
        missing = [k for k in CHANNEL_KEYS if k not in ch]
        _need(not missing, f"channels.{name} lacks {', '.join(missing)}")
        for k in CHANNEL_KEYS:
            if k in _VERDICT_KEYS:
                _need(
                    isinstance(ch[k], (str, bool)),
                    f"channels.{name}.{k} must be a verdict, got {ch[k]!r}",
                )
            else:
                _need(_is_num(ch[k]), f"channels.{name}.{k} must be a number, got {ch[k]!r}")
        out[name] = dict(ch)
    return out


def _per_channel_numbers(name: str, v: Any, channels: Mapping[str, Any], keys: Sequence[str] | None):
    _need(isinstance(v, dict), f"{name} must be an object")
    _need(set(v) == set(channels), f"{name} must name the same channels as channels")
    for c, x in v.items():
        if keys is None:
            _need(_is_num(x), f"{name}.{c} must be a number, got {x!r}")
        else:
            _need(
                isinstance(x, dict) and all(_is_num(x.get(k)) for k in keys), f"{name}.{c} lacks a signature"
            )
    return dict(v)


def _matrix(name: str, v: Any, shape: tuple[int, int] | None) -> tuple[int, int]:
    """Check an ``(outputs, inputs)`` matrix of numbers or nulls; its shape (``shape`` if given)."""
    ok = isinstance(v, list) and bool(v) and all(isinstance(r, list) and r for r in v)
    _need(ok, f"{name} must be a matrix (a list of rows)")
    got = (len(v), len(v[0]))
    _need(all(len(r) == got[1] for r in v), f"{name}: rows of different lengths")
    _need(shape is None or got == shape, f"{name}: {got[0]}x{got[1]}, expected the shape of statistics.gain")
    _need(all(x is None or _is_num(x) for r in v for x in r), f"{name} must hold numbers or null")
    return got


def _statistics(v: Any) -> dict[str, Any]:
    """The verdict statistics of a floor run (``statistics``): every key a matrix of one shape."""
    _need(isinstance(v, dict), "statistics must be an object")
    missing = [k for k in STATISTIC_KEYS if k not in v]
    _need(not missing, f"statistics lacks {', '.join(missing)}")
    extra = [k for k in v if k not in (*STATISTIC_KEYS, *_OPTIONAL_STATISTICS, "response")]
    if extra:
        raise RecordError(f"statistics has unknown key {extra[0]!r}")
    shape = None
    for k in STATISTIC_KEYS:
        shape = _matrix(f"statistics.{k}", v[k], shape)
    for k in _OPTIONAL_STATISTICS:
        if v.get(k) is not None:
            _matrix(f"statistics.{k}", v[k], shape)
    response = v.get("response")
    if response is not None:  # per statistic, the estimator's response (scenarios.response)
        _need(isinstance(response, dict), "statistics.response must be an object")
        for k, m in response.items():
            _need(k in RESPONSE_STATISTICS, f"statistics.response has unknown key {k!r}")
            _matrix(f"statistics.response.{k}", m, shape)
    return dict(v)


@dataclass(frozen=True, eq=True)
class RunRecord:
    """What one run of a study produced (the JSON object of :func:`.study.run_one`).

    Attributes
    ----------
    run : int
        Run index k >= 0.
    root_seed : int
        The study's root seed.
    spawn_key, baseline_spawn_key : list of int
        ``[k]`` and ``[k, BASELINE_KEY]``: the run's seeds (:func:`.study.run_seeds`).
    scenario : str or None
        Scenario name (None if the scenario did not load in the worker).
    method : str or None
        Identification method.
    error : str or None
        None, or ``"Type: message (file:line)"`` for a failed run.
    channels : dict or None
        Per channel: η, σ, α, β, I^η, I^α, I^β and the four verdicts (None for a failed run).
    h0_peak : dict or None
        Per channel: the peak |h0| the signatures are scaled by.
    baseline : dict or None
        Per channel: η, σ, α, β of the run's nominal baseline (None without one).
    conclusions : dict or None
        Paper-style conclusions ``{channel: [changed parameters]}``.
    absent : dict
        Per channel the model lacks: its status (``absent`` | ``appeared``), identified gain and
        standard error, the test statistic and its level; written only when the model lacks one.
    warnings : list of str
        The estimator's warnings (baseline ones prefixed ``baseline:``).
    statistics : dict or None
        What a measured noise floor tested (:meth:`diagnose.VerdictStatistics.as_dict`: each of
        :data:`STATISTIC_KEYS` as an ``(outputs, inputs)`` matrix, null where it does not apply)
        and ``dc_change`` (null for an FOPTD model): with the study's floor they re-decide the run
        under other levels or tolerances without re-running it.  None without a floor.
    timings : dict of str to float
        Seconds per stage and ``total``; the only part that differs between executors.
    """

    run: int
    root_seed: int
    spawn_key: list[int]
    baseline_spawn_key: list[int]
    scenario: str | None
    method: str | None
    error: str | None = None
    channels: dict[str, dict[str, Any]] | None = None
    h0_peak: dict[str, float] | None = None
    baseline: dict[str, dict[str, float]] | None = None
    conclusions: dict[str, list[str]] | None = None
    absent: dict[str, dict[str, Any]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    statistics: dict[str, Any] | None = None

    @property
    def ok(self) -> bool:
        """True when the run finished (no error)."""
        return self.error is None

    def to_json(self, *, timings: bool = True) -> dict[str, Any]:
        """The JSON object of this record (key order as written since the first format)."""
        doc: dict[str, Any] = {
            "run": self.run,
            "root_seed": self.root_seed,
            "spawn_key": list(self.spawn_key),
            "baseline_spawn_key": list(self.baseline_spawn_key),
            "scenario": self.scenario,
            "method": self.method,
            "error": self.error,
        }
        if self.error is None:
            doc.update(
                channels=self.channels,
                h0_peak=self.h0_peak,
                baseline=self.baseline,
                conclusions=self.conclusions,
                warnings=list(self.warnings),
            )
            if self.absent:
                doc["absent"] = self.absent
            if self.statistics is not None:
                doc["statistics"] = self.statistics
        if timings:
            doc["timings"] = dict(self.timings)
        return doc

    @classmethod
    def from_json(cls, doc: Any) -> RunRecord:
        """Validate a parsed JSON object and build the record.

        Parameters
        ----------
        doc : object
            What ``json.loads`` gave for one record line.

        Raises
        ------
        RecordError
            One line naming the first field that is missing or wrong.
        """
        _need(isinstance(doc, dict), f"expected a JSON object, got {type(doc).__name__} {doc!r:.40}")
        _need("run" in doc, "missing 'run'")
        run = doc["run"]
        _need(_is_int(run) and run >= 0, f"run = {run!r}; a run index is a whole number >= 0")
        for key in ("root_seed", "spawn_key", "baseline_spawn_key", "error"):
            _need(key in doc, f"missing {key!r}")
        root = doc["root_seed"]
        _need(_is_int(root) and root >= 0, f"root_seed = {root!r}; expected a whole number >= 0")
        sk = _spawn_key("spawn_key", doc["spawn_key"], [run])
        bsk = _spawn_key("baseline_spawn_key", doc["baseline_spawn_key"], [run, BASELINE_KEY])
        for key in ("scenario", "method"):
            _need(doc.get(key) is None or isinstance(doc[key], str), f"{key} must be a string or null")
        err = doc["error"]
        _need(err is None or isinstance(err, str), "error must be a string or null")
        timings = doc.get("timings", {})
        _need(
            isinstance(timings, dict) and all(_is_num(v) for v in timings.values()),
            "timings must be an object of numbers",
        )
        common = dict(
            run=run,
            root_seed=root,
            spawn_key=sk,
            baseline_spawn_key=bsk,
            scenario=doc.get("scenario"),
            method=doc.get("method"),
            error=err,
            timings=dict(timings),
        )
        if err is not None:
            return cls(**common)
        for key in ("channels", "h0_peak", "baseline", "conclusions", "warnings"):
            _need(key in doc, f"missing {key!r} (a run without error has it)")
        channels = _channels(doc["channels"])
        peak = _per_channel_numbers("h0_peak", doc["h0_peak"], channels, None)
        base = doc["baseline"]
        if base is not None:
            base = _per_channel_numbers("baseline", base, channels, SIGNATURE_KEYS)
        concl = doc["conclusions"]
        _need(
            isinstance(concl, dict)
            and all(isinstance(v, list) and all(isinstance(p, str) for p in v) for v in concl.values()),
            "conclusions must map channels to lists of parameter names",
        )
        absent = doc.get("absent", {})
        _need(
            isinstance(absent, dict) and all(isinstance(v, dict) and "status" in v for v in absent.values()),
            "absent must map channels to objects with a status",
        )
        warns = doc["warnings"]
        _need(isinstance(warns, list) and all(isinstance(w, str) for w in warns), "warnings must be strings")
        stats = doc.get("statistics")
        return cls(
            statistics=None if stats is None else _statistics(stats),
            **common,
            channels=channels,
            h0_peak=peak,
            baseline=base,
            conclusions={k: list(v) for k, v in concl.items()},
            absent=dict(absent),
            warnings=list(warns),
        )

    def total_seconds(self) -> float:
        """Wall-clock seconds of the run (NaN when not recorded)."""
        t = self.timings.get("total")
        return float(t) if t is not None else math.nan
