"""Output prediction over the horizon from the control model P0.

The free response comes from the delay-augmented state space of
:func:`sim.realise` (one shift register per input plus one first-order state
per channel), and the forced response from the DMC dynamic matrix of step
response coefficients.  For an FOPTD matrix this is exact — no truncated
step-response model, whose state would be ``N x inputs`` long with
``N`` >= settling time — and small (Wood–Berry: 14 states), while the
unconstrained law is still literally the DMC law ``(Su'Q Su + R)^-1 Su'Q e``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpm_testbed.sim import Model, realise

__all__ = ["Prediction", "prediction"]


@dataclass(frozen=True, eq=False)
class Prediction:
    """Prediction matrices for horizon P and control horizon M.

    With model state ``x`` (inputs up to ``u_{k-1}`` applied), previous input
    ``u_prev`` and moves ``ΔU = [Δu_k; ...; Δu_{k+M-1}]`` (input held after
    them), the stacked outputs ``Y = [y_{k+1}; ...; y_{k+P}]`` are
    ``Y = phi x + gamma u_prev + su ΔU``.

    Attributes
    ----------
    A : (states, states) ndarray
    B : (states, inputs) ndarray
    C : (outputs, states) ndarray
        The control model's realisation, ``x_{k+1} = A x_k + B u_k``, ``y_k = C x_k``.
    phi : (P * outputs, states) ndarray
        ``[C A; C A^2; ...; C A^P]``: free response of the state.
    gamma : (P * outputs, inputs) ndarray
        Step response ``[s_1; ...; s_P]``: response to holding ``u_prev``.
    su : (P * outputs, M * inputs) ndarray
        DMC dynamic matrix, block ``(j, l)`` = ``s_{j-l+1}`` (0 when ``j < l``).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    phi: np.ndarray
    gamma: np.ndarray
    su: np.ndarray


def prediction(model: Model, prediction_horizon: int, control_horizon: int) -> Prediction:
    """Build the :class:`Prediction` of ``model`` for horizons P and M (M <= P)."""
    P, M = prediction_horizon, control_horizon
    ny, nu = model.shape
    A, B, C = realise(model)
    phi = np.empty((P * ny, A.shape[0]))
    cak = C
    for j in range(P):
        cak = cak @ A
        phi[j * ny : (j + 1) * ny] = cak
    s = model.step_response(P)  # s[m-1] = s_m, (P, outputs, inputs)
    gamma = s.reshape(P * ny, nu)
    su = np.zeros((P * ny, M * nu))
    for l in range(M):
        su[l * ny :, l * nu : (l + 1) * nu] = s[: P - l].reshape((P - l) * ny, nu)
    return Prediction(A=A, B=B, C=C, phi=phi, gamma=gamma, su=su)
