"""Closed-loop speed of the default MPC on Wood–Berry (Eq. 20).  Prints figures; asserts nothing.

Run: ``python benchmarks/closed_loop.py`` (``--help`` for options).  The loop
timed is the whole of :func:`sim.closed_loop` (plant, noise, recording) with
:meth:`mpc.MPC.step` inside it, under the project's standard excitation:
setpoint random steps of amplitude 1 held 30–90 samples, feed-flow steps of
0.1 held 50–200 samples through the Eq. (20) disturbance block, noise 0.032.

Two loops are timed: the fast path (the MPC's ``linear_law``: controller and
plant fused into one linear recursion, ``MPC.step`` only where a bound may
bind) and the plain loop (the same MPC behind a wrapper that hides the
protocol, so ``MPC.step`` runs on every sample), each also with a small PRBS dither on the
inputs (``sim.closed_loop(dither=, u_limits=)``).

Compared, in the same run, with
(a) the same loop solving every step with ``qpsolvers.solve_qp(..., solver="osqp")``
    (OSQP set up on every call, same tolerances, no shortcut), and
(b) python-control's ``control.optimal.create_mpc_iosystem`` on the same
    delay-augmented plant, prediction horizon and input bounds, timed over a
    few steps and extrapolated.  It is a state-feedback MPC on the inputs
    themselves (no move variables, so the rate bound cannot be expressed and
    is left out, and it optimises all P inputs rather than M moves); its cost
    is the same output weight on ``C (x - x_r)`` plus the move weight on
    ``u - u_r``, around the steady state ``(x_r, u_r)`` of a fixed setpoint.

Then one case per channel type (``--skip-types`` to leave them out): the
Wood–Berry gains and delays with each channel replaced by that type, the MPC's
model equal to the plant, same excitation and disturbance, fast path; the
target is within ``TARGET_TYPE_RATIO`` of the FOPTD loop.  The step-response
case is the DMC set-up: the MPC holds 120 step-response coefficients per
channel, the plant is the FOPTD column.  BLAS runs single-threaded (as the
``mpm`` command sets it) unless the variables are set: threaded BLAS on the
shared 2-core machine makes the larger products of the step-response case
several times slower.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from mpm_testbed import sim  # noqa: E402
from mpm_testbed.mpc import MPC, MPCSettings  # noqa: E402

TARGET_STEPS_PER_S = 30_000
TARGET_MS = 8.0  # one 3000-sample loop on the fast path (Monte Carlo: 1000 runs of 2 loops in 60 s)
TARGET_A, TARGET_B = 10.0, 1000.0
TARGET_TYPE_RATIO = 3.0  # other channel types: at most this many times the FOPTD loop


def excitation(n: int, seed: int):
    rng = np.random.default_rng(seed)
    r = sim.random_steps(n, [1.0, 1.0], (30, 90), rng)
    f = sim.random_steps(n, 0.1, (50, 200), rng, channels=1)
    return r, f, rng


class Plain:
    """The MPC without its fast-path protocol: ``closed_loop`` steps it on every sample."""

    def __init__(self, controller):
        self.step, self.stats = controller.step, controller.stats


# The dithered case: a PRBS of this amplitude and clock on both inputs, clipped to the MPC's bounds.
DITHER_AMPLITUDE, DITHER_CLOCK = 0.05, 3


def loop(
    settings: MPCSettings, n: int, seed: int, plain: bool = False, dither: bool = False
) -> sim.ClosedLoopResult:
    r, f, rng = excitation(n, seed)
    model = sim.wood_berry()
    mpc = MPC(model, settings)
    kw = {}
    if dither:  # its own stream: the setpoints, disturbance and noise stay those of the plain case
        e = sim.prbs(n, DITHER_AMPLITUDE, DITHER_CLOCK, np.random.default_rng(seed + 1), channels=2)
        kw = dict(dither=e, u_limits=(settings.u_min, settings.u_max))
    return sim.closed_loop(
        model,
        Plain(mpc) if plain else mpc,
        r,
        disturbance_model=sim.wood_berry_disturbance(),
        disturbance=f,
        noise_std=0.032,
        rng=rng,
        **kw,
    )


def type_models() -> dict[str, tuple[sim.Model, sim.Model]]:
    """``name -> (MPC model, plant)``: Wood–Berry's gains and delays in each channel type."""
    import control

    wb = sim.wood_berry()
    K, T, D = wb.gain, wb.time_constant, wb.delay
    names = {"input_names": wb.input_names, "output_names": wb.output_names}

    def grid(make):
        return sim.ChannelModel(
            [[make(K[i, j], T[i, j], D[i, j], i, j) for j in range(2)] for i in range(2)], **names
        )

    def level(k, t, d, i, j):  # p11 integrating (slope K/T), the rest FOPTD
        return sim.Integrating(k / t, d) if i == j == 0 else sim.FOPTD(k, t, d)

    def level_lag(k, t, d, i, j):
        return sim.IntegratingLag(k / t, t / 5, d) if i == j == 0 else sim.FOPTD(k, t, d)

    tf = control.tf(
        [[[k] for k in row] for row in K.tolist()], [[[t, 1.0] for t in row] for row in T.tolist()]
    )
    models = {
        "soptd": grid(lambda k, t, d, i, j: sim.SOPTD(k, t, t / 3, d)),
        "underdamped": grid(lambda k, t, d, i, j: sim.Underdamped(k, 1.5 / t, 0.6, d)),
        "inverse_response": grid(lambda k, t, d, i, j: sim.LeadLag(k, -t / 4, t, t / 3, d)),
        "integrating (p11)": grid(level),
        "integrating_lag (p11)": grid(level_lag),
        "control.tf (from_control)": sim.from_control(
            tf, sample_time=1.0, delay_samples=D.astype(int), **names
        ),
    }
    out = {k: (m, m) for k, m in models.items()}
    out["step_response (DMC, 120 coeffs)"] = (sim.from_markov(wb.markov(120), **names), wb)
    return out


