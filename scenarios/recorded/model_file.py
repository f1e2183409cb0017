"""The model file of ``mpm diagnose``: the MPC's model plus how to read the plant's recorded data.

It reuses the scenario schema's ``[model]``, ``[identification]`` and
``[diagnosis]`` tables (same keys, same validators) and adds::

    [columns]        # which CSV columns hold which signal (defaults: what `mpm simulate` writes)
    time = "time"                    # optional; "" for no time column
    setpoints = ["r_yT", "r_yB"]     # default r_<output>
    inputs = ["u_R", "u_S"]          # default u_<input>
    outputs = ["y_yT", "y_yB"]       # default y_<output>
    measured = []                    # measured disturbances (default none)
    [limits]         # optional input bounds, for the saturation check
    u_min = [-inf, -inf]   u_max = [...]   (a number or one per input)
    [data]           # optional record handling
    nan = "split"          # NaN gaps: "split" into segments (the best one is used) or "refuse"
    min_setpoint_changes = 5   # activity an informative segment needs, per setpoint
    max_quiet = 0          # split at stretches longer than this without a setpoint change (0: never)
    delimiter = ","        # CSV field separator (";" where the decimal mark is a comma)
    decimal = "."          # "." or ","
    missing = []           # cell texts read as gaps, beside empty/nan and the historian status words
    time_unit = "min"      # the unit of [model] sample_time; needed when the time column holds timestamps
    resample = "none"      # "zoh": put irregular records on the sample-time grid by zero-order hold
    max_gap = 5            # with resample: refuse steps between records longer than this many samples
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mpm_testbed import diagnose, sim

from ..checks import Whole
from ..errors import ScenarioError
from ..methods import choose_method
from ..schema import (
    MODEL_KEYS,
    AnyKeys,
    check_response_within_lags,
    parse_diagnosis,
    parse_model,
    parse_name_and_description,
)
from ..tolerance import ParameterChange
from ..toml_io import check_keys, read_toml
from .table import TableFormat

__all__ = ["ColumnMap", "ModelFile", "load_model_file", "model_file_from_dict"]

_TOP = {"name", "description", "model", "identification", "diagnosis", "columns", "limits", "data"}
_COLUMNS = {"time", "setpoints", "inputs", "outputs", "measured"}
_DATA = {
    "nan",
    "min_setpoint_changes",
    "max_quiet",
    "delimiter",
    "decimal",
    "missing",
    "time_unit",
    "resample",
    "max_gap",
}
# Seconds per unit of a timestamp column's [data] time_unit.
TIME_UNITS = {"s": 1.0, "min": 60.0, "h": 3600.0, "d": 86400.0}


@dataclass(frozen=True)
class ColumnMap:
    """CSV column of each signal; ``time`` is None when the record has no time column."""

    setpoints: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    measured: tuple[str, ...] = ()
    time: str | None = "time"

    @property
    def all(self) -> tuple[str, ...]:
        """Every signal column, in the order setpoints, inputs, outputs, measured."""
        return self.setpoints + self.inputs + self.outputs + self.measured


@dataclass(frozen=True, eq=False)
class ModelFile:
    """A validated model file.

    Attributes
    ----------
    model : sim.FOPTDModel
        The MPC's model P0 (the reference without ``--baseline``).
    columns : ColumnMap
    u_limits : (u_min, u_max) of (inputs,) ndarray, or None
    nan_policy : "split" or "refuse"
    min_setpoint_changes, max_quiet : int
    table_format : TableFormat
        Delimiter, decimal mark and the cell texts read as gaps.
    time_unit : str or None
        Unit of ``[model] sample_time`` (``"s"``, ``"min"``, ``"h"``, ``"d"``), to read timestamps.
    resample : bool
        Put irregular records on the sample-time grid by zero-order hold.
    max_gap : int
        With ``resample``: the longest step between records, in samples, that may be held over.
    """

    name: str
    description: str
    model: sim.FOPTDModel | sim.ChannelModel
    method: str
    lags: int
    identification_options: dict[str, Any]
    thresholds: diagnose.Thresholds
    tolerance: ParameterChange
    columns: ColumnMap
    u_limits: tuple[np.ndarray, np.ndarray] | None
    nan_policy: str
    min_setpoint_changes: int
    max_quiet: int
    source: str = "<dict>"
    table_format: TableFormat = field(default_factory=TableFormat)
    time_unit: str | None = None
    resample: bool = False
    max_gap: int = 5

    def with_method(self, method: str | None) -> ModelFile:
        """A copy with another identification method (the ``--method`` flag)."""
        from dataclasses import replace

        if method is None:
            return self
        chosen = choose_method("--method", method, self.model, measured=bool(self.columns.measured))
        return replace(self, method=chosen, identification_options={})


def load_model_file(path: str | Path) -> ModelFile:
    """Read and validate a model TOML file (``extends`` works as in scenario files).

    Raises
    ------
    ScenarioError
        One line naming the file, the table, the key and the problem.
    """
    path = Path(path)
    doc = read_toml(path)
    doc.setdefault("name", path.stem)
    return model_file_from_dict(doc, source=str(path))


def _names(where: str, value, n: int | None) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, list):
        raise ScenarioError(f"{where}: expected a list of column names, got {value!r}")
    if not all(isinstance(s, str) and s for s in value):
        raise ScenarioError(f"{where}: column names must be non-empty strings, got {value!r}")
    if n is not None and len(value) != n:
        raise ScenarioError(f"{where}: expected {n} column names (one per signal), got {len(value)}")
    return tuple(value)


def _limit(where: str, v, nu: int) -> np.ndarray:
    try:
        a = np.broadcast_to(np.array(v, dtype=float), (nu,)).copy()
    except (TypeError, ValueError, OverflowError):
        raise ScenarioError(f"{where}: expected a number or {nu} numbers, got {v!r}") from None
    if np.any(np.isnan(a)):
        raise ScenarioError(f"{where}: NaN is not a bound; omit the key for no bound")
    return a


def _check_ints(source: str, where: str, v) -> None:
    """TOML integers are 64-bit; Python's parser accepts any size, and numpy cannot convert those."""
    if isinstance(v, dict):
        for k, x in v.items():
            _check_ints(source, f"{where}.{k}" if where else str(k), x)
    elif isinstance(v, list):
        for x in v:
            _check_ints(source, where, x)
    elif isinstance(v, int) and not isinstance(v, bool) and not -(2**63) <= v < 2**63:
        raise ScenarioError(
            f"{source}: {where}: integer {str(v)[:12]}... is out of range (TOML integers are 64-bit)"
        )


