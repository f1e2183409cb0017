"""``mpm thresholds``: calibrate on nominal runs, then power and ROC curves.

The work is :mod:`mpm_testbed.scenarios.montecarlo.thresholds`; this module runs its studies
where the arguments say, prints the calibration and the curves and writes them to ``--out``.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

from .argtypes import fraction, setting, sizes, whole_sizes
from .studies import add_study_arguments, cli_study, open_study_executor, report_errors, run_study_command

__all__ = ["COMMANDS", "add_parser", "run"]

COMMANDS = {"thresholds"}


def add_parser(subparsers) -> None:
    th = subparsers.add_parser(
        "thresholds", help="calibrate thresholds on nominal runs; power and ROC curves"
    )
    add_study_arguments(th, "mpm-thresholds")
    th.add_argument("--false-alarm", type=fraction, default=0.01, help="wanted false-alarm rate (0.01)")
    th.add_argument(
        "--tolerance",
        type=setting,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="tolerance for the calibration and power curves, e.g. gain=0.02 (default: the scenario's)",
    )
    th.add_argument("--gain-sizes", type=sizes, default=(0.02, 0.05, 0.1, 0.2, 0.5), help="relative")
    th.add_argument("--tc-sizes", type=sizes, default=(0.05, 0.1, 0.2, 0.5), help="relative")
    th.add_argument("--delay-sizes", type=whole_sizes, default=(1, 2), help="whole samples")
    th.add_argument("--power", type=fraction, default=0.95, help="power of the smallest change (0.95)")
    th.add_argument(
        "--roc-tolerances",
        type=sizes,
        default=(0.5, 1.0, 2.0),
        help="tolerance multiples, one ROC curve each, on a noise-floor study (0.5,1,2)",
    )


def run(args) -> int:
    return run_study_command(_thresholds, args)


def _reported_study(args, ex, report, path, *, mismatch, tag):
    st = cli_study(args, ex, path, mismatch=mismatch, tag=tag)
    report_errors(st, report.append)
    return st


def _thresholds(args) -> int:
    from ..montecarlo.thresholds import calibrate_nominal, sweep_changes
    from ..report.files import check_output_dir, write_json
    from ..report.mc_plots import plot_power, plot_roc
    from ..report.plots import have_matplotlib

    out = Path(args.out)
    check_output_dir(out, "--out")
    report: list[str] = []  # printed once every file is written
    say = report.append
    with open_study_executor(args) as ex:
        study = partial(_reported_study, args, ex, report)
        nominal = calibrate_nominal(
            args.scenarios, study, false_alarm=args.false_alarm, tolerance=dict(args.tolerance)
        )
        if nominal.floor is not None:
            return _floor_thresholds(args, nominal, study, out, report)
        cal, origin, spec = nominal.calibration, nominal.origin, nominal.spec
        assert cal is not None  # a study without a noise floor has its levels-I calibration
        say("")
        say(f"Calibrated on {origin}:")
        say(cal.to_toml(origin))
        if cal.unreachable:
            say(f"cannot reach {args.false_alarm:g} by a threshold: {', '.join(cal.unreachable)}")
        say(
            "delay false-alarm rate (no threshold): "
            + ", ".join(f"{c} {r:.1%}" for c, r in cal.delay_false_alarm.items())
        )
        sizes = {"gain": args.gain_sizes, "time_constant": args.tc_sizes, "delay": args.delay_sizes}
        sweep = sweep_changes(nominal, args.scenarios[0], study, sizes=sizes, power=args.power)
    power, limits, roc, b = sweep.power, sweep.limits, sweep.roc, sweep.bands
    say("")
    say(f"Power with the calibrated thresholds (tolerance {spec.gain:g} gain, {spec.time_constant:g} τ):")
    report += _power_lines(power, args.power)
    say("")
    say(
        f"Detection limits: noise-floor bands at {args.false_alarm:g} false alarm, no maintenance tolerance"
        f" (thresholds 0; {cal.runs} nominal runs)"
    )
    for c, rates in limits["nominal_flag_rate"].items():
        i, j = nominal.scenario.model.channel_index(c)
        say(
            f"  {c}: gain change outside [{b['alpha_lo'][i, j]:+.4f}, {b['alpha_hi'][i, j]:+.4f}],"
            f" time-constant statistic outside [{b['beta_lo'][i, j]:+.4f}, {b['beta_hi'][i, j]:+.4f}];"
            f" nominal flags: mismatch {rates['mismatch']:.1%}, gain {rates['gain']:.1%},"
            f" time constant {rates['time_constant']:.1%}"
        )
    report += _power_lines(
        {k: v for k, v in limits.items() if k not in ("nominal_flag_rate", "bands")}, args.power
    )
    doc = {"calibration": cal.as_dict(), "tolerance": spec.as_dict(), "toml": cal.to_toml(origin)}
    write_json(out / "thresholds.json", doc)
    write_json(out / "power.json", power)
    write_json(out / "roc.json", roc)
    write_json(out / "limits.json", limits)
    written = ["thresholds.json", "power.json", "roc.json", "limits.json"]
    if have_matplotlib():
        plot_power(power, out / "power.png")
        plot_roc(roc, out / "roc.png")
        written += ["power.png", "roc.png"]
    say(f"wrote {', '.join(written)} to {out}/")
    print("\n".join(report))
    return 0


def _floor_thresholds(args, nominal, study, out: Path, report: list[str]) -> int:
    """``mpm thresholds`` on a study with a measured noise floor: critical values and the level's ROC."""
    from ..montecarlo.thresholds import sweep_changes
    from ..report.files import atomic_write, write_json
    from ..report.mc_plots import plot_floor_roc, plot_power
    from ..report.plots import have_matplotlib

    say = report.append
    floor, origin, spec = nominal.floor, nominal.origin, nominal.spec
    say("")
    say(f"Critical values q against the noise floor, calibrated on {origin}:")
    report += ["  " + ln for ln in floor.lines()]
    sizes = {"gain": args.gain_sizes, "time_constant": args.tc_sizes, "delay": args.delay_sizes}
    sweep = sweep_changes(
        nominal, args.scenarios[0], study, sizes=sizes, power=args.power, roc_scales=args.roc_tolerances
    )
    say("")
    what = "the calibrated critical values" if floor.critical_values else "the family-wise levels"
    say(f"Power against the floor with {what} (tolerance {spec.gain:g} gain, {spec.time_constant:g} τ):")
    report += _power_lines(sweep.power, args.power)
    say("")
    report += _roc_lines(sweep.roc)
    doc = {"floor_calibration": floor.as_dict(), "tolerance": spec.as_dict(), "toml": floor.to_toml(origin)}
    write_json(out / "thresholds.json", doc)
    atomic_write(out / "critical_values.toml", floor.to_toml(origin))
    write_json(out / "power.json", sweep.power)
    write_json(out / "roc.json", sweep.roc)
    written = ["thresholds.json", "critical_values.toml", "power.json", "roc.json"]
    if have_matplotlib():
        plot_power(sweep.power, out / "power.png")
        plot_floor_roc(sweep.roc, out / "roc.png")
        written += ["power.png", "roc.png"]
    say(f"wrote {', '.join(written)} to {out}/ (critical_values.toml: a [diagnosis.thresholds] table)")
    print("\n".join(report))
    return 0