def type_loop(model, plant, settings: MPCSettings, n: int, seed: int) -> sim.ClosedLoopResult:
    r, f, rng = excitation(n, seed)
    d = sim.wood_berry_disturbance()
    return sim.closed_loop(
        plant, MPC(model, settings), r, disturbance_model=d, disturbance=f, noise_std=0.032, rng=rng
    )


def python_control_per_step(settings: MPCSettings, steps: int) -> float:
    import control as ct
    import control.optimal as opt

    model = sim.wood_berry()
    A, B, C = sim.realise(model)
    plant = ct.ss(A, B, C, 0, dt=model.sample_time)
    r = np.array([1.0, -1.0])
    u_r = np.linalg.solve(model.gain, r)
    x_r = np.linalg.solve(np.eye(A.shape[0]) - A, B @ u_r)
    q = np.diag(settings.per_channel("output_weight", 2, "outputs"))
    w = np.diag(settings.per_channel("move_weight", 2, "inputs"))
    cost = opt.quadratic_cost(plant, C.T @ q @ C, w, x0=x_r, u0=u_r)
    bounds = [
        opt.input_range_constraint(
            plant, settings.per_channel("u_min", 2, "inputs"), settings.per_channel("u_max", 2, "inputs")
        )
    ]
    ctrl = opt.create_mpc_iosystem(plant, np.arange(settings.prediction_horizon), cost, bounds)
    x, xc = np.zeros(A.shape[0]), np.zeros(ctrl.nstates)
    t0 = time.perf_counter()
    for k in range(steps):
        xc = ctrl.dynamics(k, xc, x)  # one optimisation; the first column is u_k
        x = A @ x + B @ xc.reshape(2, -1)[:, 0]
    return (time.perf_counter() - t0) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=5, help="best of this many runs of the fast loop")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pc-steps", type=int, default=20, help="python-control steps to time (>= 20)")
    ap.add_argument("--skip-python-control", action="store_true")
    ap.add_argument("--skip-types", action="store_true", help="leave out the per-channel-type cases")
    args = ap.parse_args()
    n = args.samples
    s = MPCSettings()
    print(f"Wood–Berry closed loop, {n} samples, noise 0.032, load average {os.getloadavg()[0]:.2f}")
    print(
        f"  MPC defaults: P={s.prediction_horizon} M={s.control_horizon} output_weight={s.output_weight}"
        f" move_weight={s.move_weight} u in [{s.u_min}, {s.u_max}] |du| <= {s.du_max}"
        f" eps={s.eps_abs:g}/{s.eps_rel:g}"
    )
    runs = [loop(s, n, args.seed) for _ in range(args.repeats)]
    best = min(runs, key=lambda res: res.elapsed)
    plain_runs = [loop(s, n, args.seed, plain=True) for _ in range(args.repeats)]
    plain = min(plain_runs, key=lambda res: res.elapsed)
    info = best.controller_info
    per = best.elapsed / n
    print(
        f"ours  fast path (fused linear law + OSQP): best of {args.repeats}: {best.elapsed * 1e3:.1f} ms"
        f" = {1 / per:,.0f} closed-loop steps/s = {per * 1e6:.2f} µs/step"
    )
    print(
        f"      solver needed on {info['solver_calls']}/{n} steps ({info['solver_calls'] / n:.2%}),"
        f" fallbacks {info['fallbacks']}, {info['solve_time'] / max(info['solver_calls'], 1) * 1e6:.0f}"
        f" µs per OSQP solve; all runs (ms): {', '.join(f'{r.elapsed * 1e3:.1f}' for r in runs)}"
    )
    same = all(info[k] == plain.controller_info[k] for k in ("steps", "solver_calls", "shortcut_steps"))
    print(
        f"      plain loop (MPC.step every sample): best of {args.repeats}: {plain.elapsed * 1e3:.1f} ms"
        f" = {plain.elapsed / n * 1e6:.2f} µs/step; speed-up {plain.elapsed / best.elapsed:.1f}x;"
        f" max |u - u_plain| = {np.abs(plain.u - best.u).max():.1e},"
        f" |y - y_plain| = {np.abs(plain.y - best.y).max():.1e}; same counters: {same};"
        f" all runs (ms): {', '.join(f'{r.elapsed * 1e3:.1f}' for r in plain_runs)}"
    )

    dith = min((loop(s, n, args.seed, dither=True) for _ in range(args.repeats)), key=lambda res: res.elapsed)
    dplain = min(
        (loop(s, n, args.seed, plain=True, dither=True) for _ in range(args.repeats)),
        key=lambda res: res.elapsed,
    )
    print(
        f"      with a dither (PRBS ±{DITHER_AMPLITUDE:g}, clock {DITHER_CLOCK}, clipped to the bounds):"
        f" fast {dith.elapsed * 1e3:.1f} ms ({dith.elapsed / best.elapsed:.2f}x the undithered),"
        f" plain {dplain.elapsed * 1e3:.1f} ms; solver on {dith.controller_info['solver_calls']}/{n} steps;"
        f" max |u - u_plain| = {np.abs(dplain.u - dith.u).max():.1e}"
    )

    slow = loop(dataclasses.replace(s, solver="qpsolvers:osqp", shortcut=False), n, args.seed)
    per_a = slow.elapsed / n
    print(
        f"(a)   qpsolvers.solve_qp(solver='osqp') every step: {slow.elapsed:.2f} s"
        f" = {per_a * 1e6:.0f} µs/step;"
        f" ratio {per_a / per:.0f}x; max |u - u_ours| = {np.abs(slow.u - best.u).max():.1e}"
    )
    if not args.skip_python_control:
        steps = max(args.pc_steps, 20)
        per_b = python_control_per_step(s, steps)
        print(
            f"(b)   python-control create_mpc_iosystem: {per_b:.2f} s/step over {steps} steps"
            f" (extrapolated {per_b * n / 60:.0f} min for {n} samples); ratio {per_b / per:,.0f}x"
        )
    ok = lambda c: "PASS" if c else "FAIL"  # noqa: E731
    line = f"targets: >= {TARGET_STEPS_PER_S:,} steps/s {ok(1 / per >= TARGET_STEPS_PER_S)},"
    if n == 3000:
        line += f" <= {TARGET_MS:.0f} ms per loop {ok(best.elapsed * 1e3 <= TARGET_MS)},"
    line += f" (a) >= {TARGET_A:.0f}x {ok(per_a / per >= TARGET_A)}"
    if not args.skip_python_control:
        line += f", (b) >= {TARGET_B:.0f}x {ok(per_b / per >= TARGET_B)}"
    print(line)
    if not args.skip_types:
        print(f"channel types (fast path, best of {args.repeats}; FOPTD above {best.elapsed * 1e3:.1f} ms):")
        worst = 0.0
        for name, (model, plant) in type_models().items():
            rs = [type_loop(model, plant, s, n, args.seed) for _ in range(args.repeats)]
            b = min(rs, key=lambda res: res.elapsed)
            ratio = b.elapsed / best.elapsed
            worst = max(worst, ratio)
            states = model.state_space()[0].shape[0]
            rms = float(np.sqrt(np.mean((b.y - b.r) ** 2)))
            print(
                f"  {name:32s} {b.elapsed * 1e3:6.1f} ms  {ratio:4.2f}x  model states {states:3d}"
                f"  solver {b.controller_info['solver_calls']:3d}/{n}  rms(y - r) {rms:.3f}"
            )
        print(f"target: every type within {TARGET_TYPE_RATIO:.0f}x of FOPTD {ok(worst <= TARGET_TYPE_RATIO)}")


if __name__ == "__main__":
    main()
