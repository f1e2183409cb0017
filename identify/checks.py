"""Input validation, excitation checks (paper Section 6.2) and the saturation share.

Every estimator starts with :func:`prepare`, which turns ``r, u, y`` (and any
measured disturbances) into one validated :class:`Record` and refuses records
that cannot support a closed-loop regression.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import IdentifyError, InsufficientExcitation

__all__ = ["Record", "prepare", "check_excitation", "saturation_share", "take_options", "COMMON_OPTIONS"]

# A setpoint must move at least this often: every step is one noisy look at the
# closed-loop step response, and the regression has to separate the inputs' effects.
MIN_SETPOINT_CHANGES = 5
# Saturated inputs break the linear closed-loop map (r -> u is no longer LTI);
# above this share of samples the result carries a warning.
SATURATION_WARN_SHARE = 0.05
# A data matrix whose R factor spans more than this ratio is numerically rank deficient.
MAX_CONDITION = 1e10

COMMON_OPTIONS = {
    "output_names": None,
    "input_names": None,
    "measured_names": None,
    "min_setpoint_changes": MIN_SETPOINT_CHANGES,
    "saturation_warn_share": SATURATION_WARN_SHARE,
}


@dataclass(frozen=True, eq=False)
class Record:
    """A validated record.  ``u`` holds the plant inputs then the measured disturbances.

    Attributes
    ----------
    r : (samples, setpoints) ndarray
    u : (samples, inputs + measured) ndarray
    y : (samples, outputs) ndarray
    z : (samples, setpoints + measured) ndarray
        The instruments: setpoints and measured disturbances (both exogenous).
    n_plant_inputs : int
    """

    r: np.ndarray
    u: np.ndarray
    y: np.ndarray
    z: np.ndarray
    n_plant_inputs: int
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    setpoint_names: tuple[str, ...]

    @property
    def n(self) -> int:
        return self.y.shape[0]

    @property
    def ny(self) -> int:
        return self.y.shape[1]

    @property
    def nu(self) -> int:
        return self.u.shape[1]


def take_options(method: str, options: dict[str, Any], own: dict[str, Any]) -> tuple[dict, dict]:
    """Split ``options`` into (common, method-specific) with defaults; reject unknown names."""
    known = {**COMMON_OPTIONS, **own}
    for key in options:
        if key not in known:
            raise IdentifyError(
                f"{method}: unknown option {key!r}; valid options are {', '.join(sorted(known))}"
            )
    common = {k: options.get(k, v) for k, v in COMMON_OPTIONS.items()}
    mine = {k: options.get(k, v) for k, v in own.items()}
    return common, mine


def _signal(name: str, x, n_samples: int | None) -> np.ndarray:
    try:
        a = np.array(x, dtype=float)  # a copy: the caller's array is never touched
    except (TypeError, ValueError):
        raise IdentifyError(f"{name}: not a numeric array; give a (samples, channels) array") from None
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[1] == 0:
        raise IdentifyError(f"{name}: expected a (samples, channels) array, got shape {a.shape}")
    if n_samples is not None and a.shape[0] != n_samples:
        raise IdentifyError(
            f"{name}: has {a.shape[0]} samples but y has {n_samples}; all signals must share the time axis"
        )
    if not np.all(np.isfinite(a)):
        k, c = np.argwhere(~np.isfinite(a))[0]
        raise IdentifyError(
            f"{name}: {a[k, c]} at sample {k}, channel {c}; remove or interpolate NaN/inf before identifying"
        )
    return a


def _names(name: str, value, n: int, default: list[str]) -> tuple[str, ...]:
    if value is None:
        return tuple(default)
    names = tuple(value)
    if len(names) != n or not all(isinstance(s, str) and s for s in names):
        raise IdentifyError(f"{name}: expected {n} non-empty strings, got {list(names)!r}")
    return names


def _positive_int(name: str, value, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise IdentifyError(f"{name} = {value!r}; it must be a whole number >= {minimum}")
    return int(value)


def prepare(method: str, r, u, y, lags, measured, common: dict[str, Any]) -> tuple[Record, int]:
    """Validate the record, run :func:`check_excitation`, return ``(record, lags)``."""
    lags = _positive_int("lags", lags)
    y = _signal("y", y, None)
    n = y.shape[0]
    r = _signal("r", r, n)
    u = _signal("u", u, n)
    m = np.zeros((n, 0)) if measured is None else _signal("measured", measured, n)
    ny, nup, nm = y.shape[1], u.shape[1], m.shape[1]
    out_names = _names("output_names", common["output_names"], ny, [f"y{i + 1}" for i in range(ny)])
    in_names = _names("input_names", common["input_names"], nup, [f"u{j + 1}" for j in range(nup)])
    m_names = _names("measured_names", common["measured_names"], nm, [f"d{j + 1}" for j in range(nm)])
    if r.shape[1] == ny:
        sp_names = tuple(f"setpoint {s}" for s in out_names)
    else:
        sp_names = tuple(f"setpoint r{j + 1}" for j in range(r.shape[1]))
    if r.shape[1] < nup:
        raise InsufficientExcitation(
            f"r: {r.shape[1]} setpoints cannot instrument {nup} inputs; closed-loop identification"
            " needs at least as many independently moved setpoints as manipulated inputs"
        )
    rec = Record(
        r=r,
        u=np.hstack([u, m]),
        y=y,
        z=np.hstack([r, m]),
        n_plant_inputs=nup,
        input_names=in_names + m_names,
        output_names=out_names,
        setpoint_names=sp_names,
    )
    _check(rec, lags, common["min_setpoint_changes"])
    return rec, lags


def _changes(x: np.ndarray) -> np.ndarray:
    scale = np.maximum(np.max(np.abs(x), axis=0), 1e-300)
    return np.sum(np.abs(np.diff(x, axis=0)) > 1e-9 * scale, axis=0)


def check_excitation(
    r, u, y, *, lags: int = 80, measured=None, min_setpoint_changes: int = MIN_SETPOINT_CHANGES, **names
) -> dict:
    """Refuse records that cannot inform a closed-loop regression (paper Section 6.2).

    Every estimator runs this first; the rank checks of its own data matrices
    (numerical rank of the closed-loop regression, Eq. 14) run inside it.

    Parameters
    ----------
    r : (samples, setpoints) array_like
    u : (samples, inputs) array_like
    y : (samples, outputs) array_like
    lags : int
        Markov parameters wanted; the record needs more than ``2 * lags + 1`` samples.
    measured : (samples, k) array_like, optional
    min_setpoint_changes : int
        Changes each setpoint (and measured disturbance) must make (default 5).
    **names
        ``output_names``, ``input_names``, ``measured_names`` for the messages.

    Returns
    -------
    report : dict
        ``setpoint_changes`` and ``measured_changes`` per channel, ``n_samples``.

    Raises
    ------
    InsufficientExcitation
        Naming the signal and what is missing.
    IdentifyError
        Malformed data.
    """
    common, _ = take_options("check_excitation", names, {})
    common["min_setpoint_changes"] = min_setpoint_changes
    rec, lags = prepare("check_excitation", r, u, y, lags, measured, common)
    return _check(rec, lags, min_setpoint_changes)


def _check(record: Record, lags: int, min_setpoint_changes: int) -> dict:
    need = _positive_int("min_setpoint_changes", min_setpoint_changes, 0)
    n = record.n
    if n <= 2 * lags + 1:
        raise InsufficientExcitation(
            f"y: {n} samples are too few for lags = {lags}; at least {2 * lags + 2} needed"
            " (the regression needs more rows than the Markov parameters it estimates)"
        )
    sp = _changes(record.r)
    for j, c in enumerate(sp):
        if c < need:
            raise InsufficientExcitation(
                f"r: {record.setpoint_names[j]} changes {int(c)} times in {n} samples; at least {need}"
                " needed (each setpoint step is the instrument that separates plant from controller)"
            )
    nup = record.n_plant_inputs
    for j in range(record.nu):
        if np.ptp(record.u[:, j]) == 0:
            what = "u" if j < nup else "measured"
            raise InsufficientExcitation(
                f"{what}: {record.input_names[j]} is constant over {n} samples; a constant channel"
                " carries no information about its Markov parameters (drop it or use a moving record)"
            )
    md = _changes(record.u[:, nup:]) if record.nu > nup else np.zeros(0, dtype=int)
    for j, c in enumerate(md):
        if c < need:
            raise InsufficientExcitation(
                f"measured: {record.input_names[nup + j]} changes {int(c)} times in {n} samples;"
                f" at least {need} needed to identify it as a channel"
            )
    for i in range(record.ny):
        if np.ptp(record.y[:, i]) == 0:
            raise InsufficientExcitation(
                f"y: {record.output_names[i]} is constant over {n} samples; nothing to identify"
            )
    return {"setpoint_changes": sp.tolist(), "measured_changes": md.tolist(), "n_samples": n}


def check_rank(method: str, R: np.ndarray, what: str) -> float:
    """Condition estimate ``max|R_ii| / min|R_ii|`` of a (pivoted) QR factor; raise when rank deficient."""
    d = np.abs(np.diag(R))
    cond = float(np.max(d) / np.min(d)) if np.min(d) > 0 else np.inf
    if not cond < MAX_CONDITION:
        raise InsufficientExcitation(
            f"{method}: the {what} is numerically rank deficient"
            f" (condition ~ {cond:.2g} > {MAX_CONDITION:g}); the inputs are too collinear"
            " or too little excited for this order/horizon"
        )
    return cond


def saturation_share(u: np.ndarray, u_limits, n_inputs: int) -> float | None:
    """Share of samples where at least one input sits at a bound.

    Parameters
    ----------
    u : (samples, inputs) ndarray
    u_limits : (u_min, u_max) or None
        Each a sequence of ``inputs`` numbers (``None`` or ±inf for no bound).

    Returns
    -------
    share : float or None
    """
    if u_limits is None:
        return None
    try:
        lo, hi = u_limits
        lo = np.array(
            [-np.inf if v is None else v for v in np.broadcast_to(np.asarray(lo, dtype=object), (n_inputs,))],
            dtype=float,
        )
        hi = np.array(
            [np.inf if v is None else v for v in np.broadcast_to(np.asarray(hi, dtype=object), (n_inputs,))],
            dtype=float,
        )
    except (TypeError, ValueError):
        raise IdentifyError(
            f"u_limits: expected (u_min, u_max), each a number or {n_inputs} numbers, got {u_limits!r}"
        ) from None
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
        raise IdentifyError(f"u_limits: need u_min <= u_max per input, got {lo.tolist()}, {hi.tolist()}")
    uu = u[:, :n_inputs]
    tol = 1e-6 * np.maximum(
        1.0, np.maximum(np.abs(np.where(np.isfinite(lo), lo, 0)), np.abs(np.where(np.isfinite(hi), hi, 0)))
    )
    at = (uu <= lo + tol) | (uu >= hi - tol)
    return float(np.mean(np.any(at, axis=1)))


def saturation_warnings(share: float | None, limit: float) -> tuple[str, ...]:
    if share is not None and share > limit:
        return (
            f"inputs at a bound in {100 * share:.1f} % of samples (> {100 * limit:g} %): active constraints"
            " break the linear closed-loop map, so the estimate may be biased",
        )
    return ()
