"""Conversion of an :class:`~sim.foptd.FOPTDModel` to python-control (independent oracle)."""

from __future__ import annotations

import control
import numpy as np


def to_control(model) -> control.StateSpace:
    """``model`` as a discrete ``control.StateSpace`` with ``dt = sample_time``.

    Each nonzero channel is ``c2d(K/(T s + 1), Ts, 'zoh') * z^-θ``; the channels
    are joined with ``control.append`` and wired by static input-fan-out and
    output-summing matrices.  MIMO ``tf2ss`` would need slycot; this does not.
    """
    ts = model.sample_time
    ny, nu = model.shape
    pieces, rows, cols = [], [], []
    for i in range(ny):
        for j in range(nu):
            k = model.gain[i, j]
            if k == 0:
                continue
            g = control.c2d(control.tf([k], [model.time_constant[i, j], 1.0]), ts, method="zoh")
            d = int(model.delay_samples[i, j])
            if d:
                g = g * control.tf([1.0], [1.0] + [0.0] * d, ts)
            pieces.append(control.ss(g))
            rows.append(i)
            cols.append(j)
    names = {"inputs": list(model.input_names), "outputs": list(model.output_names)}
    if not pieces:
        z = np.zeros
        return control.ss(z((0, 0)), z((0, nu)), z((ny, 0)), z((ny, nu)), ts, **names)
    blk = control.append(*pieces)
    fan_in = np.zeros((len(pieces), nu))
    fan_in[np.arange(len(pieces)), cols] = 1.0
    sum_out = np.zeros((ny, len(pieces)))
    sum_out[rows, np.arange(len(pieces))] = 1.0
    a, b, c, d = blk.A, blk.B @ fan_in, sum_out @ blk.C, sum_out @ blk.D @ fan_in
    return control.ss(a, b, c, d, ts, **names)
