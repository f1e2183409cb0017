"""``mpm thresholds``: calibrate on nominal runs, then power and ROC curves (see :mod:`mc_thresholds`).

Runs, all with the same root seed (so run k of every study sees the same
setpoints, disturbance and noise: common random numbers, which make the power
curves smooth in the change size):

* each SCENARIO's nominal variant (``[mismatch]`` emptied; variants that are
  the same file content are run once) - calibration;
* the first SCENARIO with every channel's gain, time constant or delay changed
  by each size - power curves; the sizes at the significance settings (10 %
  gain, 20 % time constant) are the positives of the ROC curves.
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["thresholds"]

_VARIANT = {"gain": "gain", "time_constant": "time_constant", "delay": "delay_samples"}


def _nominal_key(path: str) -> str:
    from .toml_io import read_toml

    doc = read_toml(path)
    return json.dumps(
        {k: v for k, v in doc.items() if k not in ("name", "description", "mismatch")}, sort_keys=True
    )


def _roc_size(by_size, tolerance: float) -> float:
    big = [s for s in by_size if s >= 2 * tolerance - 1e-12]
    return min(big) if big else max(by_size)


def thresholds(args, executor, study, report_errors) -> int:
    from .mc_plots import plot_power, plot_roc
    from .mc_thresholds import (
        calibrate,
        calibrate_bands,
        flag_rates,
        power_table,
        roc_curves,
        scenario_thresholds,
        scenario_tolerance,
    )
    from .plots import have_matplotlib
    from .report import write_json
    from .tolerance import ToleranceSpec

    out = Path(args.out)
    seen: set[str] = set()
    nominal_records = []
    with executor(args) as ex:
        first = None
        for path in args.scenarios:
            key = _nominal_key(path)
            if key in seen:
                continue
            seen.add(key)
            st = study(args, ex, path, mismatch={}, tag="-nominal")
            report_errors(st)
            first = first or st
            nominal_records += st.records
        scn = first.scenario
        # calibrated under the tolerances the power curves use: a smaller tolerance lets more
        # nominal runs past it, and the thresholds must then be higher for the same rate
        spec = ToleranceSpec.from_dict({**scn.tolerance, **dict(args.tolerance)})
        tol = scenario_tolerance(scn, spec)
        cal = calibrate(nominal_records, scn, false_alarm=args.false_alarm, tolerance=tol)
        origin = f"{cal.runs} nominal runs, {scn.method}, {args.false_alarm:g} false alarm per channel"
        print()
        print(f"Calibrated on {origin}:")
        print(cal.to_toml(origin))
        if cal.unreachable:
            print(f"cannot reach {args.false_alarm:g} by a threshold: {', '.join(cal.unreachable)}")
        print(
            "delay false-alarm rate (no threshold): "
            + ", ".join(f"{c} {r:.1%}" for c, r in cal.delay_false_alarm.items())
        )

        thr = scenario_thresholds(scn, **cal.thresholds)
        sizes = {"gain": args.gain_sizes, "time_constant": args.tc_sizes, "delay": args.delay_sizes}
        variants: dict[str, dict[float, list]] = {}
        for param, grid in sizes.items():
            variants[param] = {}
            for size in grid:
                value = int(size) if param == "delay" else float(size)
                st = study(
                    args, ex, args.scenarios[0], mismatch={_VARIANT[param]: value}, tag=f"-{param}{value:g}"
                )
                report_errors(st)
                variants[param][value] = st.records
    power = power_table(variants, scn, thresholds=thr, tolerance=tol, power=args.power)
    bands = calibrate_bands(nominal_records, scn, false_alarm=args.false_alarm)
    zero = scenario_thresholds(scn, eta=0.0, alpha=0.0, beta=0.0)
    limits = power_table(variants, scn, thresholds=zero, tolerance=bands, power=args.power)
    limits["nominal_flag_rate"] = flag_rates(nominal_records, scn, thresholds=zero, tolerance=bands)
    # ROC positives: the smallest swept change at least twice the tolerance (a change exactly at
    # the tolerance is a coin toss even without noise), else the largest swept
    g = _roc_size(variants["gain"], spec.gain)
    t = _roc_size(variants["time_constant"], spec.time_constant)
    pos = {
        "mismatch": variants["gain"][g],
        "gain": variants["gain"][g],
        "time_constant": variants["time_constant"][t],
    }
    roc = roc_curves(nominal_records, pos, scn, base=cal.thresholds, tolerance=tol)
    roc["positives"] = {"mismatch": {"gain": g}, "gain": {"gain": g}, "time_constant": {"time_constant": t}}
    print()
    print(f"Power with the calibrated thresholds (tolerance {spec.gain:g} gain, {spec.time_constant:g} τ):")
    _print_power(power, args.power)
    b = bands.broadcast(scn.model.shape)
    print()
    print(
        f"Detection limits: noise-floor bands at {args.false_alarm:g} false alarm, no maintenance tolerance"
        f" (thresholds 0; {cal.runs} nominal runs)"
    )
    for c, rates in limits["nominal_flag_rate"].items():
        i, j = int(c[1]) - 1, int(c[2]) - 1
        print(
            f"  {c}: gain change outside [{b['alpha_lo'][i, j]:+.4f}, {b['alpha_hi'][i, j]:+.4f}],"
            f" time-constant statistic outside [{b['beta_lo'][i, j]:+.4f}, {b['beta_hi'][i, j]:+.4f}];"
            f" nominal flags: mismatch {rates['mismatch']:.1%}, gain {rates['gain']:.1%},"
            f" time constant {rates['time_constant']:.1%}"
        )
    _print_power({k: v for k, v in limits.items() if k != "nominal_flag_rate"}, args.power)
    limits["bands"] = {k: v.tolist() for k, v in b.items()}
    doc = {"calibration": cal.as_dict(), "tolerance": spec.__dict__, "toml": cal.to_toml(origin)}
    write_json(out / "thresholds.json", doc)
    write_json(out / "power.json", power)
    write_json(out / "roc.json", roc)
    write_json(out / "limits.json", limits)
    written = ["thresholds.json", "power.json", "roc.json", "limits.json"]
    if have_matplotlib():
        plot_power(power, out / "power.png")
        plot_roc(roc, out / "roc.png")
        written += ["power.png", "roc.png"]
    print(f"wrote {', '.join(written)} to {out}/")
    return 0


def _print_power(power, want: float) -> None:
    for param, p in power.items():
        unit = "samples" if param == "delay" else "relative"
        print(f"  {param} ({p['verdict']}; sizes {', '.join(f'{s:g}' for s in p['sizes'])} {unit}):")
        for c, ys in p["power"].items():
            sm = p["smallest"][c]
            tail = f"smallest with >= {want:.0%}: {sm:g}" if sm is not None else f"never {want:.0%}"
            print(f"    {c}: {'  '.join(f'{y:6.1%}' for y in ys)}   {tail}")
