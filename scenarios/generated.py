"""A scenario's ``[plant]`` table: a generated plant named by generator and seed instead of matrices.

::

    [plant]
    generator = "random"     # sim.random_plant
    seed = 7                 # the plant's own seed (not the run's)
    outputs = 3
    inputs = 5
    # optional, as sim.random_plant: snr, weak_snr, weak_share, absent_share, time_constant,
    # delay, condition, noise_std, input_scale, sample_time

The table expands into the ``[model]``, ``[disturbance]``, ``[noise]``,
``[setpoints]``, ``[mpc]`` (prediction horizon) and ``[identification]``
(lags) tables the generator designs; any of those tables given in the file
overrides the generated keys one by one, except ``[model]``, which a
generated plant replaces entirely.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from mpm_testbed import sim

from .errors import ScenarioError
from .toml_io import check_keys, show

__all__ = ["GENERATORS", "expand_plant", "generated_plant", "plant_tables"]

GENERATORS = ("random",)
_OPTIONS = {
    "snr",
    "weak_snr",
    "weak_share",
    "absent_share",
    "time_constant",
    "delay",
    "condition",
    "noise_std",
    "input_scale",
    "sample_time",
}
_REQUIRED = ("generator", "seed", "outputs", "inputs")


def generated_plant(where: str, table: Any) -> sim.GeneratedPlant:
    """The plant a ``[plant]`` table names; a one-line :class:`ScenarioError` naming the key if not."""
    t = check_keys(where, table, set(_REQUIRED) | _OPTIONS)
    for key in _REQUIRED:
        if key not in t:
            raise ScenarioError(f"{where}: missing required key {show(key)}")
    if t["generator"] not in GENERATORS:
        raise ScenarioError(
            f"{where}: generator = {show(t['generator'])}; use one of {', '.join(GENERATORS)}"
        )
    seed = t["seed"]
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"{where}: seed = {show(seed)}; give a whole number >= 0")
    opts = {k: (tuple(v) if isinstance(v, list) else v) for k, v in t.items() if k in _OPTIONS}
    try:
        return _generate(seed, t["outputs"], t["inputs"], tuple(sorted(opts.items())))
    except sim.SimError as exc:
        raise ScenarioError(f"{where} {exc}") from None
    except TypeError:  # unhashable option values: lists of lists and the like
        raise ScenarioError(f"{where}: options must be numbers or [low, high] pairs") from None


@lru_cache(maxsize=64)
def _generate(seed: int, outputs, inputs, options: tuple) -> sim.GeneratedPlant:
    return sim.random_plant(outputs, inputs, seed, **dict(options))


def _model_table(m: sim.FOPTDModel, *, with_names: bool = True) -> dict[str, Any]:
    t: dict[str, Any] = {
        "gain": m.gain.tolist(),
        "time_constant": m.time_constant.tolist(),
        "delay": m.delay.tolist(),
    }
    if with_names:
        t.update(sample_time=m.sample_time, inputs=list(m.input_names), outputs=list(m.output_names))
    else:
        t["inputs"] = list(m.input_names)
    return t


def plant_tables(where: str, table: Any) -> dict[str, Any]:
    """The scenario tables a ``[plant]`` table expands into (see the module docstring)."""
    p = generated_plant(where, table)
    return {
        "model": _model_table(p.model),
        "disturbance": {
            **_model_table(p.disturbance, with_names=False),
            "signal": {"kind": "random_steps", "amplitude": p.disturbance_amplitude, "dwell": [50, 200]},
        },
        "noise": {"std": p.noise_std},
        "setpoints": {"kind": "random_steps", "amplitude": p.setpoint_amplitude.tolist(), "dwell": [30, 90]},
        "mpc": {"prediction_horizon": p.prediction_horizon},
        "identification": {"lags": p.lags},
    }


def expand_plant(where: str, doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` with its ``[plant]`` table replaced by the tables it expands into (the file's own
    ``[disturbance]``, ``[noise]``, ... keys win); ``[plant]`` and ``[model]`` together are an error."""
    from .toml_io import deep_merge

    if "model" in doc:
        raise ScenarioError(f"{where}: give [plant] (a generated plant) or [model] (matrices), not both")
    rest = {k: v for k, v in doc.items() if k != "plant"}
    return deep_merge(plant_tables(f"{where}: [plant]", doc["plant"]), rest)
