"""Named factories for the records tests identify: open-loop FIR data and closed-loop runs.

Other test modules import from here (as ``plants``)::

    from records import FIR_LAGS, fir_record, closed_loop_record
"""

from __future__ import annotations

import numpy as np

from mpm_testbed import sim

__all__ = [
    "FIR_LAGS",
    "assert_close",
    "closed_loop_record",
    "convolve",
    "fir_record",
    "unmeasured_disturbance",
]

FIR_LAGS = 8


def convolve(h: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Oracle: y[t] = Σ_{k=1}^{N} h_k u[t-k], by explicit loops (zero before the record)."""
    n = u.shape[0]
    y = np.zeros((n, h.shape[1]))
    for t in range(n):
        for k in range(1, min(t, h.shape[0]) + 1):
            y[t] += h[k - 1] @ u[t - k]
    return y


def fir_record(n=600, seed=0, ny=2, nu=2, nm=0):
    """Open-loop data from a random FIR of FIR_LAGS coefficients; r = u (its own instrument).

    Returns ``(u, measured, y, h)``: ``(n, nu)``, ``(n, nm)``, ``(n, ny)`` and ``(FIR_LAGS, ny, nu + nm)``.
    """
    rng = np.random.default_rng(seed)
    h = rng.standard_normal((FIR_LAGS, ny, nu + nm)) * np.exp(-0.3 * np.arange(FIR_LAGS))[:, None, None]
    x = rng.standard_normal((n, nu + nm))
    y = convolve(h, x)
    return x[:, :nu], x[:, nu:], y, h


def unmeasured_disturbance(outputs: int) -> sim.FOPTDModel:
    """A one-input FOPTD disturbance reaching each of up to three outputs with its own dynamics."""
    if not 1 <= outputs <= 3:
        raise ValueError(f"outputs = {outputs}: the disturbance model has 1 to 3 outputs")
    return sim.FOPTDModel(
        [[1.0], [0.8], [0.6]][:outputs], [[8.0], [6.0], [7.0]][:outputs], [[0.0], [1.0], [2.0]][:outputs]
    )


def closed_loop_record(
    plant: sim.FOPTDModel,
    controller,
    n: int,
    seed: int,
    *,
    dwell: tuple[int, int] = (10, 40),
    disturbance_std: float = 1.0,
    noise_std: float = 0.05,
) -> sim.ClosedLoopResult:
    """``n`` samples of ``plant`` under ``controller``: unit random setpoint steps held ``dwell``
    samples, a white disturbance through :func:`unmeasured_disturbance`, white output noise.

    One ``default_rng(seed)`` draws, in order, the setpoints, the disturbance and the noise.
    """
    rng = np.random.default_rng(seed)
    ny = plant.n_outputs
    r = sim.random_steps(n, [1.0] * ny, dwell, rng)
    w = sim.white(n, disturbance_std, rng, channels=1)
    return sim.closed_loop(
        plant,
        controller,
        r,
        disturbance_model=unmeasured_disturbance(ny),
        disturbance=w,
        noise_std=noise_std,
        rng=rng,
    )


def assert_close(a, b, rtol: float) -> None:
    """``a`` equals ``b`` to ``rtol`` of the largest ``|b|`` (an absolute bound, so zeros compare too)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    np.testing.assert_allclose(a, b, rtol=0, atol=rtol * float(np.max(np.abs(b))))
