"""Markov parameters of a plant from closed-loop routine data.

Four estimators with one signature (plain arrays in, one
:class:`MarkovEstimate` out; no simulator objects):

- :func:`subspace` - the paper's closed-loop subspace method (Eqs. 8-14);
- :func:`varx` - a high-order VARX predictor (PBSID/SSARX family);
- :func:`kernel` - kernel-regularised estimates with hyperparameters by
  marginal likelihood: by default a VARX-prewhitened FIR of ``h`` under DC
  priors that start at each channel's dead time (``structure="varx"``: TC/DC
  priors on the VARX predictor itself);
- :func:`foptd` - a prediction-error fit of FOPTD channels started from a
  given structure (the control model's gains, time constants and delays).

``fn(r, u, y, *, lags=80, measured=None, u_limits=None, **options)``.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable

import numpy as np

from .checks import check_excitation
from .errors import IdentifyError, InsufficientExcitation
from .kernel import holds as _kernel_holds
from .kernel import kernel
from .result import MarkovEstimate
from .structured import foptd
from .subspace import subspace
from .varx import varx

__all__ = [
    "subspace",
    "varx",
    "kernel",
    "foptd",
    "estimate",
    "holds",
    "resolve",
    "METHODS",
    "MarkovEstimate",
    "IdentifyError",
    "InsufficientExcitation",
    "check_excitation",
]

METHODS: dict[str, Callable[..., MarkovEstimate]] = {
    "subspace": subspace,
    "varx": varx,
    "kernel": kernel,
    "foptd": foptd,
}


def holds(method: str, ny: int, nu: int, lags: int, **options) -> bool:
    """Whether ``method`` with these options returns ``info["hold"]``, settings another record's
    estimate can take back as option ``hold`` to be the same estimator (:func:`.kernel.holds`:
    the kernel's per-output route); False for every other method."""
    return method == "kernel" and _kernel_holds(ny, nu, lags, **options)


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


_SIGNATURE = "fn(r, u, y, *, lags=..., **options)"


def _has_signature(fn: Callable[..., object]) -> bool:
    try:
        inspect.signature(fn)
    except (TypeError, ValueError):
        return False
    return True


def _bind_problem(fn: Callable[..., object], args: tuple, kw: dict) -> str | None:
    """Why ``fn`` cannot take an estimator's arguments; None if it can or its signature is unknown."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):  # some built-ins have none: the call itself will tell
        return None
    try:
        sig.bind(*args, **kw)
    except TypeError as exc:
        return str(exc)
    return None


def estimate(method: str, r, u, y, **kw) -> MarkovEstimate:
    """Run the estimator ``method`` (see :func:`resolve`) on ``r, u, y``.

    A user method is checked on both sides: it must accept the estimator arguments
    ``fn(r, u, y, *, lags=..., ...)`` and return a :class:`MarkovEstimate` whose
    Markov parameters are not all zero (an estimate that saw no response of any
    channel cannot say whether the model matches; read as "no mismatch" it would be
    a confident wrong answer).

    Returns
    -------
    MarkovEstimate

    Raises
    ------
    IdentifyError
        Unknown method, a method that cannot be called with the estimator arguments,
        or one that does not return a usable MarkovEstimate.
    """
    fn = resolve(method)
    user = method not in METHODS
    unknown_signature = False
    if user:
        problem = _bind_problem(fn, (r, u, y), kw)
        if problem:
            raise IdentifyError(f"method = {method!r} is not an estimator {_SIGNATURE}: {problem}")
        unknown_signature = not _has_signature(fn)
    try:
        out = fn(r, u, y, **kw)
    except TypeError as exc:
        if not unknown_signature:  # a bug inside an estimator that takes the arguments: not ours to hide
            raise
        raise IdentifyError(f"method = {method!r} is not an estimator {_SIGNATURE}: {exc}") from None
    if not isinstance(out, MarkovEstimate):
        raise IdentifyError(f"method = {method!r} returned {type(out).__name__}, expected a MarkovEstimate")
    if not np.all(np.isfinite(out.h)):
        raise IdentifyError(f"method = {method!r} returned Markov parameters that are not all finite")
    if out.h.size and not np.any(out.h):
        raise IdentifyError(
            f"method = {method!r} returned Markov parameters that are all zero: no channel's response"
            " was identified, so the data cannot tell whether the model matches (inconclusive)"
        )
    return out
