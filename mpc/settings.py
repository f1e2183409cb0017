"""Frozen, validated MPC settings (the reasons for the defaults are in :class:`MPCSettings`' Notes)."""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields

from .errors import MPCSettingsError

__all__ = ["MPCSettings"]

PerChannel = float | tuple[float, ...]


@dataclass(frozen=True)
class MPCSettings:
    """Tuning and constraints of :class:`mpc.MPC`.

    Per-channel fields take one number for every channel or a sequence with one
    entry per output (``output_weight``) or per input (``move_weight``,
    ``u_min``, ``u_max``, ``du_max``); the lengths are checked against the
    model when the controller is built.  Sequences are stored as tuples.

    Parameters
    ----------
    prediction_horizon : int
        P, samples over which output errors are penalised (30 = about 1.5 of
        Wood–Berry's longest time constant plus its longest delay).
    control_horizon : int
        M <= P, number of free moves; the input is held after them.
    output_weight : float or (outputs,) sequence
        Weight on the squared tracking error of each output (> = 0, not all 0).
    move_weight : float or (inputs,) sequence
        Move suppression: weight on each squared input move (> 0, so the QP is
        strictly convex).
    u_min, u_max : float or (inputs,) sequence
        Input bounds in deviation units; ``-inf``/``inf`` for none.  The plant
        starts at rest with u = 0, so ``u_min <= 0 <= u_max``.
    du_max : float or (inputs,) sequence
        Bound on ``|u_k - u_{k-1}|`` (> 0; ``inf`` for none).
    eps_abs, eps_rel : float
        OSQP's absolute and relative tolerances (> 0).
    max_iter : int
        OSQP's iteration limit per solve (>= 1).
    solver : str
        ``"osqp"`` (persistent OSQP object, the fast path) or any other
        installed qpsolvers backend name, or ``"qpsolvers:<name>"`` (e.g.
        ``"qpsolvers:osqp"``): a slow cross-check that sets the solver up on
        every call.
    shortcut : bool
        Skip the solver when the unconstrained optimum meets every bound (it is
        then exactly the QP's optimum).
    ramp_filter : float
        κ in (0, 1]: weight of the newest bias change in the slope estimate of
        an output with an integrating channel (its ramp disturbance model, see
        :mod:`mpc.controller`).  1 uses the last change, exact for a constant
        load and the noisiest; a smaller κ averages the slope over about 1/κ
        samples.  Offset-free for every κ; no effect on models without
        integrating channels.

    Raises
    ------
    MPCSettingsError
        Naming the field, the value and the fix.

    Notes
    -----
    The defaults are chosen for the Wood–Berry column of the paper's Eq. (20)
    at a 1-minute sample time (Section 5) under the project's standard
    excitation (setpoint random steps of amplitude 1 held 30–90 samples,
    feed-flow steps of 0.1, measurement noise 0.032): the loop tracks briskly
    and the input bounds rarely bind, which is what closed-loop identification
    of the plant wants.  Another plant needs its own horizons and bounds.

    * P = 30, M = 5: the horizon covers the longest delay (7 min) plus about
      1.5 of the longest time constant (21 min); longer horizons or fewer
      moves change the tracking little.
    * output weight 1, move weight 2: ``Su'Q Su`` has diagonal entries in the
      thousands, so this is light suppression: brisk moves, with the loop
      stable and offset-free under every mismatch of the paper's Tables 2–8.
    * u in [-1, 1], ``|du| <= 0.5``: wider than the steady and transient inputs
      the standard setpoints need, so the level bounds do not bind and the rate
      bound binds only on the largest setpoint jumps: the solver path is
      exercised but rare.
    * OSQP eps 1e-9: a looser tolerance leaves visible errors against an exact
      active-set solver on states with active bounds; the tighter one costs
      little because the solver is warm-started and needed on few samples.

    Examples
    --------
    >>> MPCSettings(prediction_horizon=20, u_max=[1.0, 2.0]).u_max
    (1.0, 2.0)
    """

    prediction_horizon: int = 30
    control_horizon: int = 5
    output_weight: PerChannel = 1.0
    move_weight: PerChannel = 2.0
    u_min: PerChannel = -1.0
    u_max: PerChannel = 1.0
    du_max: PerChannel = 0.5
    eps_abs: float = 1e-9
    eps_rel: float = 1e-9
    max_iter: int = 10_000
    solver: str = "osqp"
    shortcut: bool = True
    ramp_filter: float = 1.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "prediction_horizon", _whole("prediction_horizon", self.prediction_horizon))
        set_(self, "control_horizon", _whole("control_horizon", self.control_horizon))
        if self.control_horizon > self.prediction_horizon:
            raise MPCSettingsError(
                f"control_horizon = {self.control_horizon} exceeds prediction_horizon ="
                f" {self.prediction_horizon}; use control_horizon <= prediction_horizon"
            )
        ow = _per_channel("output_weight", self.output_weight, allow_inf=False)
        if min(_as_tuple(ow)) < 0 or max(_as_tuple(ow)) == 0:
            raise MPCSettingsError(f"output_weight = {_show(ow)}; weights must be >= 0 and not all 0")
        set_(self, "output_weight", ow)
        mw = _per_channel("move_weight", self.move_weight, allow_inf=False)
        if min(_as_tuple(mw)) <= 0:
            raise MPCSettingsError(
                f"move_weight = {_show(mw)}; every move weight must be > 0 (it keeps the QP strictly convex)"
            )
        set_(self, "move_weight", mw)
        lo = _per_channel("u_min", self.u_min, allow_inf=True)
        hi = _per_channel("u_max", self.u_max, allow_inf=True)
        du = _per_channel("du_max", self.du_max, allow_inf=True)
        if max(_as_tuple(lo)) > 0 or math.inf in _as_tuple(lo):
            raise MPCSettingsError(
                f"u_min = {_show(lo)}; it must be <= 0 (the plant starts at rest, u = 0) and not +inf"
            )
        if min(_as_tuple(hi)) < 0 or -math.inf in _as_tuple(hi):
            raise MPCSettingsError(
                f"u_max = {_show(hi)}; it must be >= 0 (the plant starts at rest, u = 0) and not -inf"
            )
        if min(_as_tuple(du)) <= 0:
            raise MPCSettingsError(f"du_max = {_show(du)}; it must be > 0 (use inf for no rate bound)")
        set_(self, "u_min", lo)
        set_(self, "u_max", hi)
        set_(self, "du_max", du)
        for name in ("eps_abs", "eps_rel"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not (0 < float(v) < math.inf):
                raise MPCSettingsError(f"{name} = {v!r}; it must be a finite number > 0")
            set_(self, name, float(v))
        set_(self, "max_iter", _whole("max_iter", self.max_iter))
        if not isinstance(self.solver, str) or not self.solver:
            raise MPCSettingsError(f"solver = {self.solver!r}; give a qpsolvers backend name such as 'osqp'")
        if not isinstance(self.shortcut, bool):
            raise MPCSettingsError(f"shortcut = {self.shortcut!r}; it must be true or false")
        k = self.ramp_filter
        if isinstance(k, bool) or not isinstance(k, numbers.Real) or not 0 < k <= 1:
            raise MPCSettingsError(f"ramp_filter = {k!r}; it must be a number in (0, 1]")
        set_(self, "ramp_filter", float(k))

    @classmethod
    def from_dict(cls, mapping: Mapping) -> MPCSettings:
        """Settings from a mapping such as a TOML table; lists are accepted for sequences.

        Raises
        ------
        MPCSettingsError
            For a key that is not a setting (naming it and listing the allowed
            keys) or any invalid value.

        Examples
        --------
        >>> MPCSettings.from_dict({"control_horizon": 3, "du_max": [0.2, 0.3]}).du_max
        (0.2, 0.3)
        """
        if not isinstance(mapping, Mapping):
            raise MPCSettingsError(
                f"MPC settings: expected a table of settings, got {type(mapping).__name__}"
            )
        allowed = [f.name for f in fields(cls)]
        for key in mapping:
            if key not in allowed:
                raise MPCSettingsError(
                    f"MPC settings: unknown key {key!r}; allowed keys are {', '.join(allowed)}"
                )
        return cls(**dict(mapping))

    def per_channel(self, name: str, n: int, what: str) -> tuple[float, ...]:
        """Setting ``name`` broadcast to ``n`` channels (``what`` = "outputs"/"inputs").

        Raises
        ------
        MPCSettingsError
            When a sequence has the wrong length for the model.
        """
        v = getattr(self, name)
        if isinstance(v, tuple):
            if len(v) != n:
                raise MPCSettingsError(
                    f"{name} = {_show(v)} has {len(v)} entries; the model has {n} {what}:"
                    f" give one number or {n}"
                )
            return v
        return (v,) * n


def _whole(name: str, v) -> int:
    ok = isinstance(v, numbers.Integral) or (isinstance(v, float) and v.is_integer())
    if isinstance(v, bool) or not ok or v < 1:
        raise MPCSettingsError(f"{name} = {v!r}; it must be a whole number >= 1")
    return int(v)


def _per_channel(name: str, v, *, allow_inf: bool) -> PerChannel:
    if isinstance(v, Sequence) and not isinstance(v, str):
        if len(v) == 0:
            raise MPCSettingsError(f"{name} = []; give a number or one number per channel")
        return tuple(_number(f"{name}[{k}]", x, allow_inf) for k, x in enumerate(v))
    if hasattr(v, "tolist") and not isinstance(v, numbers.Real):  # a numpy array
        return _per_channel(name, v.tolist(), allow_inf=allow_inf)
    return _number(name, v, allow_inf)


def _number(name: str, x, allow_inf: bool) -> float:
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        raise MPCSettingsError(f"{name} = {x!r}; expected a number")
    x = float(x)
    if math.isnan(x) or (not allow_inf and math.isinf(x)):
        raise MPCSettingsError(f"{name} = {x!r}; it must be a finite number")
    return x


def _as_tuple(v: PerChannel) -> tuple[float, ...]:
    return v if isinstance(v, tuple) else (v,)


def _show(v: PerChannel) -> str:
    return repr(list(v)) if isinstance(v, tuple) else repr(v)
