"""``mpm init MODEL.toml``: write a commented model-file template to start ``mpm diagnose`` from."""

from __future__ import annotations

from pathlib import Path

from ..errors import ScenarioError

__all__ = ["COMMANDS", "TEMPLATE", "add_parser", "run"]

COMMANDS = {"init"}

TEMPLATE = """\
# Model file for `mpm diagnose --data RECORD.csv --model {name}`.
# Fill in your MPC's model and the column names of your historian export; every key below is
# explained in the README ("Model files for mpm diagnose").  The values here are the Wood-Berry
# column of the paper, so this file loads as it is.
name = "{stem}"
description = "the MPC's model of my unit"

[model]
sample_time = 1.0                            # in the unit of [data] time_unit (here minutes)
inputs = ["R", "S"]                          # manipulated variables (one name each)
outputs = ["yT", "yB"]                       # controlled variables
gain = [[12.8, -18.9], [6.6, -19.4]]         # (outputs x inputs)
time_constant = [[16.7, 21.0], [10.9, 14.4]] # same unit as sample_time
delay = [[1.0, 3.0], [7.0, 3.0]]             # whole multiples of sample_time

[columns]                                    # the column of each signal in the export
time = "time"                                # "" if the export has no time column
setpoints = ["r_yT", "r_yB"]                 # one per output
inputs = ["u_R", "u_S"]                      # controller outputs, one per input
outputs = ["y_yT", "y_yB"]                   # measurements, one per output
measured = []                                # measured disturbances, if any

[identification]
# method = "kernel"                          # default: foptd (FOPTD models up to 64 channels without
                                             # measured disturbances), else kernel; or subspace | varx
lags = 80                                    # Markov parameters per channel (a few settling times)

[diagnosis]
tolerance = {{ gain = 0.10, time_constant = 0.25, delay = 1 }}   # changes that matter to you

[data]
nan = "split"                                # gaps: split the record there, or "refuse"
min_setpoint_changes = 5                     # per setpoint, in the segment identified
# delimiter = ";"                            # for exports with a decimal comma
# decimal = ","
# missing = ["Frozen"]                       # more status words read as gaps ("Bad Input", ... always are)
# time_unit = "min"                          # needed when the time column holds ISO-8601 timestamps
# resample = "zoh"                           # irregular scans onto the sample-time grid (zero-order hold)
# max_gap = 5                                # ... refusing steps between records longer than 5 samples

# [limits]                                   # input bounds, for the saturation warning
# u_min = [-5.0, -5.0]
# u_max = [5.0, 5.0]
"""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("init", help="write a commented model-file template for mpm diagnose")
    p.add_argument("path", metavar="MODEL.toml", help="file to create")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")


def run(args) -> int:
    from ..report.files import atomic_write

    path = Path(args.path)
    if path.suffix != ".toml":
        raise ScenarioError(f"{path}: a model file ends in .toml")
    if path.exists() and not args.force:
        raise ScenarioError(f"{path}: exists; pick another name or pass --force")
    atomic_write(path, TEMPLATE.format(name=path.name, stem=path.stem))
    print(f"wrote {path}: fill in [model] and [columns], then mpm diagnose --data RECORD.csv --model {path}")
    return 0
