"""The scenario schema: a TOML file becomes a validated, frozen :class:`Scenario`.

A scenario file has these tables (all keys are checked; unknown keys are errors)::

    name = "table2"                 # optional, defaults to the file stem
    description = "..."             # optional
    extends = "../wood_berry.toml"  # optional base file, merged table by table
    seed = 1                        # root seed of every random stream
    samples = 3000                  # record length

    [model]          # the control model P0
    sample_time, inputs, outputs, gain, time_constant, delay
    [disturbance]    # optional unmeasured disturbance block D and its signal
    inputs, gain, time_constant, delay, signal = {kind = ..., ...}
    [noise]          std = 0.032          (scalar or one per output)
    [setpoints]      kind = "random_steps" | "piecewise" | "prbs", and its parameters
    [mismatch]       the plant is the model perturbed by these relative changes:
                     gain / time_constant / delay / delay_samples as (outputs, inputs) matrices,
                     or per channel: p12 = {time_constant = 0.5, delay_samples = 1}
                     (channels ``p12``, ``p10_3`` past 9, or tag names ``"R->yT"``)
    [mpc]            MPC settings (see mpc.MPCSettings)
    [identification] method = "kernel", lags = 80, options = {...}
    [diagnosis]      baseline = "nominal" | "model", thresholds = {...}, tolerance = {...}
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mpm_testbed import sim

from .errors import ScenarioError
from .toml_io import check_keys, read_toml, show

__all__ = ["Scenario", "SignalSpec", "load_scenario", "scenario_from_dict"]

_TOP = {
    "name",
    "description",
    "seed",
    "samples",
    "model",
    "disturbance",
    "noise",
    "setpoints",
    "mismatch",
    "mpc",
    "identification",
    "diagnosis",
}
# the keys a [model] table may have (scenario and model files alike)
MODEL_KEYS = {"kind", "sample_time", "inputs", "outputs", "gain", "time_constant", "delay"}
MODEL_KEYS |= {"channels", "file"}  # kind = "transfer_function" / "step_response"
_DIST = {"inputs", "gain", "time_constant", "delay", "signal"}
_PARAMS = ("gain", "time_constant", "delay", "delay_samples")
# further relative changes a [mismatch] may give channels of other types (sim.ChannelModel.perturbed)
_SHAPE_PARAMS = ("time_constant2", "lead", "natural_frequency", "damping")
_SIGNAL_KEYS = {
    "random_steps": {"amplitude", "dwell"},
    "piecewise": {"steps"},
    "prbs": {"amplitude", "clock"},
    "white": {"std"},
    "given": {"values"},
}
_SETPOINT_KINDS = ("random_steps", "piecewise", "prbs")
_DIST_KINDS = ("random_steps", "white", "given")
# Larger magnitudes are typos, and squaring them in a regression overflows (the CSV reader's rule too).
MAX_MAGNITUDE = 1e100


@dataclass(frozen=True)
class SignalSpec:
    """A signal generator from a scenario file: ``kind`` plus its parameters."""

    kind: str
    params: dict[str, Any] = field(default_factory=dict)

    def generate(self, n_samples: int, channels: int, rng: np.random.Generator) -> np.ndarray:
        """The signal, ``(n_samples, channels)``; deterministic given ``rng``'s state."""
        p = self.params
        if self.kind == "random_steps":
            return sim.random_steps(n_samples, p["amplitude"], p["dwell"], rng, channels=channels)
        if self.kind == "prbs":
            return sim.prbs(n_samples, p["amplitude"], p["clock"], rng, channels=channels)
        if self.kind == "white":
            return sim.white(n_samples, p["std"], rng, channels=channels)
        if self.kind == "piecewise":
            out = sim.piecewise_constant(n_samples, p["steps"])
        else:  # given
            out = np.asarray(p["values"], dtype=float)
            if out.ndim == 1:
                out = out[:, None]
            if out.shape[0] < n_samples:
                raise ScenarioError(f"signal values: {out.shape[0]} samples given, {n_samples} needed")
            out = out[:n_samples]
        if out.shape[1] != channels:
            raise ScenarioError(f"signal: has {out.shape[1]} channels, expected {channels}")
        return out


