"""Named factories and hypothesis strategies for channel types other than FOPTD (see ``plants.py``)."""

from __future__ import annotations

from hypothesis import strategies as st

from mpm_testbed import sim

__all__ = ["one_of_each", "mixed_2x2", "channels", "mixed_models"]


def one_of_each() -> list[tuple[str, sim.Channel]]:
    """``(id, channel)`` for every parametric type, with delays of whole samples at Ts = 1."""
    return [
        ("foptd", sim.FOPTD(1.5, 4.0, 2.0)),
        ("soptd", sim.SOPTD(-2.0, 3.0, 7.0, 1.0)),
        ("soptd_equal", sim.SOPTD(0.7, 5.0, 5.0, 0.0)),
        ("underdamped", sim.Underdamped(1.2, 0.35, 0.25, 3.0)),
        ("lead_lag", sim.LeadLag(2.0, 6.0, 4.0, 0.0, 1.0)),
        ("inverse_response_one_lag", sim.LeadLag(2.0, -3.0, 5.0, 0.0, 2.0)),
        ("inverse_response", sim.LeadLag(1.0, -4.0, 3.0, 6.0, 1.0)),
        ("integrating", sim.Integrating(0.25, 3.0)),
        ("integrating_lag", sim.IntegratingLag(-0.4, 6.0, 2.0)),
    ]


def mixed_2x2() -> sim.ChannelModel:
    """A 2 x 2 with an integrating and an inverse-response channel (a level and a reboiler-like loop)."""
    return sim.ChannelModel(
        [
            [sim.Integrating(0.2, delay=2.0), sim.FOPTD(1.0, 5.0, 1.0)],
            [sim.LeadLag(0.8, -3.0, 4.0, 6.0, 1.0), sim.SOPTD(2.0, 3.0, 5.0, 1.0)],
        ],
        sample_time=1.0,
        input_names=("F", "Q"),
        output_names=("L", "T"),
    )


_gain = st.floats(0.1, 5.0).flatmap(lambda g: st.sampled_from([g, -g]))
_tau = st.floats(0.5, 20.0)


@st.composite
def channels(draw, max_delay: int = 5, stable: bool = False) -> sim.Channel:
    """A random channel of any parametric type (Ts = 1); ``stable`` leaves out integrating types."""
    d = float(draw(st.integers(0, max_delay)))
    kinds = ["foptd", "soptd", "underdamped", "lead_lag"] + ([] if stable else ["integrating", "int_lag"])
    kind = draw(st.sampled_from(kinds))
    k = draw(_gain)
    if kind == "foptd":
        return sim.FOPTD(k, draw(_tau), d)
    if kind == "soptd":
        return sim.SOPTD(k, draw(_tau), draw(_tau), d)
    if kind == "underdamped":
        return sim.Underdamped(k, draw(st.floats(0.05, 2.0)), draw(st.floats(0.1, 0.95)), d)
    if kind == "lead_lag":
        lead = draw(
            st.one_of(st.just(0.0), st.floats(0.05, 10.0).flatmap(lambda t: st.sampled_from([t, -t])))
        )
        return sim.LeadLag(k, lead, draw(_tau), draw(st.one_of(st.just(0.0), _tau)), d)
    if kind == "integrating":
        return sim.Integrating(k / 10, d)
    return sim.IntegratingLag(k / 10, draw(_tau), d)


@st.composite
def mixed_models(draw, max_size: int = 2, stable: bool = False) -> sim.ChannelModel:
    """A random MIMO :class:`sim.ChannelModel` of mixed types (Ts = 1)."""
    ny = draw(st.integers(1, max_size))
    nu = draw(st.integers(1, max_size))
    rows = [[draw(channels(stable=stable)) for _ in range(nu)] for _ in range(ny)]
    return sim.ChannelModel(rows, sample_time=1.0)
