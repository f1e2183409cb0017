"""One record of a scenario: its closed loop, its estimate, and the statistics its verdicts test.

Random streams: a root seed ``s`` gives independent streams,
``SeedSequence(s, spawn_key=(0,))`` for the setpoints, ``(1,)`` for the
disturbance signal, ``(2,)`` for the measurement noise and ``(3,)`` for the
dither of an ``[excitation]`` table (drawn only when there is one, so the
other streams are those of a scenario without it).  :mod:`.run` puts records
together into ``mpm run``; :mod:`.floor` measures the noise floor from nominal ones.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mpm_testbed import diagnose, identify, sim
from mpm_testbed.mpc import MPC

from .errors import ScenarioError
from .schema import Scenario

__all__ = [
    "DYNAMICS_KINDS",
    "Seed",
    "estimate_markov",
    "integrated",
    "integrating_outputs",
    "model_signatures",
    "noise_level",
    "record_statistics",
    "resolve_method",
    "simulate_record",
    "structure_hints",
    "structure_options",
]

Seed = int | np.random.SeedSequence


def _rng(seed: Seed, stream: int) -> np.random.Generator:
    """Stream ``stream`` of ``seed``: ``SeedSequence(entropy, spawn_key=(*spawn_key, stream))``."""
    if isinstance(seed, np.random.SeedSequence):
        ss = np.random.SeedSequence(seed.entropy, spawn_key=(*seed.spawn_key, stream))
    else:
        ss = np.random.SeedSequence(seed, spawn_key=(stream,))
    return np.random.default_rng(ss)


def simulate_record(
    scenario: Scenario, seed: Seed | None = None, *, plant: sim.FOPTDModel | sim.ChannelModel | None = None
) -> sim.ClosedLoopResult:
    """The closed-loop record of ``scenario`` (its plant, or ``plant``) under MPC on the control model.

    ``seed`` is an int root seed or a ``numpy.random.SeedSequence`` (a Monte Carlo run's).
    An ``[excitation]`` dither is added to the MPC's moves before the plant and the sum clipped
    to the MPC's input bounds (``sim.closed_loop``'s ``dither`` and ``u_limits``).
    """
    seed = scenario.seed if seed is None else seed
    n, ny = scenario.samples, scenario.model.n_outputs
    r = scenario.setpoints.generate(n, ny, _rng(seed, 0))
    d = None
    if scenario.disturbance_model is not None:
        signal = scenario.disturbance_signal
        assert signal is not None  # a [disturbance] table always has its signal (schema)
        d = signal.generate(n, scenario.disturbance_model.n_inputs, _rng(seed, 1))
    ctrl = MPC(scenario.model, scenario.mpc)
    dither: dict[str, Any] = {}
    if scenario.excitation is not None:
        nu = scenario.model.n_inputs
        dither = dict(
            dither=scenario.excitation.generate(n, nu, _rng(seed, 3)),
            u_limits=(scenario.mpc.u_min, scenario.mpc.u_max),
        )
    return sim.closed_loop(
        scenario.plant if plant is None else plant,
        ctrl,
        r,
        disturbance_model=scenario.disturbance_model,
        disturbance=d,
        noise_std=scenario.noise_std,
        rng=_rng(seed, 2),
        **dither,
    )


def resolve_method(method: str):
    """A built-in estimator name, or ``package.module:function`` (see :func:`identify.resolve`)."""
    return identify.resolve(method)


def estimate_markov(scenario: Scenario, rec: sim.ClosedLoopResult, method: str, hold=None, probes=None):
    """Identify ``rec`` with ``method`` under the scenario's lags and input limits.

    The scenario's identification options apply only to its own method; ``hold`` (the
    :func:`.floor.floor_hold` of the noise floor the record is judged against) is the
    estimator option ``hold``, and ``probes`` (:func:`.response.probe_changes`) its option
    ``probes``.  The external signals ``r`` the estimator gets are the
    setpoints, then the dither of each dithered input (``[excitation]``).  Raises
    ScenarioError when the estimator returns Markov parameters of the wrong shape.
    """
    settings = scenario.mpc
    nu = scenario.model.n_inputs
    limits = (
        np.broadcast_to(np.asarray(settings.u_min, dtype=float), (nu,)),
        np.broadcast_to(np.asarray(settings.u_max, dtype=float), (nu,)),
    )
    opts = scenario.identification_options if method == scenario.method else {}
    if method == "foptd":
        opts = {**structure_options(scenario.model), **opts}
    if hold is not None:
        opts = {**opts, "hold": hold}
    if probes is not None:
        opts = {**opts, "probes": probes}
    ramps = integrating_outputs(scenario.model)
    y = rec.y
    if ramps.size:
        y = rec.y.copy()
        y[:, ramps] = np.diff(rec.y[:, ramps], axis=0, prepend=rec.y[:1, ramps])
    r = rec.r
    if scenario.excitation is not None and rec.dither is not None:
        r = np.hstack([rec.r, rec.dither[:, list(scenario.excitation.inputs)]])
    est = identify.estimate(method, r, rec.u, y, lags=scenario.lags, u_limits=limits, **opts)
    if ramps.size:
        est = integrated(est, ramps)
    h = np.asarray(est.h)
    if h.shape != (scenario.lags, scenario.model.n_outputs, nu):
        raise ScenarioError(
            f"method {method!r}: h has shape {h.shape},"
            f" expected {(scenario.lags, scenario.model.n_outputs, nu)}"
        )
    return est


def structure_options(model) -> dict[str, np.ndarray]:
    """The control model's channels as the structure :func:`identify.foptd` starts from (time
    constants and delays in samples); the schema admits method "foptd" only for an FOPTD model."""
    ts = model.sample_time
    return {
        "gain": np.asarray(model.gain, dtype=float),
        "time_constant": np.asarray(model.time_constant, dtype=float) / ts,
        "delay": np.asarray(model.delay, dtype=float) / ts,
    }


def integrating_outputs(model) -> np.ndarray:
    """Indices of the outputs with an integrating channel in ``model`` (none for an FOPTD matrix)."""
    if not isinstance(model, sim.ChannelModel):
        return np.zeros(0, dtype=int)
    return np.flatnonzero(np.any(model.integrating & model.active, axis=1))


def integrated(est, outputs: np.ndarray):
    """The estimate of Markov parameters of ``y`` from one of ``Δy_k = y_k - y_{k-1}`` on ``outputs``.

    An integrating channel's impulse response never decays, so N lags of it are a truncation
    that biases every estimator; its differenced response ``h_k - h_{k-1}`` is a pulse, and
    ``h_k = Σ_{m<=k} g_m`` recovers exactly N lags.  The standard errors add in quadrature
    (the coefficients' errors treated as independent: a floor, as everywhere else).
    """
    from dataclasses import replace

    h = np.array(est.h)
    h[:, outputs, :] = np.cumsum(h[:, outputs, :], axis=0)
    se = None
    if est.stderr is not None:
        se = np.array(est.stderr)
        se[:, outputs, :] = np.sqrt(np.cumsum(se[:, outputs, :] ** 2, axis=0))
    info = {**est.info, "differenced_outputs": [int(i) for i in outputs]}
    return replace(est, h=h, stderr=se, info=info)


def noise_level(est) -> np.ndarray | None:
    se = getattr(est, "stderr", None)
    return None if se is None else np.asarray(se)


# channel kinds without a single time constant: a shape change there is "dynamics changed"
DYNAMICS_KINDS = ("lead_lag", "underdamped", "lti", "step_response")


def structure_hints(model, h: np.ndarray | None) -> dict[str, Any]:
    """``dynamics`` and ``dc_change`` for :func:`diagnose.diagnose` from ``model``'s channel types.

    None for an FOPTD matrix (its verdicts are the paper's); for a :class:`sim.ChannelModel` the
    channels of :data:`DYNAMICS_KINDS` and, when the estimate ``h`` is given, its DC-gain change.
    """
    if not isinstance(model, sim.ChannelModel):
        return {}
    out: dict[str, Any] = {"dynamics": np.isin(model.kinds, DYNAMICS_KINDS)}
    if h is not None:
        s0 = model.markov(h.shape[0]).sum(axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            out["dc_change"] = np.where(s0 != 0, np.asarray(h).sum(axis=0) / s0 - 1.0, np.nan)
    return out


def model_signatures(model, h, h0, stderr) -> diagnose.Signatures:
    """:func:`diagnose.signatures` of ``h`` against ``h0``; on a :class:`sim.ChannelModel` the delay
    shift σ of every channel that is not FOPTD comes from :func:`diagnose.shift_by_fit` (its
    first lag above half the peak is on a slope there, where noise moves it)."""
    sig = diagnose.signatures(h, h0, noise_level=stderr)
    if not isinstance(model, sim.ChannelModel):
        return sig
    smooth = model.active & (model.kinds != "foptd")
    if not np.any(smooth):
        return sig
    shift = diagnose.shift_by_fit(h, h0, max_shift=_max_shift(h0))
    sigma = np.where(smooth, shift, sig.sigma)
    return diagnose.Signatures(
        eta=sig.eta,
        sigma=sigma,
        alpha=sig.alpha,
        beta=sig.beta,
        h0_peak=sig.h0_peak,
        lam=sig.lam0 + sigma,
        lam0=sig.lam0,
        lags=sig.lags,
        lag_rule=sig.lag_rule,
    )


def record_statistics(
    model, h, h0, stderr, refit: bool = True
) -> tuple[diagnose.Signatures, diagnose.VerdictStatistics]:
    """The signatures of one estimate ``h`` against ``h0`` and the statistics its verdicts test.

    The delay statistic of a channel the FOPTD refit does not cover (a smooth channel of a
    :class:`sim.ChannelModel`, whose σ comes from :func:`diagnose.shift_by_fit`) is that shift
    refined between samples (:func:`diagnose.fractional_shift`), with the standard error of this
    record's own fit: the whole-sample σ is the same integer on almost every nominal record, so
    its measured spread is 0 and the floor could not tell an estimate tipped by a sample from a
    delay change.  ``refit=False`` leaves the refit out (its statistics NaN): what a gain's response
    needs, at a tenth of the cost."""
    sig = model_signatures(model, h, h0, stderr)
    if not refit:
        return sig, diagnose.verdict_statistics(sig, h, None, h0, stderr)
    fitted = diagnose.foptd_changes(h, h0)
    if isinstance(model, sim.ChannelModel):
        smooth = model.active & (model.kinds != "foptd") & np.isnan(fitted["delay"])
        if np.any(smooth):
            frac = diagnose.fractional_shift(h, h0, max_shift=_max_shift(h0))
            fitted = {
                **fitted,
                "delay": np.where(smooth, frac.shift, fitted["delay"]),
                "delay_stderr": np.where(smooth, frac.stderr, fitted["delay_stderr"]),
            }
    return sig, diagnose.verdict_statistics(sig, h, fitted, h0, stderr)


def _max_shift(h0: np.ndarray) -> int:
    """Largest delay shift :func:`diagnose.shift_by_fit` searches: an eighth of the lags, at least 1."""
    return max(1, h0.shape[0] // 8)
