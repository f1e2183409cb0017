"""How many channels could *any* estimator resolve?  A Cramer-Rao bound per channel of the plant suite.

    python benchmarks/oracle_bound.py [--suite scenarios/suite/suite.toml] [--only s09_4x4 ...] [--seed 0]

For one nominal closed-loop record of each suite plant (its own inputs, noise level, 3000 samples) this
prints, per plant, how many present channels the diagnosis may at best call resolvable.  The bound is
the Fisher information of a parametric FOPTD fit that knows the model structure (gain K, time constant
T and a delay theta between samples for each channel) and the disturbance, from white measurement
noise of the scenario's level:

* ``joint``: all channels of one output fitted together (3 parameters per input), which is what the
  record can tell about one channel while the others are estimated from the same data;
* ``alone``: one channel fitted with every other channel known, a looser (more optimistic) bound.

A parameter is resolvable at the bound when ``(q + z_power)`` standard errors (q the normal quantile of
the run's family-wise level over 3 tests per present channel and 1 per absent one, z the power
quantile, both at the scenario's thresholds) do not exceed its tolerance; a channel none of whose
three parameters is resolvable is inconclusive even for this oracle.  No unbiased estimator, and so
no honest detectability figure, does better.  The last column is what the diagnosis itself calls
inconclusive on that plant (from a Monte Carlo study it can be compared with the plant suite's).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from statistics import NormalDist

import numpy as np

from mpm_testbed.identify.foptd_channel import foptd_response
from mpm_testbed.scenarios.montecarlo import load_suite, load_variant
from mpm_testbed.scenarios.run import simulate_record

SUITE = Path(__file__).resolve().parent.parent / "scenarios" / "suite" / "suite.toml"


def _jacobian(u: np.ndarray, k: float, t: float, theta: float) -> np.ndarray:
    """d y / d (k, log t, theta): the gain exactly, log t and theta by central differences."""
    step = 1e-4
    dk = foptd_response(u, 1.0, t, theta)
    dlt = (foptd_response(u, k, t * np.exp(step), theta) - foptd_response(u, k, t * np.exp(-step), theta)) / (
        2 * step
    )
    lo = max(theta - step, 0.0)
    dth = (foptd_response(u, k, t, theta + step) - foptd_response(u, k, t, lo)) / (theta + step - lo)
    return np.column_stack([dk, dlt, dth])


def whitener(acov: np.ndarray):
    """A function mapping columns ``x`` to ``L^-1 x``, ``L L' = Toeplitz(acov)``: the prewhitening a
    likelihood with that noise covariance applies (the Fisher information is then ``|L^-1 J|^2``)."""
    from scipy.linalg import cholesky, solve_triangular, toeplitz

    low = cholesky(toeplitz(acov), lower=True)
    return lambda x: solve_triangular(low, x, lower=True, check_finite=False)


def noise_autocovariance(scn, seeds: int, samples: int) -> np.ndarray:
    """Per output, the autocovariance (lags 0..samples-1) of the disturbance response plus the white
    measurement noise, averaged over ``seeds`` independent disturbance draws (biased estimator, so
    every Toeplitz matrix built from it is positive semidefinite)."""
    ny = scn.model.n_outputs
    acov = np.zeros((samples, ny))
    noise = np.broadcast_to(np.asarray(scn.noise_std, dtype=float), (ny,))
    for s in range(seeds):
        rec = simulate_record(scn, np.random.SeedSequence((s, 99)), plant=scn.model)
        v = rec.y_disturbance - rec.y_disturbance.mean(axis=0)
        spec = np.fft.rfft(v, 2 * samples, axis=0)
        acov += np.fft.irfft(np.abs(spec) ** 2, axis=0)[:samples] / samples / seeds
    acov[0] += noise**2
    return acov


def channel_bounds(model, u: np.ndarray, acov: np.ndarray) -> dict[str, np.ndarray]:
    """Standard errors of (relative gain, log time constant, delay in samples) per channel, jointly
    per output and alone; NaN for absent channels.  ``acov`` (lags, outputs): the autocovariance of
    each output's noise (disturbance response included)."""
    ny, nu = model.shape
    gain = np.asarray(model.gain, dtype=float)
    tc = np.asarray(model.time_constant, dtype=float) / model.sample_time
    delay = np.asarray(model.delay, dtype=float) / model.sample_time
    out = {k: np.full((ny, nu, 3), np.nan) for k in ("joint", "alone")}
    for i in range(ny):
        white = whitener(acov[: u.shape[0], i])
        cols, idx = [], []
        for j in range(nu):
            if gain[i, j] == 0:
                continue
            jac = white(_jacobian(u[:, j], gain[i, j], tc[i, j], delay[i, j]))
            jac[:, 0] *= gain[i, j]  # relative gain
            cov = np.linalg.pinv(jac.T @ jac)
            out["alone"][i, j] = np.sqrt(np.diag(cov))
            cols.append(jac)
            idx.append(j)
        if not cols:
            continue
        big = np.hstack(cols)
        cov = np.linalg.pinv(big.T @ big)
        se = np.sqrt(np.diag(cov)).reshape(len(idx), 3)
        for n, j in enumerate(idx):
            out["joint"][i, j] = se[n]
    return out


def resolvable(se: np.ndarray, q: float, zp: float, tol) -> np.ndarray:
    """Per channel and parameter: the oracle's figure ``(q + z) se`` within the tolerance."""
    fig = (q + zp) * se
    fig[..., 1] = np.expm1(fig[..., 1])  # relative time-constant change
    lim = np.array([tol.gain, tol.time_constant, tol.delay], dtype=float)
    return fig <= lim


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default=str(SUITE))
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--draws", type=int, default=8, help="disturbance draws for the noise autocovariance")
    args = ap.parse_args(argv)
    rows, tot = [], np.zeros(3)
    print(" plant               present  inconclusive at the bound: joint  alone")
    for p in load_suite(args.suite):
        if args.only and p.name not in args.only:
            continue
        scn = load_variant(str(p.nominal))
        rec = simulate_record(scn, np.random.SeedSequence(args.seed), plant=scn.model)
        present = np.asarray(scn.model.gain, dtype=float) != 0
        tests = int(3 * present.sum() + (~present).sum())
        th = scn.thresholds
        q = NormalDist().inv_cdf(1 - th.false_alarm / (2 * tests))
        zp = NormalDist().inv_cdf(th.power)
        acov = noise_autocovariance(scn, args.draws, scn.samples)
        b = channel_bounds(scn.model, rec.u, acov)
        inc = {
            k: int((~resolvable(v, q, zp, scn.tolerance).any(axis=-1) & present).sum()) for k, v in b.items()
        }
        n = int(present.sum())
        tot += (n, inc["joint"], inc["alone"])
        rows.append((p.name, n, inc["joint"], inc["alone"]))
        j, a = inc["joint"], inc["alone"]
        print(f" {p.name:20s} {n:7d}  {j:27d} ({j / n:5.1%}) {a:3d} ({a / n:5.1%})")
    if rows:
        means = [np.mean([r[c] / r[1] for r in rows]) for c in (2, 3)]
        print(
            f" suite: {int(tot[0])} present channels; inconclusive at the bound, pooled joint"
            f" {tot[1] / tot[0]:.1%}, alone {tot[2] / tot[0]:.1%};"
            f" mean over plants joint {means[0]:.1%}, alone {means[1]:.1%}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
