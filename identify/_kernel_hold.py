"""Option ``hold`` of the kernel estimator's per-output route: another estimate's hyperparameters.

:func:`hold_of` writes an estimate's hyperparameters as ``info["hold"]`` (plain lists, JSON-able),
:func:`read_hold` checks one given back against the estimate that takes it, and :func:`move_lr` is
the margin by which a held channel's earlier prior start releases it (:mod:`identify._decoupled`).
Why hold at all: :func:`identify.kernel.holds`.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from .errors import IdentifyError

__all__ = ["HOLD_MOVE_LEVEL", "hold_of", "move_lr", "read_hold"]

# the chance that noise alone releases a held channel of a record (see move_lr)
HOLD_MOVE_LEVEL = 1e-3


def move_lr(channels: int) -> float:
    """The ``-2 log L`` a held channel's earlier prior start must gain before the channel is tuned on
    the record: a one-degree-of-freedom likelihood-ratio test at ``HOLD_MOVE_LEVEL``, Bonferroni over
    the plant's channels: a moved dead time on a channel the record resolves passes it; a weak
    channel's best start, which noise alone moves, stays held."""
    return float(chi2.isf(HOLD_MOVE_LEVEL / max(channels, 1), 1))


def hold_of(
    c, s2, shape, skip, ny: int, nu: int, N: int, kern: str, given: dict | None, order: int | None = None
) -> dict:
    """Per-output hyperparameters (``c`` and ``shape`` per channel, ``s2`` per output, prior starts
    ``skip``) as option ``hold`` takes them back (plain lists):
    ``gamma = log(c / σ²)``, the starts and the kernel shape per output and input, ``free``:
    the channels a held estimate tunes on its own record (none, or the ``given`` hold's), and the
    stage-1 VARX ``order`` (a hyperparameter of the noise model like the others: held, the BIC search
    over 1..max_order, a sixth of a 10x10 estimate, is not repeated)."""
    s2 = np.repeat(s2, nu)
    free = np.zeros((ny, nu), dtype=bool) if given is None else given["free"]
    return {
        "kernel": kern.upper(),
        "fir_lags": N,
        "gamma": (np.log(c) - np.log(s2)).reshape(ny, nu).tolist(),
        "shape": np.asarray(shape).reshape(-1, ny, nu).tolist(),
        "skip": np.asarray(skip).reshape(ny, nu).tolist(),
        "free": np.asarray(free, dtype=bool).tolist(),
        **({} if order is None else {"order": int(order)}),
    }


def read_hold(hold, route: str, ny: int, nu: int, N: int, kern: str) -> dict | None:
    """Option ``hold`` checked against this estimate (None: none given), arrays per output."""
    if hold is None:
        return None
    where = "kernel: hold"
    if route != "per_output":
        raise IdentifyError(
            f"{where}: only the per-output route holds hyperparameters; set route='per_output'"
        )
    try:
        kind, lags = str(hold["kernel"]).lower(), int(hold["fir_lags"])
        gam = np.asarray(hold["gamma"], dtype=float)
        shape = np.asarray(hold["shape"], dtype=float)
        skip = np.asarray(hold["skip"])
        free = np.asarray(hold["free"])
    except (KeyError, TypeError, ValueError) as exc:
        raise IdentifyError(f"{where}: not the info['hold'] of a kernel estimate ({exc})") from None
    if kind != kern or lags != N:
        raise IdentifyError(
            f"{where}: held for kernel {kind!r} with {lags} FIR lags, this estimate has {kern!r} with {N};"
            " estimate with the same options as the record the hold came from"
        )
    ns = 1 + (kern == "dc")
    if shape.shape != (ns, ny, nu) or any(a.shape != (ny, nu) for a in (gam, skip, free)):
        raise IdentifyError(f"{where}: shaped for another plant than this {ny} x {nu} record")
    if not (np.all(np.isfinite(gam)) and np.all(np.isfinite(shape))):
        raise IdentifyError(f"{where}: gamma and shape must be finite")
    if not np.issubdtype(skip.dtype, np.integer) or np.any(skip < 0) or np.any(skip >= N):
        raise IdentifyError(f"{where}: skip must be whole numbers in 0..{N - 1}")
    if free.dtype != bool:
        raise IdentifyError(f"{where}: free must be true or false per channel")
    order = hold.get("order")  # a hold written before the order was held has none: searched
    if order is not None and (isinstance(order, bool) or not isinstance(order, int) or order < 1):
        raise IdentifyError(f"{where}: order must be a whole number >= 1, got {order!r}")
    return {"gamma": gam, "shape": shape, "skip": skip.astype(int), "free": free, "order": order}
