"""The scenario schema: a TOML file becomes a validated, frozen :class:`Scenario`.

A scenario file has these tables (all keys are checked; unknown keys are errors)::

    name = "table2"                 # optional, defaults to the file stem (never inherited)
    description = "..."             # optional
    extends = "../wood_berry.toml"  # optional base file, merged table by table
    seed = 1                        # root seed of every random stream
    samples = 3000                  # record length

    [model]          # the control model P0
    sample_time, inputs, outputs, gain, time_constant, delay
    [plant]          # or: a generated plant instead of [model] (see scenarios.generated)
    generator = "random", seed, outputs, inputs, and sim.random_plant's options
    [disturbance]    # optional unmeasured disturbance block D and its signal
    inputs, gain, time_constant, delay, signal = {kind = ..., ...}
    [noise]          std = 0.032          (scalar or one per output)
    [setpoints]      kind = "random_steps" | "piecewise" | "prbs", and its parameters
    [excitation]     optional dither added to the MPC's inputs before the plant (see Excitation):
                     kind = "prbs" {amplitude, clock} | "random_steps" {amplitude, dwell} |
                     "white" {std}, amplitude / std one number or one per dithered input,
                     inputs = [names] (default: every input)
    [mismatch]       the plant is the model perturbed by these relative changes:
                     gain / time_constant / delay / delay_samples as (outputs, inputs) matrices,
                     or per channel: p12 = {time_constant = 0.5, delay_samples = 1}
                     (channels ``p12``, ``p10_3`` past 9, or tag names ``"R->yT"``)
    [mpc]            MPC settings (see mpc.MPCSettings)
    [identification] method = methods.default_method(model) ("foptd" for FOPTD models of up to
                     64 channels, else "kernel"), lags = 80, options = {...}
    [diagnosis]      baseline = "nominal" | "model", thresholds = {...} (the noise floor,
                     diagnose.Thresholds), tolerance = {...} (a ParameterChange),
                     null_runs = 30 (nominal records that measure the noise floor, 0 = none;
                     see scenarios.floor.null_spread)

Every value is checked when the file loads, against the checks declared once per table
(:mod:`.checks`); a scenario that loads simulates.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from mpm_testbed import diagnose, sim
from mpm_testbed.diagnose.critical import check_channels
from mpm_testbed.mpc import MPC, MPCSettings

from .checks import Number, Numbers, Whole, check_table, no_bools, size_limit
from .errors import ScenarioError
from .methods import choose_method
from .tolerance import ParameterChange
from .toml_io import check_keys, read_toml, show

__all__ = ["Excitation", "Scenario", "SignalSpec", "load_scenario", "scenario_from_dict"]

_TOP = {
    "name",
    "description",
    "seed",
    "samples",
    "model",
    "plant",
    "disturbance",
    "noise",
    "setpoints",
    "excitation",
    "mismatch",
    "mpc",
    "identification",
    "diagnosis",
}
# the keys a [model] table may have (scenario and model files alike)
MODEL_KEYS = {"kind", "sample_time", "inputs", "outputs", "gain", "time_constant", "delay"}
MODEL_KEYS |= {"channels", "file"}  # kind = "transfer_function" / "step_response"
_NUMERIC_MODEL_KEYS = ("sample_time", "gain", "time_constant", "delay")
_DIST = {"inputs", "gain", "time_constant", "delay", "signal"}
_PARAMS = ("gain", "time_constant", "delay", "delay_samples")
# further relative changes a [mismatch] may give channels of other types (sim.ChannelModel.perturbed)
_SHAPE_PARAMS = ("time_constant2", "lead", "natural_frequency", "damping")
_SETPOINT_KINDS = ("random_steps", "piecewise", "prbs")
_DIST_KINDS = ("random_steps", "white", "given")
_EXCITATION_KINDS = ("prbs", "random_steps", "white")
# Larger magnitudes are typos, and squaring them in a regression overflows (the CSV reader's rule too).
MAX_MAGNITUDE = 1e100


def _dwell(where: str, value: Any) -> Any:
    """``[min, max]`` whole samples with 1 <= min <= max."""
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(f"{where} = {show(value)}; give [min, max] whole samples with 1 <= min <= max")
    lo, hi = (Whole(low=1, unit="of samples")(f"{where}[{k}]", v) for k, v in enumerate(value))
    if lo > hi:
        raise ScenarioError(f"{where} = {show(value)}; give [min, max] with min <= max")
    return value


_LEVEL = Numbers(Number(low=0.0))
# the parameters of each signal kind, declared once (sim's generators check the shapes against the
# channels when the scenario is loaded, see _signal)
_SIGNALS: dict[str, dict[str, Any]] = {
    "random_steps": {"amplitude": _LEVEL, "dwell": _dwell},
    "piecewise": {"steps": no_bools},
    "prbs": {"amplitude": _LEVEL, "clock": Whole(low=1, unit="of samples")},
    "white": {"std": _LEVEL},
    "given": {"values": no_bools},
}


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
                raise ScenarioError(f"values: {out.shape[0]} samples given, {n_samples} needed")
            out = out[:n_samples]
        if out.shape[1] != channels:
            raise ScenarioError(f"has {out.shape[1]} channels, expected {channels}")
        return out


@dataclass(frozen=True)
class Excitation:
    """A dither on the manipulated inputs (``[excitation]``): a signal per dithered input.

    Closed-loop identification needs at least as many independently moved external
    signals as manipulated inputs; a plant with more inputs than outputs has too few
    setpoints, so its inputs move in fewer independent directions than there are
    inputs.  A small dither added to the controller's moves before the plant (after the
    controller computed them; clipped to the MPC's input bounds) is such a signal,
    measured like the setpoints, and identification takes its columns beside them.

    Attributes
    ----------
    signal : SignalSpec
        ``prbs``, ``random_steps`` or ``white``, one channel per dithered input.
    inputs : tuple of int
        0-based indices of the dithered inputs, in the order of ``signal``'s channels.
    """

    signal: SignalSpec
    inputs: tuple[int, ...]

    def generate(self, n_samples: int, n_inputs: int, rng: np.random.Generator) -> np.ndarray:
        """The dither, ``(n_samples, n_inputs)``, zero on the inputs not dithered."""
        out = np.zeros((n_samples, n_inputs))
        out[:, list(self.inputs)] = self.signal.generate(n_samples, len(self.inputs), rng)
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
    mpc : mpc.MPCSettings
        The controller's settings (``[mpc]``).
    thresholds : diagnose.Thresholds
        The noise floor of the diagnosis (``[diagnosis] thresholds``).
    tolerance : ParameterChange
        The maintenance tolerance (``[diagnosis] tolerance``).
    null_runs : int
        Independent nominal records that measure the noise floor of the
        verdicts (``[diagnosis] null_runs``, 0: the paper's levels I instead).
    excitation : Excitation or None
        The dither on the manipulated inputs (``[excitation]``), ``None`` without one.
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
    mpc: MPCSettings
    method: str
    lags: int
    identification_options: dict[str, Any]
    baseline: str
    thresholds: diagnose.Thresholds = field(default_factory=diagnose.Thresholds)
    tolerance: ParameterChange = field(default_factory=ParameterChange)
    null_runs: int = 30
    source: str = "<dict>"
    excitation: Excitation | None = None

    @property
    def delay_shift(self) -> np.ndarray:
        """Injected delay change in whole samples, ``(outputs, inputs)`` int."""
        return (self.plant.delay_samples - self.model.delay_samples).astype(int)

    def with_overrides(
        self, *, seed: int | None = None, method: str | None = None, null_runs: int | None = None
    ) -> Scenario:
        """A copy with another seed, identification method and/or number of null runs (CLI flags)."""
        kw: dict[str, Any] = {}
        if null_runs is not None:
            kw["null_runs"] = parse_null_runs("--null-runs", null_runs)
        if seed is not None:
            kw["seed"] = _seed("--seed", seed)
        if method is not None:
            kw["method"] = choose_method("--method", method, self.model)
        return replace(self, **kw)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file (with its ``extends`` chain).

    A file without its own ``name`` is named after itself (its stem), never after the file it extends.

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


def state_count(delay_samples: np.ndarray, active: np.ndarray) -> float:
    """States of the delay-line realisation (:func:`sim.plant.realise`), as a float (no overflow).

    One shift register per input as long as its longest delay, plus one state per channel.
    """
    longest = np.where(active, delay_samples, 0.0).max(axis=0, initial=0.0)
    return float(longest.sum() + active.sum())


def _active(model: sim.FOPTDModel | sim.ChannelModel) -> np.ndarray:
    """``(outputs, inputs)`` bool: the channels the model has."""
    return model.gain != 0 if isinstance(model, sim.FOPTDModel) else model.active


def _check_state_size(where: str, what: str, delay_samples: np.ndarray, active: np.ndarray) -> None:
    n = state_count(delay_samples, active)
    size_limit(where, f"the {what}'s state space ({n:.0f} states)", (n, n))


def parse_model(
    where: str, t: dict, *, outputs=None, ts=None, simulated: bool = True
) -> sim.FOPTDModel | sim.ChannelModel:
    """The model of a ``[model]``-like table, every error prefixed with ``where``.

    ``kind = "foptd"`` (default): an FOPTD matrix; "transfer_function" / "step_response":
    a :class:`sim.ChannelModel` (see :mod:`scenarios.model_table`).  ``simulated``: the model
    will be realised as a state space (a scenario's), so FOPTD delays whose state matrix would
    not fit are refused; a model file's model only gives Markov parameters.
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
    for key in _NUMERIC_MODEL_KEYS:
        if key in t:
            no_bools(f"{where} {key}", t[key])
    try:
        model = sim.FOPTDModel(
            gain=t["gain"],
            time_constant=t["time_constant"],
            delay=t["delay"],
            sample_time=ts if ts is not None else t.get("sample_time", 1.0),
            input_names=t.get("inputs"),
            output_names=outputs if outputs is not None else t.get("outputs"),
        )
    except (sim.SimError, TypeError) as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    if simulated:
        _check_state_size(f"{where} delay", "model", model.delay_samples, model.gain != 0)
    return model


def _signal(where: str, t, kinds, *, samples: int, channels: int) -> SignalSpec:
    """A signal table checked as declared in ``_SIGNALS``, then generated once to check its shape."""
    t = check_keys(where, t, {"kind"} | set().union(*(_SIGNALS[k] for k in kinds)))
    kind = t.pop("kind", None)
    if kind not in kinds:
        raise ScenarioError(f"{where}: kind = {show(kind)}; use one of {', '.join(kinds)}")
    declared = _SIGNALS[kind]
    check_table(f"{where} (kind {show(kind)})", t, declared)
    for k in sorted(declared):
        if k not in t:
            raise ScenarioError(f"{where}: kind {show(kind)} needs key {show(k)}")
    if kind == "given":
        t["values"] = _given_values(where, t["values"])
    spec = SignalSpec(kind, t)
    try:  # a dry run on a throwaway stream: shapes and values fail now, not at simulation time
        spec.generate(samples, channels, np.random.default_rng(0))
    except sim.SimError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    except ScenarioError as exc:
        raise ScenarioError(f"{where}: {exc}") from None
    return spec


def _mismatch_matrix(where: str, key: str, val, shape: tuple[int, int]) -> np.ndarray:
    no_bools(f"{where} {key}", val)
    try:
        return np.broadcast_to(np.array(val, dtype=float), shape)
    except (TypeError, ValueError, OverflowError):
        raise ScenarioError(
            f"{where}: {key} must be a number or a {shape[0]}x{shape[1]} matrix, got {show(val)}"
        ) from None


def _given_values(where: str, v) -> list:
    """The ``values`` of a ``given`` signal: a list of numbers (one channel) or of equal-length rows."""
    try:
        arr = np.array(v, dtype=float)
    except (TypeError, ValueError, OverflowError):
        arr = None
    ok = arr is not None and arr.ndim in (1, 2) and arr.size > 0 and not isinstance(v, (str, bool))
    if ok and any(isinstance(x, (str, bool)) for x in np.array(v, dtype=object).ravel()):
        ok = False
    if not ok or arr is None:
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


def check_response_within_lags(
    where: str, model: sim.FOPTDModel | sim.ChannelModel, lags: int, what: str
) -> None:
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
            raise ScenarioError(
                f"{where}: the {what}'s delay of {name} is {d:.0f} samples, not within lags = {lags};"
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
            out[key] = out[key] + _mismatch_matrix(where, key, val, (ny, nu))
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


def _channel_key(where: str, key: str, model: sim.FOPTDModel | sim.ChannelModel) -> tuple[int, int]:
    """The channel a ``[mismatch]`` key names (``p12``, ``p10_3`` or ``"R->yT"``), or a ScenarioError."""
    try:
        return model.channel_index(key)
    except sim.ChannelNameError as exc:
        params = ", ".join(_PARAMS)
        raise ScenarioError(
            f"{where}: unknown key {show(key)}: {exc.reason}; matrix keys: {params}"
        ) from None


def _plant(
    where: str, model: sim.FOPTDModel | sim.ChannelModel, mism: dict[str, np.ndarray]
) -> sim.FOPTDModel | sim.ChannelModel:
    # the largest delay the changes can make, checked before the plant is built with it
    reach = model.delay_samples + np.abs(mism["delay_samples"]) + np.abs(mism["delay"]) * model.delay_samples
    _check_state_size(f"{where} delay", "plant", reach, _active(model))
    try:
        return model.perturbed(**mism)
    except sim.SimError as exc:
        raise ScenarioError(f"{where} {exc}") from None


def parse_name_and_description(where: str, doc: dict[str, Any], default: str) -> tuple[str, str]:
    """The optional ``name`` (non-empty string) and ``description`` (string) of a document."""
    name = doc.get("name", default)
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{where}: name must be a non-empty string, got {show(name)}")
    desc = doc.get("description", "")
    if not isinstance(desc, str):
        raise ScenarioError(f"{where}: description must be a string")
    return name, desc


def _disturbance(w: str, doc: dict, model: sim.FOPTDModel | sim.ChannelModel, samples: int):
    if "disturbance" not in doc:
        return None, None
    dt = check_keys(f"{w}: [disturbance]", doc["disturbance"], _DIST)
    dist_model = parse_model(f"{w}: [disturbance]", dt, outputs=model.output_names, ts=model.sample_time)
    if "signal" not in dt:
        raise ScenarioError(f"{w}: [disturbance] missing required key 'signal'")
    signal = _signal(
        f"{w}: [disturbance.signal]", dt["signal"], _DIST_KINDS, samples=samples, channels=dist_model.n_inputs
    )
    return dist_model, signal


def _excitation(w: str, doc: dict, model: sim.FOPTDModel | sim.ChannelModel, samples: int):
    """The ``[excitation]`` table: which inputs are dithered, and by what signal (or ``None``)."""
    if "excitation" not in doc:
        return None
    where = f"{w}: [excitation]"
    allowed = {"kind", "inputs"} | set().union(*(_SIGNALS[k] for k in _EXCITATION_KINDS))
    t = check_keys(where, doc["excitation"], AnyKeys())
    if t.get("kind") not in _EXCITATION_KINDS:  # before the keys: a 'given' dither's 'values' would mislead
        raise ScenarioError(
            f"{where}: kind = {show(t.get('kind'))}; use one of {', '.join(_EXCITATION_KINDS)}"
        )
    t = check_keys(where, t, allowed)
    names = list(model.input_names)
    given = t.pop("inputs", names)
    if not isinstance(given, list) or not given or not all(isinstance(x, str) for x in given):
        raise ScenarioError(f"{where} inputs = {show(given)}; give a non-empty list of input names")
    for x in given:
        if x not in names:
            raise ScenarioError(f"{where} inputs: {show(x)} is not an input of the model; inputs: {names}")
    if len(set(given)) != len(given):
        raise ScenarioError(f"{where} inputs = {show(given)}; an input is named twice")
    spec = _signal(where, t, _EXCITATION_KINDS, samples=samples, channels=len(given))
    level = "std" if spec.kind == "white" else "amplitude"
    if np.any(np.asarray(spec.params[level]) <= 0):
        given_level = show(np.asarray(spec.params[level]).tolist())
        raise ScenarioError(
            f"{where} {level} = {given_level}; give a level > 0 for every dithered input"
            " (leave an input out of 'inputs' to not dither it)"
        )
    return Excitation(spec, tuple(names.index(x) for x in given))


def _noise(w: str, doc: dict, n_outputs: int) -> np.ndarray:
    nt = check_table(f"{w}: [noise]", doc.get("noise", {}), {"std": _LEVEL})
    std = nt.get("std", np.zeros(()))
    if std.ndim and std.shape not in ((1,), (n_outputs,)):
        raise ScenarioError(f"{w}: [noise] std: give one number or {n_outputs} numbers, got {std.size}")
    if np.any(std > MAX_MAGNITUDE):
        raise ScenarioError(
            f"{w}: [noise] std = {std.max():g} is beyond {MAX_MAGNITUDE:g}; squaring such outputs"
            " in a regression overflows: rescale the outputs"
        )
    return np.broadcast_to(std, (n_outputs,)).copy()


def _mpc_settings(w: str, doc: dict, model: sim.FOPTDModel | sim.ChannelModel) -> MPCSettings:
    where = f"{w}: [mpc]"
    keys = {f.name for f in fields(MPCSettings) if f.init}
    table = check_keys(where, doc.get("mpc", {}), keys)
    for k, v in table.items():
        if k not in ("shortcut", "solver"):
            no_bools(f"{where} {k}", v)
    try:
        settings = MPCSettings.from_dict(table)
    except ValueError as exc:
        raise ScenarioError(f"{where} {exc}") from None
    ny, nu = model.shape
    rows = float(settings.prediction_horizon) * ny
    n = state_count(model.delay_samples, _active(model))
    what = f"prediction_horizon = {settings.prediction_horizon}"
    size_limit(f"{where} prediction_horizon", f"{what} ({rows:.0f} predicted outputs)", (rows, rows))
    size_limit(f"{where} prediction_horizon", what, (rows, n + 2 * ny + nu))
    try:
        MPC(model, settings)
    except ValueError as exc:
        raise ScenarioError(f"{where} {exc}") from None
    return settings


def _identification(w: str, doc: dict, samples: int, model) -> tuple[str, int, dict[str, Any]]:
    it = check_keys(f"{w}: [identification]", doc.get("identification", {}), {"method", "lags", "options"})
    method = choose_method(f"{w}: [identification] method", it.get("method"), model)
    lags = it.get("lags", 80)
    if isinstance(lags, bool) or not isinstance(lags, int) or not 2 <= lags <= samples // 4:
        raise ScenarioError(
            f"{w}: [identification] lags = {show(lags)};"
            f" give a whole number from 2 to samples/4 = {samples // 4}"
        )
    opts = check_keys(f"{w}: [identification] options", it.get("options", {}), AnyKeys())
    return method, lags, opts


# Nominal records measuring the noise floor: 30 estimate a spread to about 13 % and cost a Monte Carlo
# study of 100 runs (two records each) 15 % more.
NULL_RUNS = 30


def parse_null_runs(where: str, value: Any) -> int:
    """0 (no measured noise floor) or a whole number >= 5 of nominal records; ScenarioError otherwise."""
    n = Whole(low=0, high=100_000)(where, value)
    if 0 < n < diagnose.null.MIN_DRAWS:
        raise ScenarioError(
            f"{where} = {n}; give 0 (no measured noise floor) or at least {diagnose.null.MIN_DRAWS} records"
        )
    return n


def parse_diagnosis(where: str, table: dict[str, Any]) -> tuple[diagnose.Thresholds, ParameterChange]:
    """The noise floor (``thresholds``) and the maintenance tolerance (``tolerance``) of a
    ``[diagnosis]`` table, defaults for those not given; ScenarioError naming the key if invalid."""
    thr = check_keys(f"{where} thresholds", table.get("thresholds", {}), AnyKeys())
    try:
        thresholds = diagnose.Thresholds.from_dict(thr)
    except ValueError as exc:
        raise ScenarioError(f"{where} thresholds: {exc}") from None
    tolerance = ParameterChange.from_dict(table.get("tolerance", {}), where=f"{where} tolerance")
    return thresholds, tolerance


def _header(w: str, doc: dict) -> tuple[str, str, int, int]:
    name, desc = parse_name_and_description(w, doc, "scenario")
    seed = _seed(f"{w}: seed", doc.get("seed", 0))
    samples = Whole(low=10, high=10_000_000)(f"{w}: samples", doc.get("samples", 3000))
    for table in ("model", "setpoints"):
        if table not in doc:
            raise ScenarioError(f"{w}: missing the [{table}] table")
    return name, desc, seed, samples


def scenario_from_dict(doc: dict[str, Any], *, source: str = "<dict>") -> Scenario:
    """Validate a parsed scenario document (see the module docstring for the schema)."""
    doc = check_keys(source, doc, _TOP)
    w = source
    if "plant" in doc:  # a generated plant: its tables under the file's own
        from .generated import expand_plant

        doc = expand_plant(w, doc)
    name, desc, seed, samples = _header(w, doc)
    model = parse_model(f"{w}: [model]", check_keys(f"{w}: [model]", doc["model"], MODEL_KEYS))
    mism = _mismatch(f"{w}: [mismatch]", doc.get("mismatch", {}), model)
    plant = _plant(f"{w}: [mismatch]", model, mism)
    dist_model, dist_sig = _disturbance(w, doc, model, samples)
    noise = _noise(w, doc, model.n_outputs)
    sp = _signal(
        f"{w}: [setpoints]", doc["setpoints"], _SETPOINT_KINDS, samples=samples, channels=model.n_outputs
    )
    excitation = _excitation(w, doc, model, samples)
    mpc = _mpc_settings(w, doc, model)
    method, lags, opts = _identification(w, doc, samples, model)
    check_response_within_lags(f"{w}: [model]", model, lags, "model")
    check_response_within_lags(f"{w}: [mismatch]", plant, lags, "plant")
    dg = check_keys(
        f"{w}: [diagnosis]", doc.get("diagnosis", {}), {"baseline", "thresholds", "tolerance", "null_runs"}
    )
    baseline = dg.get("baseline", "nominal")
    if baseline not in ("nominal", "model"):
        raise ScenarioError(f"{w}: [diagnosis] baseline = {show(baseline)}; use 'nominal' or 'model'")
    thresholds, tolerance = parse_diagnosis(f"{w}: [diagnosis]", dg)
    null_runs = parse_null_runs(f"{w}: [diagnosis] null_runs", dg.get("null_runs", NULL_RUNS))
    _check_critical_values(f"{w}: [diagnosis]", thresholds, model.shape, null_runs)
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
        mpc=mpc,
        method=method,
        lags=lags,
        identification_options=opts,
        baseline=baseline,
        thresholds=thresholds,
        tolerance=tolerance,
        null_runs=null_runs,
        source=source,
        excitation=excitation,
    )


def _check_critical_values(where: str, thresholds: diagnose.Thresholds, shape, null_runs: int) -> None:
    """Per-channel critical values name channels of the model and need a measured noise floor."""
    if not thresholds.critical_values:
        return
    if null_runs == 0:
        raise ScenarioError(
            f"{where} thresholds.critical_values: they test against a measured noise floor;"
            " give null_runs >= 5 or remove them"
        )
    try:
        check_channels(thresholds, shape)
    except ValueError as exc:
        raise ScenarioError(f"{where} {exc}") from None


class AnyKeys(frozenset):
    """Key set that admits any key (checked later by the consuming settings object)."""

    def __contains__(self, item) -> bool:
        return True