def _roc_lines(roc) -> list[str]:
    """The ROC curves as text: per tolerance scale, the per-run false-alarm and detection rates."""
    what = ", ".join(f"{p} +{v:g}" for p, v in roc["positives"].items())
    lines = [
        f"ROC of the level q (per-run false-alarm setting swept; {roc['nominal_runs']} nominal runs;"
        f" detection: right verdict on every channel of {what}):"
    ]
    d = roc["default"]
    if "false_alarm" in d:
        lines.append(
            f"  defaults (setting {d['setting']:g}, tolerance 1x): false alarm {d['false_alarm']:.1%}"
            f" per run, detection {d['detection']:.1%}"
        )
    if "calibrated" in roc:
        c = roc["calibrated"]
        lines.append(
            f"  calibrated critical values: false alarm {c['false_alarm']:.1%},"
            f" detection {c['detection']:.1%}"
        )
    last = len(roc["settings"]) - 1
    idx = sorted({*range(0, last, 3), last, d["index"]})
    lines.append(f"  {'setting':<14}" + " ".join(f"{roc['settings'][k]:>8.2g}" for k in idx))
    lines.append(f"  {'q (ν = B-1)':<14}" + " ".join(f"{roc['level'][k]:>8.2f}" for k in idx))
    for scale, c in roc["curves"].items():
        lines.append(f"  {scale + 'x tol: FA':<14}" + " ".join(f"{c['false_alarm'][k]:>8.1%}" for k in idx))
        lines.append(f"  {'   detection':<14}" + " ".join(f"{c['detection'][k]:>8.1%}" for k in idx))
    return lines


def _power_lines(power, want: float) -> list[str]:
    lines = []
    for param, p in power.items():
        unit = "samples" if param == "delay" else "relative"
        lines.append(f"  {param} ({p['verdict']}; sizes {', '.join(f'{s:g}' for s in p['sizes'])} {unit}):")
        for c, ys in p["power"].items():
            sm = p["smallest"][c]
            tail = f"smallest with >= {want:.0%}: {sm:g}" if sm is not None else f"never {want:.0%}"
            lines.append(f"    {c}: {'  '.join(f'{y:6.1%}' for y in ys)}   {tail}")
    return lines
