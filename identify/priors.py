"""TC and DC (stable-spline) prior kernels and their tridiagonal inverses in closed form.

TC ``K[k, l] = c λ^max(k, l)`` and DC ``K[k, l] = c λ^((k+l)/2) ρ^|k-l|``
(Chen, Ohlsson & Ljung 2012; TC is DC with ``ρ = √λ``), ``k, l = 1..m``.
``K^{-1}`` of both is tridiagonal: TC is a Brownian-motion covariance at times
``λ^k``, DC is ``D T D`` with ``D = diag(λ^(k/2))`` and the AR(1) correlation
``T = ρ^|k-l|``.  :func:`precision_parts` gives the band of a unit-``c`` inverse, its log
determinant and their shape derivatives, as :class:`identify._tc.Marginal` uses
them at every marginal-likelihood step.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

__all__ = ["tc_kernel", "tc_precision", "dc_kernel", "dc_precision"]


def tc_kernel(m: int, c: float, lam: float) -> np.ndarray:
    """TC kernel ``K[k, l] = c λ^max(k, l)``, ``k, l = 1..m``; shape ``(m, m)``."""
    k = np.arange(1, m + 1)
    return c * lam ** np.maximum.outer(k, k).astype(float)


def _tc_precision_parts(m: int, lam: float):
    """Tridiagonal inverse of ``λ^max(k,l)`` and its λ-derivative, plus log det and its derivative.

    ``λ^max(k,l) = min(t_k, t_l)`` with ``t_k = λ^k``: a Brownian-motion
    covariance, whose precision is tridiagonal with increments
    ``d_k = t_k - t_{k+1} = λ^k (1 - λ)`` (k < m) and ``d_m = λ^m``.
    """
    k = np.arange(1, m + 1, dtype=float)
    d = lam**k * (1.0 - lam)
    d[-1] = lam**m
    dd = k * lam ** (k - 1) * (1.0 - lam) - lam**k
    dd[-1] = m * lam ** (m - 1)
    inv = 1.0 / d
    dinv = -dd / d**2
    diag = inv.copy()
    diag[1:] += inv[:-1]
    ddiag = dinv.copy()
    ddiag[1:] += dinv[:-1]
    off = -inv[:-1]  # Q[k, k-1] for k = 2..m
    doff = -dinv[:-1]
    logdet = float(np.sum(np.log(d)))
    dlogdet = float(np.sum(dd / d))
    return diag, off, ddiag, doff, logdet, dlogdet


def tc_precision(m: int, c: float, lam: float) -> np.ndarray:
    """Closed-form inverse of :func:`tc_kernel`, shape ``(m, m)`` (tridiagonal)."""
    diag, off, *_ = _tc_precision_parts(m, lam)
    Q = np.diag(diag) + np.diag(off, -1) + np.diag(off, 1)
    return Q / c


def dc_kernel(m: int, c: float, lam: float, rho: float) -> np.ndarray:
    """DC kernel ``K[k, l] = c λ^((k+l)/2) ρ^|k-l|``, ``k, l = 1..m``; shape ``(m, m)``."""
    k = np.arange(1, m + 1, dtype=float)
    return c * lam ** (np.add.outer(k, k) / 2.0) * rho ** np.abs(np.subtract.outer(k, k))


@lru_cache(maxsize=128)
def _lags(m: int) -> tuple[np.ndarray, np.ndarray, float]:
    """``k = 1..m``, ``k + 1/2`` for ``k = 1..m-1`` (read-only) and ``Σ k``: per-size constants."""
    k = np.arange(1, m + 1, dtype=float)
    kh = k[:-1] + 0.5
    k.flags.writeable = kh.flags.writeable = False
    return k, kh, float(k.sum())


def _dc_precision_parts(m: int, lam: float, rho: float):
    """Tridiagonal inverse of the unit-``c`` DC kernel, log det, and their (λ, ρ)-derivatives.

    ``T^{-1} = tridiag(-ρ, [1, 1+ρ², ..., 1+ρ², 1], -ρ) / (1 - ρ²)`` and
    ``K^{-1} = D^{-1} T^{-1} D^{-1}`` with ``D = diag(λ^(k/2))``.  (Evaluated at
    every marginal-likelihood step, hence scalars times the scaling instead of
    filled arrays.)
    """
    k, kh, ksum = _lags(m)
    a = 1.0 / (1.0 - rho**2)
    da = 2.0 * rho * a * a
    s_d, s_o = lam**-k, lam**-kh
    if m == 1:
        diag, dd = s_d.copy(), np.zeros(1)
    else:
        diag = ((1.0 + rho**2) * a) * s_d
        dd = (2.0 * rho * a + (1.0 + rho**2) * da) * s_d
        diag[0], diag[-1] = a * s_d[0], a * s_d[-1]
        dd[0], dd[-1] = da * s_d[0], da * s_d[-1]
    off = (-rho * a) * s_o
    lam_part = (-k / lam * diag, -kh / lam * off, ksum / lam)
    rho_part = (dd, (-a - rho * da) * s_o, float(-2.0 * rho * (m - 1) * a))
    logdet = float(ksum * np.log(lam) + (m - 1) * np.log1p(-(rho**2)))
    return diag, off, logdet, [lam_part, rho_part]


def dc_precision(m: int, c: float, lam: float, rho: float) -> np.ndarray:
    """Closed-form inverse of :func:`dc_kernel`, shape ``(m, m)`` (tridiagonal)."""
    diag, off, *_ = _dc_precision_parts(m, lam, rho)
    return (np.diag(diag) + np.diag(off, -1) + np.diag(off, 1)) / c


def precision_parts(kernel: str, m: int, shape) -> tuple:
    """``(diag, off, log det, [(d diag, d off, d log det) per shape parameter])`` of a unit-c kernel."""
    if kernel == "dc":
        return _dc_precision_parts(m, float(shape[0]), float(shape[1]))
    diag, off, ddiag, doff, ld, dld = _tc_precision_parts(m, float(shape[0]))
    return diag, off, ld, [(ddiag, doff, dld)]