def _column_map(cw: str, table, model: sim.FOPTDModel | sim.ChannelModel) -> ColumnMap:
    """The ``[columns]`` table: defaults are what ``mpm simulate`` writes; no column used twice."""
    ct = check_keys(cw, table, _COLUMNS)
    ny, nu = model.shape
    time_col = ct.get("time", "time")
    if not isinstance(time_col, str):
        raise ScenarioError(f'{cw} time: expected a column name (or "" for none), got {time_col!r}')
    cols = ColumnMap(
        setpoints=_names(
            f"{cw} setpoints", ct.get("setpoints", [f"r_{n}" for n in model.output_names]), None
        ),
        inputs=_names(f"{cw} inputs", ct.get("inputs", [f"u_{n}" for n in model.input_names]), nu),
        outputs=_names(f"{cw} outputs", ct.get("outputs", [f"y_{n}" for n in model.output_names]), ny),
        measured=_names(f"{cw} measured", ct.get("measured", []), None),
        time=time_col or None,
    )
    if not cols.setpoints:
        raise ScenarioError(f"{cw} setpoints: give at least one setpoint column")
    seen: dict[str, str] = {}
    for role in ("setpoints", "inputs", "outputs", "measured"):
        for c in getattr(cols, role):
            if c in seen or c == cols.time:
                raise ScenarioError(f"{cw}: column {c!r} is used twice ({seen.get(c, 'time')} and {role})")
            seen[c] = role
    return cols


def _limits(where: str, table, nu: int) -> tuple[np.ndarray, np.ndarray] | None:
    """The optional ``[limits]`` table as (u_min, u_max), or None when it is absent or empty."""
    lt = check_keys(where, table, {"u_min", "u_max"})
    if not lt:
        return None
    lo = _limit(f"{where} u_min", lt.get("u_min", -np.inf), nu)
    hi = _limit(f"{where} u_max", lt.get("u_max", np.inf), nu)
    if np.any(lo > hi):
        raise ScenarioError(f"{where} need u_min <= u_max per input, got {lo.tolist()}, {hi.tolist()}")
    return lo, hi


