"""The sampled FOPTD channel ``k e^{-θ s}/(t s + 1)`` with a delay between samples, and its derivatives.

Sample time 1 (t and θ in samples), zero-order hold, from rest: the exact discretisation at whole-sample
delays and continuous in θ between them.  :mod:`identify.structured` fits these channels to data;
``benchmarks/oracle_bound.py`` takes the derivatives for the Cramér-Rao bound of such a fit.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

__all__ = ["foptd_impulse", "foptd_response", "foptd_sensitivities", "unit_pulse"]


def _taps(k: float, t: float, theta: float) -> tuple[int, float, float, float]:
    """``(d, b1, b2, a)``: ``k e^{-θ s}/(t s + 1)`` under a zero-order hold (sample time 1) is
    ``(b1 q^-(d+1) + b2 q^-(d+2)) / (1 - a q^-1)``.

    With ``θ = d + f`` (whole samples d, fraction f) the held input seen over ``[n, n+1)`` is
    ``u[n-d-1]`` for the first f of the sample and ``u[n-d]`` for the rest, so
    ``b1 = k (1 - a^{1-f})``, ``b2 = k (a^{1-f} - a)``, ``a = e^{-1/t}``: continuous in θ across
    whole samples, and the exact discretisation at whole-sample delays."""
    d = int(np.floor(theta))
    f = theta - d
    a = float(np.exp(-1.0 / t))
    g = a ** (1 - f)
    return d, k * (1 - g), k * (g - a), a


def _delayed(u: np.ndarray, lag: int) -> np.ndarray:
    """``u`` delayed by ``lag`` samples from rest (zeros first)."""
    out = np.zeros_like(u)
    if lag < u.shape[0]:
        out[lag:] = u[: u.shape[0] - lag]
    return out


def foptd_response(u, k: float, t: float, theta: float) -> np.ndarray:
    """Output of the channel ``k e^{-θ s}/(t s + 1)`` (t, θ in samples) to the held input ``u``,
    from rest; ``u`` may be ``(samples,)`` or ``(samples, columns)``."""
    d, b1, b2, a = _taps(k, t, theta)
    u = np.asarray(u, dtype=float)
    x = b1 * _delayed(u, d + 1) + b2 * _delayed(u, d + 2)
    return lfilter([1.0], [1.0, -a], x, axis=0)


def unit_pulse(lags: int) -> np.ndarray:
    """``[1, 0, .., 0]`` of ``lags + 1`` samples: its response's samples 1.. are Markov parameters."""
    pulse = np.zeros(lags + 1)
    pulse[0] = 1.0
    return pulse


def foptd_impulse(lags: int, k: float, t: float, theta: float) -> np.ndarray:
    """Markov parameters ``h[0..lags-1]`` (coefficients of ``q^-1 .. q^-lags``) of the channel."""
    return foptd_response(unit_pulse(lags), k, t, theta)[1:]


def foptd_sensitivities(u: np.ndarray, k: float, t: float, theta: float) -> tuple[np.ndarray, np.ndarray]:
    """The response to the 1-D input ``u`` and its derivatives ``(samples, 3)`` in (k, log t, θ).

    Analytic: with the taps of :func:`_taps`, ``∂/∂θ`` acts on b1, b2 through the fraction f (the
    right derivative at whole samples, where the response has a kink) and ``∂/∂a`` on the taps and
    the pole, ``∂y/∂a = (∂b/∂a)(q) u / (1 - a q^-1) + q^-1 y / (1 - a q^-1)``, ``∂a/∂log t = a/t``."""
    d, b1, b2, a = _taps(k, t, theta)
    f = theta - d
    g = a ** (1 - f)
    u1, u2 = _delayed(u, d + 1), _delayed(u, d + 2)
    ln_a = -1.0 / t
    af = a ** (-f)
    x = np.column_stack(
        [
            b1 * u1 + b2 * u2,  # the response's numerator part
            u1 * (1 - g) + u2 * (g - a),  # per unit gain
            k * g * ln_a * (u1 - u2),  # d/dθ
            -k * (1 - f) * af * u1 + k * ((1 - f) * af - 1) * u2,  # d/da, taps
        ]
    )
    Y = lfilter([1.0], [1.0, -a], x, axis=0)
    y = Y[:, 0]
    da = Y[:, 3] + lfilter([0.0, 1.0], [1.0, -a], y)
    return y, np.column_stack([Y[:, 1], da * a / t, Y[:, 2]])
