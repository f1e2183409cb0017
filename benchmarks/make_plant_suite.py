"""Write the plant suite, scenarios/suite/: generated plants, each with a nominal and a mismatch variant.

    python benchmarks/make_plant_suite.py        # rewrites scenarios/suite/*.toml

Each plant is a ``[plant]`` table (generator and seed: the matrices are not copied into the file).  The
mismatch variant extends the nominal file and changes a few channels, spread over strong and weak
ones: gain +30 % / -30 %, time constant +60 %, delay +1 sample.  Which channels is drawn from the plant's
seed, so re-running the script writes the same files.

A plant with more inputs than outputs gets an ``[excitation]`` table (see :func:`dither_table`): its
setpoints alone move the inputs in only as many independent directions as there are outputs, too few
to identify every channel in closed loop.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from mpm_testbed import sim

SUITE = Path(__file__).resolve().parent.parent / "scenarios" / "suite"

# name, outputs, inputs, plant seed, generator options
PLANTS = [
    ("s01_2x2_easy", 2, 2, 101, {"condition": [1.0, 3.0], "weak_share": 0.0, "absent_share": 0.0}),
    ("s02_2x2_weak", 2, 2, 102, {"weak_share": 0.25, "absent_share": 0.0}),
    ("s03_2x2_ill", 2, 2, 103, {"condition": [20.0, 60.0], "weak_share": 0.0, "absent_share": 0.0}),
    ("s04_3x2", 3, 2, 104, {}),
    ("s05_3x3", 3, 3, 105, {}),
    ("s06_3x3_long_delays", 3, 3, 106, {"delay": [4, 15], "absent_share": 0.2}),
    ("s07_3x5", 3, 5, 107, {}),
    ("s08_5x3", 5, 3, 108, {}),
    ("s09_4x4", 4, 4, 109, {}),
    ("s10_4x4_slow_weak", 4, 4, 110, {"time_constant": [15.0, 40.0], "weak_share": 0.3}),
    ("s11_4x4_fast", 4, 4, 111, {"time_constant": [2.0, 8.0], "delay": [0, 3]}),
    ("s12_5x5", 5, 5, 112, {}),
    ("s13_6x6", 6, 6, 113, {}),
    ("s14_8x8", 8, 8, 114, {}),
]

# Industrial sizes, in scenarios/suite/large.toml (benchmarks/plant_suite.py --suite ...): the same
# generator and defaults, so the verdicts' rules are checked where an estimate costs seconds
LARGE_PLANTS = [
    ("s15_10x10", 10, 10, 115, {}),
    ("s16_15x15", 15, 15, 116, {}),
]

# the changes of a mismatch variant, in the order they are assigned: (kind of channel, parameter, change)
CHANGES = [
    ("strong", "gain", 0.3),
    ("weak", "gain", -0.3),
    ("strong", "time_constant", 0.6),
    ("strong", "delay_samples", 1),
    ("weak", "delay_samples", 1),
    ("strong", "gain", -0.3),
]


def _toml_value(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v) if isinstance(v, float) else str(v)


# The dither's level against the steady input RMS the setpoints ask for (GeneratedPlant.input_scale):
# a third adds about 11 % to the input variance, so the loop still mostly follows its setpoints and the
# inputs stay well inside the default MPC bounds, while every input gets a component of its own.
DITHER_SHARE = 1 / 3


def dither_table(plant: sim.GeneratedPlant) -> dict[str, float | int | str] | None:
    """The ``[excitation]`` table of a plant with more inputs than outputs, else ``None``.

    Rule: a PRBS on every input, amplitude ``DITHER_SHARE * input_scale``, clock the fastest present
    channel's time constant in whole samples (at least 1): a PRBS's spectrum is flat to within 3 dB
    up to about 2.8 / clock, so the dither covers the band of every channel up to a few times the
    fastest corner frequency, and its low-frequency power (what the gains are read from) grows with
    the clock.
    """
    ny, nu = plant.model.shape
    if nu <= ny:
        return None
    present = ~plant.absent
    fastest = float(plant.model.time_constant[present].min()) / plant.model.sample_time
    amplitude = round(DITHER_SHARE * plant.input_scale, 6)
    return {"kind": "prbs", "amplitude": amplitude, "clock": max(1, round(fastest))}


def nominal_text(name: str, ny: int, nu: int, seed: int, opts: dict, dither: dict | None = None) -> str:
    lines = [
        f"# Generated plant {ny}x{nu} of the plant suite (benchmarks/make_plant_suite.py): nominal variant.",
        f'name = "{name}"',
        f'description = "generated {ny}x{nu} plant, seed {seed}, no mismatch"',
        "seed = 1",
        "samples = 3000",
        "",
        "[plant]",
        'generator = "random"',
        f"seed = {seed}",
        f"outputs = {ny}",
        f"inputs = {nu}",
    ]
    lines += [f"{k} = {_toml_value(v)}" for k, v in opts.items()]
    if dither is not None:
        lines += [
            "",
            f"# {nu} inputs, {ny} outputs: a dither moves every input independently (make_plant_suite.py",
            f"# dither_table: PRBS of input_scale * {DITHER_SHARE:.3g}, clock = the fastest time constant)",
            "[excitation]",
            f'kind = "{dither["kind"]}"',
            f"amplitude = {_toml_value(dither['amplitude'])}",
            f"clock = {dither['clock']}",
        ]
    return "\n".join(lines) + "\n"


def mismatch_table(plant: sim.GeneratedPlant, seed: int) -> dict[str, dict[str, float | int]]:
    """Channel -> {parameter: change}; at most one change per channel, one present channel left alone."""
    rng = np.random.default_rng(seed)
    strong = [tuple(c) for c in rng.permutation(np.argwhere(~plant.weak & ~plant.absent))]
    weak = [tuple(c) for c in rng.permutation(np.argwhere(plant.weak))]
    budget = len(strong) + len(weak) - 1
    out: dict[str, dict[str, float | int]] = {}
    for kind, param, change in CHANGES:
        pool = strong if kind == "strong" else weak
        if not pool or len(out) >= budget:
            continue
        i, j = pool.pop(0)
        out[sim.channel_name(int(i), int(j))] = {param: change}
    return out


def mismatch_text(name: str, table: dict) -> str:
    lines = [
        "# Mismatch variant of the plant suite (benchmarks/make_plant_suite.py).",
        f'extends = "{name}.toml"',
        f'name = "{name}_mismatch"',
        'description = "gain +-30 %, time constant +60 %, delay +1 sample on strong and weak channels"',
        "",
        "[mismatch]",
    ]
    for ch, change in table.items():
        ((param, v),) = change.items()
        lines.append(f"{ch} = {{ {param} = {_toml_value(v)} }}")
    return "\n".join(lines) + "\n"


def main() -> int:
    SUITE.mkdir(exist_ok=True)
    write_suite("suite.toml", "The plant suite", PLANTS)
    write_suite("large.toml", "The plant suite at industrial size", LARGE_PLANTS)
    return 0


def write_suite(index_name: str, title: str, plants: list) -> None:
    """Each plant's nominal and mismatch scenario, and the index ``index_name`` listing them."""
    index = [
        f"# {title}: every plant's nominal and mismatch scenario (benchmarks/plant_suite.py).",
        "",
    ]
    for name, ny, nu, seed, opts in plants:
        plant = sim.random_plant(
            ny, nu, seed, **{k: tuple(v) if isinstance(v, list) else v for k, v in opts.items()}
        )
        (SUITE / f"{name}.toml").write_text(nominal_text(name, ny, nu, seed, opts, dither_table(plant)))
        (SUITE / f"{name}_mismatch.toml").write_text(mismatch_text(name, mismatch_table(plant, seed)))
        index += [
            "[[plant]]",
            f'name = "{name}"',
            f'nominal = "{name}.toml"',
            f'mismatch = "{name}_mismatch.toml"',
            "",
        ]
        print(
            f"{name}: {ny}x{nu}, condition {plant.condition:.1f}, weak {int(plant.weak.sum())},"
            f" absent {int(plant.absent.sum())}, lags {plant.lags}, horizon {plant.prediction_horizon}"
        )
    (SUITE / index_name).write_text("\n".join(index))


if __name__ == "__main__":
    sys.exit(main())
