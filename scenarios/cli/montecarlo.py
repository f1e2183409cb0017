"""``mpm montecarlo``: detection and false-alarm rates over N noisy runs, checked against a golden file."""

from __future__ import annotations

from pathlib import Path

from ..errors import ScenarioError
from .argtypes import add_null_runs, add_report, positive_number, require_matplotlib, setting
from .output import Output, add_output_arguments
from .studies import add_study_arguments, cli_study, open_study_executor, report_errors, run_study_command

__all__ = ["COMMANDS", "add_parser", "run"]

COMMANDS = {"montecarlo"}


def add_parser(subparsers) -> None:
    mc = subparsers.add_parser("montecarlo", help="detection and false-alarm rates over N noisy runs")
    add_study_arguments(mc, "mpm-montecarlo")
    add_null_runs(mc)
    mc.add_argument(
        "--truth",
        type=setting,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="smallest injected change a run must report: gain=, time_constant=, delay="
        " (default: the scenario's [diagnosis] tolerance)",
    )
    mc.add_argument("--check", metavar="GOLDEN.json", help="exit 1 if a rate fell below the golden file's")
    mc.add_argument("--save-golden", metavar="PATH", help="write a golden file of minimum rates")
    mc.add_argument(
        "--z", type=positive_number, default=2.0, help="margin of --save-golden in binomial s.d. (2)"
    )
    add_output_arguments(mc, "the summary (summary.json's document)")
    add_report(mc)


def run(args) -> int:
    return run_study_command(_montecarlo, args)


def _check_golden_method(args, golden) -> None:
    """ScenarioError (before any run) when a study would run another estimator than the golden file's:
    its rates would be checked against bounds that say nothing about it."""
    from ..montecarlo.study import load_variant
    from ..packaged import resolve_scenario

    for path in args.scenarios:
        scn = load_variant(str(Path(resolve_scenario(path)).resolve())).with_overrides(method=args.method)
        if scn.method != golden["method"]:
            raise ScenarioError(
                f"--check {args.check}: the golden file holds rates of method '{golden['method']}' and"
                f" {scn.name} runs '{scn.method}'; pass --method {golden['method']} or a golden file of"
                f" '{scn.method}'"
            )


def _montecarlo(args) -> int:
    from ..montecarlo.golden import check_golden, golden_doc, read_golden, save_golden
    from ..montecarlo.rates import RATES_CSV_KEYS, rates_csv_rows, render_rates, study_rates
    from ..montecarlo.truth import expected_verdicts
    from ..report.files import check_output_dir, check_output_file, write_json
    from ..report.tables import csv_table, json_text
    from ..tolerance import ParameterChange

    require_matplotlib(args)
    out = Output(args)
    csv_rows: list[dict] = []
    ParameterChange.from_dict(dict(args.truth), where="--truth")  # a bad flag fails before any run
    golden = read_golden(args.check) if args.check else None
    if golden is not None:
        _check_golden_method(args, golden)
    check_output_dir(args.out, "--out")
    if args.save_golden:
        check_output_file(args.save_golden, "--save-golden")
    rates, summary, texts = {}, {}, {}
    method = ""
    with open_study_executor(args) as ex:
        for path in args.scenarios:
            st = cli_study(args, ex, path)
            method = st.method
            truth = st.scenario.tolerance.replace(dict(args.truth), where="--truth")
            r = study_rates(st.records, expected_verdicts(st.scenario, truth))
            rates[st.scenario.name] = r
            timing = [x.total_seconds() for x in st.records if x.error is None]
            summary[st.scenario.name] = {
                "scenario": st.scenario.name,
                "method": st.method,
                "root_seed": st.root_seed,
                "truth": truth.as_dict(),
                "records": str(st.path),
                "computed": st.computed,
                "elapsed": st.elapsed,
                "mean_run_seconds": sum(timing) / len(timing) if timing else None,
                "rates": r,
            }
            if out.format in ("text", "long", "markdown"):
                out.table("\n" + render_rates(st.scenario.name, r, st.method, out.format))
            texts[st.scenario.name] = render_rates(st.scenario.name, r, st.method, "text")
            csv_rows += rates_csv_rows(st.scenario.name, r, st.method)
            out.say(f"({st.computed} runs computed in {st.elapsed:.1f} s; records {st.path})")
            report_errors(st, out.say)
    doc = {"studies": summary}
    write_json(Path(args.out) / "summary.json", doc)
    if out.format == "csv":
        out.table(csv_table(csv_rows, RATES_CSV_KEYS))
    elif out.format == "json":
        out.table(json_text(doc))
    out.json(doc)
    if args.report:
        from ..report.build import montecarlo_report
        from ..report.document import write_report

        settings = {"runs": args.runs, "truth": dict(args.truth), "out": args.out}  # over each tolerance
        out.say(f"wrote {write_report(args.report, montecarlo_report(summary, texts, settings))}")
    if args.save_golden:
        save_golden(args.save_golden, golden_doc(rates, method=method, z=args.z))
        out.say(f"wrote golden file {args.save_golden}")
    rc = 0
    if golden is not None:
        bad = check_golden(golden, rates)
        if bad:
            out.say(f"REGRESSION against {args.check}:")
            for line in bad:
                out.say(f"  {line}")
            rc = 1
        else:
            out.say(f"no regression against {args.check}")
    out.release()  # every file is written: now the tables
    return rc
