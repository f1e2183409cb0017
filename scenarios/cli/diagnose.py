"""``mpm diagnose``: mismatch diagnosis of recorded plant data, and by how much each parameter changed.

::

    mpm diagnose --data FILE --model MODEL.toml [--baseline FILE] [--method M] [--format F] [--json PATH|-]
                 [--plot DIR]

The work is :func:`mpm_testbed.scenarios.recorded.diagnose_recording`; this module parses the
arguments, prints its result as a table and writes the JSON and figures.
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import ScenarioError
from .argtypes import (
    add_fail_on_mismatch,
    add_report,
    add_save_markov,
    check_markov_path,
    mismatch_exit,
    require_matplotlib,
    save_markov,
)
from .output import Output, add_output_arguments
from .run import conclusions_line

__all__ = ["COMMANDS", "add_parser", "run"]

COMMANDS = {"diagnose"}


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "diagnose",
        help="diagnose recorded plant data (CSV) against the MPC's model",
        description="Identify Markov parameters from a recorded closed-loop CSV, diagnose every channel "
        "against the model and re-estimate gain, time constant and delay of the flagged channels.",
    )
    p.add_argument(
        "--data", required=True, metavar="FILE", help="recorded data: CSV with a header (or Parquet)"
    )
    p.add_argument(
        "--model", required=True, metavar="MODEL.toml", help="model file ([model], [columns], ...)"
    )
    p.add_argument("--baseline", metavar="FILE", help="an older, trusted record of the same plant")
    p.add_argument(
        "--method", help="identification method: subspace, varx, kernel, foptd or package.module:function"
    )
    add_output_arguments(p)
    p.add_argument("--plot", metavar="DIR", help="write figures into DIR")
    add_report(p)
    add_fail_on_mismatch(p)
    add_save_markov(p)
    p.add_argument(
        "--save-model",
        metavar="FILE.toml",
        help="write the FOPTD refit as a model file that --model accepts",
    )


def _warn(msg: str) -> None:
    print(f"mpm: warning: {msg}", file=sys.stderr)


def run(args) -> int:
    from ..packaged import resolve_scenario
    from ..recorded.diagnosis import diagnose_recording
    from ..recorded.model_file import load_model_file
    from ..recorded.recording import load_recording
    from ..report.tables import render

    require_matplotlib(args)
    out = Output(args)
    if args.plot:  # matplotlib is checked by require_matplotlib
        from ..report.files import check_output_dir

        check_output_dir(args.plot, "--plot")
    mf = load_model_file(resolve_scenario(args.model)).with_method(args.method)
    if args.save_markov:
        check_markov_path(args.save_markov)
    if args.save_model and not args.save_model.lower().endswith(".toml"):
        raise ScenarioError(f"--save-model {args.save_model}: a model file ends in .toml")
    rec = load_recording(args.data, mf)
    base = None if args.baseline is None else load_recording(args.baseline, mf)
    for r in (rec, base):
        for w in () if r is None else r.warnings:
            _warn(w)
    res = diagnose_recording(mf, rec, base)
    doc = res.to_json()
    for w in doc["estimate_warnings"]:
        _warn(w)
    # recorded data has no seed: the title names the rows used instead
    title = (
        f"{doc['scenario']}  (method {doc['method']}, rows {rec.rows[0]}-{rec.rows[1]}, lags {doc['lags']})"
    )
    out.table(render(doc, out.format, title=title))
    out.say(conclusions_line(doc["conclusions"]))
    for line in doc["summary"].values():
        out.say(line)
    out.json(doc)
    if args.save_markov:
        save_markov(res.estimate(), args.save_markov)
    if args.save_model:
        from ..recorded.refit_model import write_refit_model

        write_refit_model(args.save_model, mf, res.fit)
    if args.plot:
        from ..report.plots import plot_markov

        est = {f"identified ({mf.method})": res.h, "FOPTD refit": res.h_refit}
        if res.h_baseline is not None:
            est["baseline record"] = res.h_baseline
        plot_markov(
            res.h0,
            est,
            (mf.model.input_names, mf.model.output_names),
            Path(args.plot) / "markov.png",
            reference="control model",
        )
    if args.report:
        from ..report.build import recorded_report
        from ..report.document import write_report

        out.say(f"wrote {write_report(args.report, recorded_report(res, doc))}")
    out.release()  # files first: a closed or full standard output must not cost the results
    return mismatch_exit(args, doc)
