"""The ``[model]`` table beyond FOPTD: per-channel transfer functions and step-response files.

``kind`` selects how the control model is given::

    kind = "foptd"              # default: gain / time_constant / delay matrices (sim.FOPTDModel)
    kind = "transfer_function"  # one [model.channels.pIJ] table per channel, each with its own kind
    kind = "step_response"      # step-response coefficients from a CSV or NPZ file

A ``transfer_function`` channel table takes ``kind`` = one of
:data:`CHANNEL_TYPES` and that type's parameters (``sim.SOPTD`` etc.), or
``kind = "tf"`` with ``num``/``den`` polynomial coefficients in ``s`` (highest
power first), which must be proper and have no pole in the right half plane.
Every channel takes ``delay`` in time units (whole samples).  Channels not
listed are absent.

A step-response file has one column per channel, named ``pIJ`` or
``OUTPUT/INPUT`` (e.g. ``yT/R``), and one row per coefficient ``s_1 .. s_N``
(the output ``k`` samples after a unit step of the input, k = 1..N: the layout
of common DMC model exports); a CSV's first row is the header.  An NPZ holds
one 1-D array per channel under the same names.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import fields
from pathlib import Path
from typing import Any, cast

import numpy as np

from mpm_testbed import sim

from .errors import ScenarioError
from .toml_io import check_keys, read_bytes, show

__all__ = ["MODEL_KINDS", "CHANNEL_TYPES", "parse_channel_model", "read_step_response"]

MODEL_KINDS = ("foptd", "transfer_function", "step_response")
# channel kinds a file may name (sim.LTI has no file form; "tf" stands for it)
CHANNEL_TYPES = (*(k for k in sim.CHANNEL_KINDS if k not in ("lti", "step_response")), "tf")
# keys of a [model] table of kind transfer_function / step_response
TF_KEYS = {"kind", "sample_time", "inputs", "outputs", "channels"}
STEP_KEYS = {"kind", "sample_time", "inputs", "outputs", "file"}
_CHANNEL = re.compile(r"^p([1-9][0-9]*)([1-9][0-9]*)$")
# poles this far right of the imaginary axis (relative to their size) count as unstable
_UNSTABLE = 1e-9


def parse_channel_model(where: str, t: dict) -> sim.ChannelModel:
    """The :class:`sim.ChannelModel` of a ``[model]`` table whose ``kind`` is not "foptd"."""
    kind = t.get("kind")
    if kind == "transfer_function":
        check_keys(where, t, TF_KEYS)
        return _tf_model(where, t)
    if kind == "step_response":
        check_keys(where, t, STEP_KEYS)
        return _step_model(where, t)
    raise ScenarioError(f"{where}: kind = {show(kind)}; use one of {', '.join(MODEL_KINDS)}")


def _names(where: str, t: dict, key: str) -> list[str] | None:
    v = t.get(key)
    if v is None:
        return None
    if not isinstance(v, list) or not v or not all(isinstance(s, str) and s for s in v):
        raise ScenarioError(f"{where}: {key} must be a list of non-empty names, got {show(v)}")
    return v


def _ts(where: str, t: dict) -> float:
    ts = t.get("sample_time", 1.0)
    if isinstance(ts, bool) or not isinstance(ts, int | float) or not math.isfinite(ts) or ts <= 0:
        raise ScenarioError(f"{where}: sample_time = {show(ts)}; give a number > 0")
    return float(ts)


def _tf_model(where: str, t: dict) -> sim.ChannelModel:
    chans = check_keys(f"{where}.channels", t.get("channels", {}), _AnyChannel())
    if not chans:
        raise ScenarioError(f"{where}: kind 'transfer_function' needs [model.channels] tables, e.g. p11")
    ins, outs = _names(where, t, "inputs"), _names(where, t, "outputs")
    idx = {}
    for key in chans:
        m = _CHANNEL.match(key)
        if m is None:
            raise ScenarioError(f"{where}.channels: key {key!r} is not a channel name; use p11, p12, ...")
        idx[key] = (int(m.group(1)) - 1, int(m.group(2)) - 1)
    ny = len(outs) if outs else max(i for i, _ in idx.values()) + 1
    nu = len(ins) if ins else max(j for _, j in idx.values()) + 1
    ts = _ts(where, t)
    entries: list[list[Any]] = [[None] * nu for _ in range(ny)]
    for key, (i, j) in idx.items():
        if i >= ny or j >= nu:
            raise ScenarioError(f"{where}.channels: {key} is outside the {ny}x{nu} model (inputs, outputs)")
        entries[i][j] = _channel(f"{where}.channels.{key}", chans[key])
    try:
        return sim.ChannelModel(entries, ts, ins, outs)
    except sim.SimError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


class _AnyChannel(frozenset):
    def __contains__(self, item) -> bool:
        return True


def _channel(where: str, spec) -> Any:
    if not isinstance(spec, dict):
        raise ScenarioError(f"{where}: expected a table with kind and parameters, got {show(spec)}")
    spec = dict(spec)
    kind = spec.get("kind")
    if kind not in CHANNEL_TYPES:
        raise ScenarioError(f"{where}: kind = {show(kind)}; use one of {', '.join(CHANNEL_TYPES)}")
    if kind == "tf":
        return _tf_channel(where, check_keys(where, spec, {"kind", "num", "den", "delay"}))
    cls = sim.CHANNEL_KINDS[kind]
    allowed = {"kind", "delay", *(f.name for f in fields(cast(Any, cls)))}
    check_keys(where, spec, allowed)
    for k, v in spec.items():
        if k != "kind" and (isinstance(v, bool) or not isinstance(v, int | float)):
            raise ScenarioError(f"{where}: {k} must be a number, got {show(v)}")
    return spec


def _poly(where: str, key: str, v) -> np.ndarray:
    ok = isinstance(v, list) and v and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
    a = np.array(v, dtype=float) if ok else np.zeros(0)
    if not ok or not np.all(np.isfinite(a)):
        raise ScenarioError(f"{where}: {key} must be a list of finite numbers (highest power of s first)")
    a = np.trim_zeros(a, "f")
    if a.size == 0:
        raise ScenarioError(f"{where}: {key} is all zeros")
    return a


def _tf_channel(where: str, spec: dict) -> sim.LTI:
    from scipy.signal import tf2ss

    for key in ("num", "den"):
        if key not in spec:
            raise ScenarioError(f"{where}: kind 'tf' needs key {key!r}")
    num, den = _poly(where, "num", spec["num"]), _poly(where, "den", spec["den"])
    if num.size > den.size:
        raise ScenarioError(
            f"{where}: improper transfer function (numerator degree {num.size - 1} > denominator degree"
            f" {den.size - 1}); add poles or drop zeros"
        )
    poles = np.roots(den)
    bad = poles[poles.real > _UNSTABLE * max(1.0, float(np.abs(poles).max(initial=0.0)))]
    if bad.size:
        raise ScenarioError(
            f"{where}: unstable transfer function (pole at s = {complex(bad[0]):.4g}); the plant and"
            " the MPC's model must be stable or integrating"
        )
    if np.sum(np.abs(poles) <= 1e-12) > 1:
        raise ScenarioError(f"{where}: more than one pole at s = 0; at most one integrator per channel")
    a, b, c, d = tf2ss(num, den)
    delay = spec.get("delay", 0.0)
    if isinstance(delay, bool) or not isinstance(delay, int | float):
        raise ScenarioError(f"{where}: delay must be a number, got {show(delay)}")
    try:
        return sim.LTI(a, b[:, 0], c[0], float(d[0, 0]), delay=float(delay))
    except sim.SimError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


# ------------------------------------------------------------------ step-response files
def _step_model(where: str, t: dict) -> sim.ChannelModel:
    ins, outs = _names(where, t, "inputs"), _names(where, t, "outputs")
    if ins is None or outs is None:
        raise ScenarioError(f"{where}: kind 'step_response' needs inputs and outputs (the file's columns)")
    if "file" not in t or not isinstance(t["file"], str) or not t["file"]:
        raise ScenarioError(f"{where}: kind 'step_response' needs file = \"coefficients.csv\" (or .npz)")
    s = read_step_response(t["file"], outs, ins)
    entries = [[sim.StepResponse(s[:, i, j]) for j in range(len(ins))] for i in range(len(outs))]
    try:
        return sim.ChannelModel(entries, _ts(where, t), ins, outs)
    except sim.SimError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def read_step_response(path: str | Path, outputs: list[str], inputs: list[str]) -> np.ndarray:
    """Step-response coefficients ``(N, outputs, inputs)`` from a CSV or NPZ file.

    Columns (CSV header) or arrays (NPZ keys) are named ``pIJ`` or ``OUTPUT/INPUT``;
    every channel must be there exactly once, rows are ``s_1 .. s_N``.

    Raises
    ------
    ScenarioError
        Unreadable file, a channel missing or given twice, an unknown column,
        unequal lengths, non-numeric or non-finite values (naming the channel and row).
    """
    path = Path(path)
    if path.suffix.lower() == ".npz":
        cols = _npz_columns(path)
    elif path.suffix.lower() == ".csv":
        cols = _csv_columns(path)
    else:
        raise ScenarioError(f"{path}: step-response file must end in .csv or .npz")
    ny, nu = len(outputs), len(inputs)
    names = {}
    for i in range(ny):
        for j in range(nu):
            names[sim.channel_name(i, j)] = (i, j)
            names[f"{outputs[i]}/{inputs[j]}"] = (i, j)
    found: dict[tuple[int, int], tuple[str, np.ndarray]] = {}
    for name, values in cols.items():
        if name not in names:
            raise ScenarioError(
                f"{path}: column {name!r} names no channel of the {ny}x{nu} model;"
                f" use p11 .. {sim.channel_name(ny - 1, nu - 1)} or OUTPUT/INPUT"
                f" such as {outputs[0]}/{inputs[0]}"
            )
        ij = names[name]
        if ij in found:
            ch = sim.channel_name(*ij)
            raise ScenarioError(f"{path}: channel {ch} given twice ({found[ij][0]!r}, {name!r})")
        found[ij] = (name, values)
    if len(found) != ny * nu:
        missing = [sim.channel_name(i, j) for i in range(ny) for j in range(nu) if (i, j) not in found]
        raise ScenarioError(
            f"{path}: {len(cols)} columns for a {ny}x{nu} model; missing channel {', '.join(missing)}"
            " (one column per channel; a column of zeros for an absent one)"
        )
    n = {v.size for _, v in found.values()}
    if len(n) != 1:
        raise ScenarioError(f"{path}: channels have different numbers of coefficients {sorted(n)}")
    out = np.zeros((n.pop(), ny, nu))
    for (i, j), (name, v) in found.items():
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise ScenarioError(
                f"{path}: channel {name} has a non-finite coefficient s_{bad[0] + 1} = {v[bad[0]]};"
                " every coefficient must be a finite number"
            )
        out[:, i, j] = v
    if out.shape[0] == 0:
        raise ScenarioError(f"{path}: no coefficients (rows)")
    return out


def _csv_columns(path: Path) -> dict[str, np.ndarray]:
    try:
        text = read_bytes(path, "a CSV file").decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a UTF-8 text file") from None
    rows = [r for r in csv.reader(io.StringIO(text)) if any(c.strip() for c in r)]
    if len(rows) < 2:
        raise ScenarioError(f"{path}: needs a header row and at least one row of coefficients")
    header = [h.strip() for h in rows[0]]
    data = np.empty((len(rows) - 1, len(header)))
    for r, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ScenarioError(f"{path}: row {r} has {len(row)} cells, the header {len(header)}")
        for c, cell in enumerate(row):
            try:
                data[r - 2, c] = float(cell)
            except ValueError:
                raise ScenarioError(
                    f"{path}: row {r}, column {header[c]!r}: {cell!r} is not a number"
                ) from None
    if len(set(header)) != len(header):
        raise ScenarioError(f"{path}: the header names a column twice")
    return {h: data[:, c] for c, h in enumerate(header)}


def _npz_columns(path: Path) -> dict[str, np.ndarray]:
    read_bytes(path, "an .npz file")  # one-line errors for missing / unreadable files
    try:
        with np.load(path, allow_pickle=False) as z:
            cols = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError) as exc:
        raise ScenarioError(f"{path}: not a readable .npz file ({exc})") from None
    out = {}
    for k, v in cols.items():
        if v.ndim != 1 or v.dtype.kind not in "iuf":
            raise ScenarioError(
                f"{path}: array {k!r} must be 1-D numbers (one per coefficient), not {v.shape}"
            )
        out[k] = v.astype(float)
    return out