@dataclass(frozen=True, eq=False)
class Scenario:
    """A fully validated scenario.

    Attributes
    ----------
    model : sim.FOPTDModel or sim.ChannelModel
        The control model P0 (what the MPC and the diagnosis use).
    plant : sim.FOPTDModel or sim.ChannelModel
        The true plant P = P0 perturbed by ``mismatch``.
    mismatch : dict of str -> (outputs, inputs) ndarray
        The injected relative changes ``gain``, ``time_constant``, ``delay`` and
        the whole-sample ``delay_samples`` (the truth a Monte Carlo study scores against).
    """

    name: str
    description: str
    seed: int
    samples: int
    model: sim.FOPTDModel | sim.ChannelModel
    plant: sim.FOPTDModel | sim.ChannelModel
    mismatch: dict[str, np.ndarray]
    disturbance_model: sim.FOPTDModel | None
    disturbance_signal: SignalSpec | None
    noise_std: np.ndarray
    setpoints: SignalSpec
    mpc: dict[str, Any]
    method: str
    lags: int
    identification_options: dict[str, Any]
    baseline: str
    thresholds: dict[str, Any]
    tolerance: dict[str, Any]
    source: str = "<dict>"

    @property
    def delay_shift(self) -> np.ndarray:
        """Injected delay change in whole samples, ``(outputs, inputs)`` int."""
        return (self.plant.delay_samples - self.model.delay_samples).astype(int)

    def with_overrides(self, *, seed: int | None = None, method: str | None = None) -> Scenario:
        """A copy with another seed and/or identification method (CLI flags)."""
        from dataclasses import replace

        kw: dict[str, Any] = {}
        if seed is not None:
            kw["seed"] = _seed("--seed", seed)
        if method is not None:
            kw["method"] = parse_method("--method", method)
        return replace(self, **kw)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file (with its ``extends`` chain).

    Raises
    ------
    ScenarioError
        One line naming the file, the key and the problem.
    """
    path = Path(path)
    doc = read_toml(path)
    doc.setdefault("name", path.stem)
    return scenario_from_dict(doc, source=str(path))


def _seed(where: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise ScenarioError(f"{where}: expected a whole number >= 0, got {show(v)}")
    return int(v)


def parse_method(where: str, v) -> str:
    """``v`` if it names an identification method (built in, or ``package.module:function``)."""
    from mpm_testbed.identify import METHODS

    if not isinstance(v, str) or not (v in METHODS or re.fullmatch(r"[\w.]+:\w+", v)):
        raise ScenarioError(
            f"{where}: unknown method {show(v)}; use one of {', '.join(METHODS)} or package.module:function"
        )
    return v


def parse_model(where: str, t: dict, *, outputs=None, ts=None) -> sim.FOPTDModel | sim.ChannelModel:
    """The model of a ``[model]``-like table, every error prefixed with ``where``.

    ``kind = "foptd"`` (default): an FOPTD matrix; "transfer_function" / "step_response":
    a :class:`sim.ChannelModel` (see :mod:`scenarios.model_table`).
    """
    if t.get("kind", "foptd") != "foptd":
        from .model_table import parse_channel_model

        return parse_channel_model(where, t)
    for key in ("channels", "file"):
        if key in t:
            raise ScenarioError(f"{where}: {key!r} needs kind = 'transfer_function' or 'step_response'")
    for key in ("gain", "time_constant", "delay"):
        if key not in t:
            raise ScenarioError(f"{where}: missing required key {show(key)}")
    try:
        return sim.FOPTDModel(
            gain=t["gain"],
            time_constant=t["time_constant"],
            delay=t["delay"],
            sample_time=ts if ts is not None else t.get("sample_time", 1.0),
            input_names=t.get("inputs"),
            output_names=outputs if outputs is not None else t.get("outputs"),
        )
    except (sim.SimError, TypeError) as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def _signal(where: str, t, kinds) -> SignalSpec:
    t = check_keys(where, t, {"kind"} | set().union(*(_SIGNAL_KEYS[k] for k in kinds)))
    kind = t.pop("kind", None)
    if kind not in kinds:
        raise ScenarioError(f"{where}: kind = {show(kind)}; use one of {', '.join(kinds)}")
    allowed = _SIGNAL_KEYS[kind]
    check_keys(f"{where} (kind {show(kind)})", t, allowed)
    for k in sorted(allowed):
        if k not in t:
            raise ScenarioError(f"{where}: kind {show(kind)} needs key {show(k)}")
    if kind == "given":
        t["values"] = _given_values(where, t["values"])
    return SignalSpec(kind, t)


def _given_values(where: str, v) -> list:
    """The ``values`` of a ``given`` signal: a list of numbers (one channel) or of equal-length rows."""
    try:
        arr = np.array(v, dtype=float)
    except (TypeError, ValueError, OverflowError):
        arr = None
    ok = arr is not None and arr.ndim in (1, 2) and arr.size > 0 and not isinstance(v, (str, bool))
    if ok and any(isinstance(x, (str, bool)) for x in np.array(v, dtype=object).ravel()):
        ok = False
    if not ok:
        raise ScenarioError(
            f"{where}: values must be a list of numbers (or of rows, one number per channel), got {show(v)}"
        )
    if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > MAX_MAGNITUDE):
        k = int(np.flatnonzero(~np.isfinite(arr.ravel()) | (np.abs(arr.ravel()) > MAX_MAGNITUDE))[0])
        raise ScenarioError(
            f"{where}: values[{k}] = {arr.ravel()[k]:g}; every value must be finite"
            f" and within ±{MAX_MAGNITUDE:g}"
        )
    return arr.tolist()


def check_response_within_lags(where: str, model: sim.FOPTDModel, lags: int, what: str) -> None:
    """Refuse a channel whose response falls outside the ``lags`` Markov parameters altogether.

    The diagnosis compares the first ``lags`` Markov parameters of each channel with the
    model's; a channel whose delay is ``lags`` samples or more, or whose time constant is so
    long that ``exp(-Ts/T)`` rounds to 1 (its Markov parameters are 0 in floating point), has
    nothing there: it would be read as a lost gain, or vanish from the results.
    """
    h = model.markov(lags)
    if not isinstance(model, sim.FOPTDModel):
        for i, j in zip(*np.nonzero(model.active & ~np.any(h, axis=0)), strict=True):
            raise ScenarioError(
                f"{where}: the {what}'s response of {sim.channel_name(i, j)} starts after"
                f" {model.delay_samples[i, j]} samples, not within lags = {lags}; raise [identification] lags"
            )
        return
    for i, j in zip(*np.nonzero(model.gain), strict=True):
        if np.any(h[:, i, j]):
            continue
        name = sim.channel_name(i, j)
        d = float(model.delay[i, j]) / model.sample_time
        tau = float(model.time_constant[i, j])
        if d >= lags:
            need = f"{d + np.ceil(tau / model.sample_time) + 1:.0f}"
            d = f"{d:.0f}"
            raise ScenarioError(
                f"{where}: the {what}'s delay of {name} is {d} samples, not within lags = {lags};"
                f" raise [identification] lags to at least {need} (its delay plus one time constant)"
            )
        raise ScenarioError(
            f"{where}: time_constant of {name} = {tau:g} is so long against sample_time ="
            f" {model.sample_time:g} that its response is zero in floating point; give a real time constant"
        )


def _mismatch(where: str, t, model: sim.FOPTDModel | sim.ChannelModel) -> dict[str, np.ndarray]:
    ny, nu = model.shape
    params = _PARAMS if isinstance(model, sim.FOPTDModel) else _PARAMS + _SHAPE_PARAMS
    t = check_keys(where, t, AnyKeys())  # each key is a parameter or names a channel
    out = {p: np.zeros((ny, nu)) for p in params}
    given = {p: np.zeros((ny, nu), dtype=bool) for p in params}
    named: dict[tuple[int, int], str] = {}
    for key, val in t.items():
        if key in params:
            try:
                arr = np.broadcast_to(np.array(val, dtype=float), (ny, nu))
            except (TypeError, ValueError, OverflowError):
                raise ScenarioError(
                    f"{where}: {key} must be a number or a {ny}x{nu} matrix, got {show(val)}"
                ) from None
            out[key] = out[key] + arr
            given[key][:] = True
            continue
        i, j = _channel_key(where, key, model)
        if (i, j) in named:
            raise ScenarioError(f"{where}: keys {show(named[i, j])} and {show(key)} name the same channel")
        named[i, j] = key
        ch = check_keys(f"{where}.{key}", val, set(params))
        for p, v in ch.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ScenarioError(f"{where}.{key}: {p} must be a number, got {show(v)}")
            if given[p][i, j]:
                raise ScenarioError(f"{where}: {p} of {key} given twice (matrix and channel table)")
            out[p][i, j] = float(v)
    for p in params:
        if not np.all(np.isfinite(out[p])):
            raise ScenarioError(f"{where}: {p} must be finite")
    # only the shape changes given: FOPTD-style truth and records keep their four keys
    return {p: v for p, v in out.items() if p in _PARAMS or given[p].any() or np.any(v)}


def _channel_key(where: str, key: str, model: sim.FOPTDModel) -> tuple[int, int]:
    """The channel a ``[mismatch]`` key names (``p12``, ``p10_3`` or ``"R->yT"``), or a ScenarioError."""
    try:
        return model.channel_index(key)
    except sim.ChannelNameError as exc:
        params = ", ".join(_PARAMS)
        raise ScenarioError(
            f"{where}: unknown key {show(key)}: {exc.reason}; matrix keys: {params}"
        ) from None


def parse_name_and_description(where: str, doc: dict[str, Any], default: str) -> tuple[str, str]:
    """The optional ``name`` (non-empty string) and ``description`` (string) of a document."""
    name = doc.get("name", default)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{where}: name must be a non-empty string, got {show(name)}")
    desc = doc.get("description", "")
    if not isinstance(desc, str):
        raise ScenarioError(f"{where}: description must be a string")
    return name, desc


def scenario_from_dict(doc: dict[str, Any], *, source: str = "<dict>") -> Scenario:
    """Validate a parsed scenario document (see the module docstring for the schema)."""
    doc = check_keys(source, doc, _TOP)
    w = source
    name, desc = parse_name_and_description(w, doc, "scenario")
    seed = _seed(f"{w}: seed", doc.get("seed", 0))
    samples = doc.get("samples", 3000)
    if isinstance(samples, bool) or not isinstance(samples, int) or not 10 <= samples <= 10_000_000:
        raise ScenarioError(f"{w}: samples = {show(samples)}; give a whole number from 10 to 10000000")

    if "model" not in doc:
        raise ScenarioError(f"{w}: missing the [model] table")
    mt = check_keys(f"{w}: [model]", doc["model"], MODEL_KEYS)
    model = parse_model(f"{w}: [model]", mt)

    mism = _mismatch(f"{w}: [mismatch]", doc.get("mismatch", {}), model)
    try:
        plant = model.perturbed(**mism)
    except sim.SimError as exc:
        raise ScenarioError(f"{w}: [mismatch] {exc}") from None

    dist_model = dist_sig = None
    if "disturbance" in doc:
        dt = check_keys(f"{w}: [disturbance]", doc["disturbance"], _DIST)
        dist_model = parse_model(f"{w}: [disturbance]", dt, outputs=model.output_names, ts=model.sample_time)
        if "signal" not in dt:
            raise ScenarioError(f"{w}: [disturbance] missing required key 'signal'")
        dist_sig = _signal(f"{w}: [disturbance.signal]", dt["signal"], _DIST_KINDS)

    nt = check_keys(f"{w}: [noise]", doc.get("noise", {}), {"std"})
    try:
        noise = np.broadcast_to(np.array(nt.get("std", 0.0), dtype=float), (model.n_outputs,)).copy()
    except (TypeError, ValueError, OverflowError):
        raise ScenarioError(
            f"{w}: [noise] std must be a number or {model.n_outputs} numbers, got {show(nt.get('std'))}"
        ) from None
    if not np.all(np.isfinite(noise)) or np.any(noise < 0):
        raise ScenarioError(f"{w}: [noise] std must be finite and >= 0, got {noise.tolist()}")
    if np.any(noise > MAX_MAGNITUDE):
        raise ScenarioError(
            f"{w}: [noise] std = {noise.max():g} is beyond {MAX_MAGNITUDE:g}; squaring such outputs"
            " in a regression overflows: rescale the outputs"
        )

    if "setpoints" not in doc:
        raise ScenarioError(f"{w}: missing the [setpoints] table")
    sp = _signal(f"{w}: [setpoints]", doc["setpoints"], _SETPOINT_KINDS)

    mpc_t = check_keys(f"{w}: [mpc]", doc.get("mpc", {}), _mpc_keys())
    _check_mpc(f"{w}: [mpc]", mpc_t, model)

    it = check_keys(f"{w}: [identification]", doc.get("identification", {}), {"method", "lags", "options"})
    method = parse_method(f"{w}: [identification] method", it.get("method", "kernel"))
    lags = it.get("lags", 80)
    if isinstance(lags, bool) or not isinstance(lags, int) or not 2 <= lags <= samples // 4:
        raise ScenarioError(
            f"{w}: [identification] lags = {show(lags)};"
            f" give a whole number from 2 to samples/4 = {samples // 4}"
        )
    opts = check_keys(f"{w}: [identification] options", it.get("options", {}), AnyKeys())
    check_response_within_lags(f"{w}: [model]", model, lags, "model")
    check_response_within_lags(f"{w}: [mismatch]", plant, lags, "plant")

    dg = check_keys(f"{w}: [diagnosis]", doc.get("diagnosis", {}), {"baseline", "thresholds", "tolerance"})
    baseline = dg.get("baseline", "nominal")
    if baseline not in ("nominal", "model"):
        raise ScenarioError(f"{w}: [diagnosis] baseline = {show(baseline)}; use 'nominal' or 'model'")
    thr = check_keys(f"{w}: [diagnosis] thresholds", dg.get("thresholds", {}), AnyKeys())
    tol = check_keys(f"{w}: [diagnosis] tolerance", dg.get("tolerance", {}), AnyKeys())
    check_diagnosis(f"{w}: [diagnosis]", thr, tol)

    return Scenario(
        name=name,
        description=desc,
        seed=seed,
        samples=samples,
        model=model,
        plant=plant,
        mismatch=mism,
        disturbance_model=dist_model,
        disturbance_signal=dist_sig,
        noise_std=noise,
        setpoints=sp,
        mpc=mpc_t,
        method=method,
        lags=lags,
        identification_options=opts,
        baseline=baseline,
        thresholds=thr,
        tolerance=tol,
        source=source,
    )


class AnyKeys(frozenset):
    """Key set that admits any key (checked later by the consuming settings object)."""

    def __contains__(self, item) -> bool:  # type: ignore[override]
        return True


def _mpc_keys() -> set[str]:
    from dataclasses import fields

    from mpm_testbed.mpc import MPCSettings

    return {f.name for f in fields(MPCSettings) if f.init}


def _check_mpc(where: str, table: dict, model: sim.FOPTDModel) -> None:
    from mpm_testbed.mpc import MPC, MPCSettings

    try:
        MPC(model, MPCSettings.from_dict(table))
    except ValueError as exc:
        raise ScenarioError(f"{where} {exc}") from None


def check_diagnosis(where: str, thresholds: dict, tolerance: dict) -> None:
    """Validate a ``[diagnosis]`` table's ``thresholds`` and ``tolerance`` (ScenarioError if not)."""
    from mpm_testbed.diagnose import Thresholds

    from .tolerance import ToleranceSpec

    try:
        Thresholds.from_dict(thresholds)
    except ValueError as exc:
        raise ScenarioError(f"{where} thresholds: {exc}") from None
    try:
        ToleranceSpec.from_dict(tolerance)
    except ValueError as exc:
        raise ScenarioError(f"{where} tolerance: {exc}") from None
