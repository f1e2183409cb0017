"""Named factories for canonical plants and hypothesis strategies for random FOPTD models.

Other test modules import from here (as qpsolvers' ``tests/problems.py``)::

    from plants import wood_berry, siso, foptd_channels, foptd_models, PI
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from mpm_testbed.sim import FOPTDModel
from mpm_testbed.sim import wood_berry as _wood_berry
from mpm_testbed.sim import wood_berry_disturbance as _wood_berry_disturbance

__all__ = [
    "wood_berry",
    "wood_berry_disturbance",
    "siso",
    "two_by_two",
    "three_by_three",
    "sample_times",
    "foptd_channels",
    "foptd_models",
    "PI",
]


class PI:
    """Decoupled velocity-form PI: ``u_k = u_{k-1} + Kc (e_k - e_{k-1}) + Kc/Ti e_k`` (closes a loop
    so that u depends on past noise, without the MPC)."""

    def __init__(self, kc=(0.4, 0.3), ti=(4.0, 3.0)):
        self.kc = np.asarray(kc, float)
        self.ki = self.kc / np.asarray(ti, float)
        self.e = np.zeros(self.kc.size)
        self.u = np.zeros(self.kc.size)

    def step(self, y, r):
        e = r - y
        self.u = self.u + self.kc * (e - self.e) + self.ki * e
        self.e = e
        return self.u.copy()


def wood_berry() -> FOPTDModel:
    """The paper's Eq. (20) process block (2 x 2, Ts = 1 min)."""
    return _wood_berry()


def wood_berry_disturbance() -> FOPTDModel:
    """The paper's Eq. (20) feed-flow disturbance block (2 x 1, Ts = 1 min)."""
    return _wood_berry_disturbance()


def siso(K: float = 1.0, T: float = 5.0, theta: float = 0.0, Ts: float = 1.0) -> FOPTDModel:
    """A single channel ``K e^{-θ s} / (T s + 1)``; ``theta`` in time units."""
    return FOPTDModel([[K]], [[T]], [[theta]], sample_time=Ts)


def two_by_two(with_zero: bool = True) -> FOPTDModel:
    """A small 2 x 2 plant with distinct delays; ``with_zero`` makes p21 an absent channel."""
    return FOPTDModel(
        gain=[[1.5, -0.8], [0.0 if with_zero else 0.6, 2.0]],
        time_constant=[[4.0, 7.0], [3.0, 2.5]],
        delay=[[0.0, 2.0], [1.0, 4.0]],
        sample_time=1.0,
    )


def three_by_three(d11: float = 1.0) -> FOPTDModel:
    """A 3 x 3 plant with two absent channels (p13, p31) and distinct delays (p11's is ``d11``)."""
    return FOPTDModel(
        [[1.0, 0.3, 0.0], [0.2, 0.8, 0.25], [0.0, 0.3, 1.2]],
        [[5.0, 7.0, 1.0], [6.0, 4.0, 8.0], [1.0, 5.0, 6.0]],
        [[d11, 2.0, 0.0], [3.0, 1.0, 2.0], [0.0, 2.0, 1.0]],
    )


# Sample times whose multiples are exact or within the model's 1e-9 whole-sample tolerance.
sample_times = st.sampled_from([0.5, 1.0, 2.0, 0.1])


def _gains(allow_zero: bool):
    nonzero = st.floats(0.05, 20.0).flatmap(lambda g: st.sampled_from([g, -g]))
    return st.one_of(st.just(0.0), nonzero) if allow_zero else nonzero


@st.composite
def foptd_channels(draw, max_delay: int = 8, Ts=None) -> FOPTDModel:
    """A random SISO FOPTD model with a nonzero gain; the delay is a whole number of samples."""
    ts = draw(sample_times) if Ts is None else Ts
    k = draw(_gains(allow_zero=False))
    t = draw(st.floats(0.3, 40.0))
    d = draw(st.integers(0, max_delay))
    return FOPTDModel([[k]], [[t]], [[d * ts]], sample_time=ts)


@st.composite
def foptd_models(
    draw, max_outputs: int = 3, max_inputs: int = 3, max_delay: int = 8, allow_zero: bool = True
) -> FOPTDModel:
    """A random MIMO FOPTD model (some gains exactly 0 when ``allow_zero``; at least one nonzero)."""
    ny = draw(st.integers(1, max_outputs))
    nu = draw(st.integers(1, max_inputs))
    ts = draw(sample_times)
    n = ny * nu
    gains = draw(st.lists(_gains(allow_zero), min_size=n, max_size=n))
    if all(g == 0 for g in gains):
        gains[draw(st.integers(0, n - 1))] = draw(_gains(allow_zero=False))
    taus = draw(st.lists(st.floats(0.3, 40.0), min_size=n, max_size=n))
    dels = draw(st.lists(st.integers(0, max_delay), min_size=n, max_size=n))

    def mat(v):
        return [v[r * nu : (r + 1) * nu] for r in range(ny)]

    return FOPTDModel(mat(gains), mat(taus), mat([d * ts for d in dels]), sample_time=ts)
