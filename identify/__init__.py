"""Markov parameters of a plant from closed-loop routine data.

Three estimators with one signature (plain arrays in, one
:class:`MarkovEstimate` out; no simulator objects):

- :func:`subspace` - the paper's closed-loop subspace method (Eqs. 8-14);
- :func:`varx` - a high-order VARX predictor (PBSID/SSARX family);
- :func:`kernel` - kernel-regularised estimates with hyperparameters by
  marginal likelihood: by default a VARX-prewhitened FIR of ``h`` under DC
  priors that start at each channel's dead time (``structure="varx"``: TC/DC
  priors on the VARX predictor itself).

``fn(r, u, y, *, lags=80, measured=None, u_limits=None, **options)``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable

from .checks import check_excitation
from .errors import IdentifyError, InsufficientExcitation
from .kernel import kernel
from .result import MarkovEstimate
from .subspace import subspace
from .varx import varx

__all__ = [
    "subspace",
    "varx",
    "kernel",
    "estimate",
    "resolve",
    "METHODS",
    "MarkovEstimate",
    "IdentifyError",
    "InsufficientExcitation",
    "check_excitation",
]

METHODS: dict[str, Callable[..., MarkovEstimate]] = {"subspace": subspace, "varx": varx, "kernel": kernel}


def resolve(method: str) -> Callable[..., MarkovEstimate]:
    """The estimator named ``method``: a key of :data:`METHODS` or ``"package.module:function"``."""
    if not isinstance(method, str):
        raise IdentifyError(f"method: expected a name, got {method!r}")
    if method in METHODS:
        return METHODS[method]
    if ":" not in method:
        raise IdentifyError(
            f"method = {method!r}; use one of {', '.join(METHODS)} or 'package.module:function'"
        )
    mod_name, _, fn_name = method.partition(":")
    try:
        fn = getattr(importlib.import_module(mod_name), fn_name)
    except (ImportError, AttributeError) as exc:
        raise IdentifyError(f"method = {method!r} cannot be loaded ({exc}); check the module path") from None
    if not callable(fn):
        raise IdentifyError(f"method = {method!r} is not callable")
    return fn


def estimate(method: str, r, u, y, **kw) -> MarkovEstimate:
    """Run the estimator ``method`` (see :func:`resolve`) on ``r, u, y``.

    Returns
    -------
    MarkovEstimate

    Raises
    ------
    IdentifyError
        Unknown method, or a user method that does not return a MarkovEstimate.
    """
    out = resolve(method)(r, u, y, **kw)
    if not isinstance(out, MarkovEstimate):
        raise IdentifyError(f"method = {method!r} returned {type(out).__name__}, expected a MarkovEstimate")
    return out