def model_file_from_dict(doc: dict[str, Any], *, source: str = "<dict>") -> ModelFile:
    """Validate a parsed model-file document (see the module docstring)."""
    w = source
    doc = check_keys(w, doc, _TOP)
    _check_ints(w, "", doc)
    name, desc = parse_name_and_description(w, doc, "model")
    if "model" not in doc:
        raise ScenarioError(f"{w}: missing the [model] table")
    model = parse_model(
        f"{w}: [model]", check_keys(f"{w}: [model]", doc["model"], MODEL_KEYS), simulated=False
    )
    nu = model.n_inputs

    cols = _column_map(f"{w}: [columns]", doc.get("columns", {}), model)
    it = check_keys(f"{w}: [identification]", doc.get("identification", {}), {"method", "lags", "options"})
    where = f"{w}: [identification] method"
    method = choose_method(where, it.get("method"), model, measured=bool(cols.measured))
    lags = it.get("lags", 80)
    if isinstance(lags, bool) or not isinstance(lags, int) or not 2 <= lags <= 100_000:
        raise ScenarioError(f"{w}: [identification] lags = {lags!r}; give a whole number from 2 to 100000")
    opts = check_keys(f"{w}: [identification] options", it.get("options", {}), AnyKeys())
    check_response_within_lags(f"{w}: [model]", model, lags, "model")

    dg = check_keys(f"{w}: [diagnosis]", doc.get("diagnosis", {}), {"thresholds", "tolerance"})
    thr, tol = parse_diagnosis(f"{w}: [diagnosis]", dg)
    if thr.critical_values:
        raise ScenarioError(
            f"{w}: [diagnosis] thresholds.critical_values: they test against a measured noise floor, which"
            " a recorded-data diagnosis does not have; remove them"
        )

    limits = _limits(f"{w}: [limits]", doc.get("limits", {}), nu)

    dt = check_keys(f"{w}: [data]", doc.get("data", {}), _DATA)
    nan = dt.get("nan", "split")
    if nan not in ("split", "refuse"):
        raise ScenarioError(f"{w}: [data] nan = {nan!r}; use 'split' or 'refuse'")
    changes = Whole(low=1)(f"{w}: [data] min_setpoint_changes", dt.get("min_setpoint_changes", 5))
    quiet = Whole(low=0)(f"{w}: [data] max_quiet", dt.get("max_quiet", 0))
    if 0 < quiet < 2 * lags:
        raise ScenarioError(
            f"{w}: [data] max_quiet = {quiet} is shorter than 2 * lags = {2 * lags}; a step's response"
            " must fit in a segment (give 0 to never split)"
        )
    fmt, unit, resample, gap = _record_format(w, dt)
    return ModelFile(
        name=name,
        description=desc,
        model=model,
        method=method,
        lags=lags,
        identification_options=opts,
        thresholds=thr,
        tolerance=tol,
        columns=cols,
        u_limits=limits,
        nan_policy=nan,
        min_setpoint_changes=changes,
        max_quiet=quiet,
        source=source,
        table_format=fmt,
        time_unit=unit,
        resample=resample,
        max_gap=gap,
    )


def _record_format(w: str, dt: dict[str, Any]) -> tuple[TableFormat, str | None, bool, int]:
    """The ``[data]`` keys on how the record is written: format, time unit, resampling."""
    missing = dt.get("missing", [])
    if (
        isinstance(missing, str)
        or not isinstance(missing, list)
        or not all(isinstance(s, str) for s in missing)
    ):
        raise ScenarioError(f'{w}: [data] missing = {missing!r}; give a list of strings, e.g. ["Bad", "Off"]')
    try:
        fmt = TableFormat(
            delimiter=dt.get("delimiter", ","), decimal=dt.get("decimal", "."), missing=tuple(missing)
        )
    except ScenarioError as exc:
        raise ScenarioError(f"{w}: {exc}") from None
    unit = dt.get("time_unit")
    if unit is not None and unit not in TIME_UNITS:
        raise ScenarioError(f"{w}: [data] time_unit = {unit!r}; use one of {', '.join(TIME_UNITS)}")
    how = dt.get("resample", "none")
    if how not in ("none", "zoh"):
        raise ScenarioError(f"{w}: [data] resample = {how!r}; use 'none' or 'zoh' (zero-order hold)")
    gap = Whole(low=1)(f"{w}: [data] max_gap", dt.get("max_gap", 5))
    return fmt, unit, how == "zoh", gap
