"""Kernel-regularised closed-loop estimate: TC/DC priors, hyperparameters by marginal likelihood.

Two structures, both built on the closed-loop-consistent VARX predictor of
:mod:`identify.varx` (regressors strictly in the past of the innovation):

``structure="varx"``.  Priors on every block of the VARX predictor
itself (per output, one kernel per regressor channel, order 20), ``h`` by the
recursion of :func:`identify.predictor.markov`; standard errors from the
posterior covariance by linearisation.

``structure="fir"`` (default).  Stage 1 fits the least-squares VARX
``(I - A(q)) y = B(q) u + e`` (order by BIC).  Because ``B = (I - A) G``, the
plant's Markov parameters enter the whitened equation

    (I - Â(q)) y_t = Σ_{k=1}^{N} (I - Â(q)) h_k u_{t-k} + e_t

linearly; stage 2 estimates ``h`` under one prior per channel ``p_ij`` that
starts at the channel's dead time (``dead_time=True``): the first lag stage 1
finds significant, ``lead`` lags earlier (default 0), and every earlier start
down to lag 0 (or down to ``delay_search`` lags earlier) compared by marginal likelihood.
With the DC kernel (``kernel="dc"``, default) the prior then fits a
first-order-plus-dead-time tail almost exactly (ML drives ρ -> 1 and λ to the
square of the pole).  Hyperparameters ``(c, λ)`` (DC: ``(c, λ, ρ)``) per channel
and the noise scale maximise the marginal likelihood (:mod:`identify._tc`).

Stage 2 has two routes (option ``route``):

- ``"coupled"``: all ``h`` jointly, outputs coupled through ``Â`` and the
  equations whitened by the full innovation covariance - the exact posterior of
  the stage-1 noise model.  The search tunes one output's channels at a time with
  the others integrated out exactly (:mod:`identify._blocks`); the estimate is
  the full coupled posterior.
- ``"per_output"``: one MISO posterior per output, the other outputs' noise
  plugged in from stage 1 (:mod:`identify._decoupled`); exact when ``Â`` and the
  innovation covariance are diagonal, consistent under feedback either way.  Each
  channel's prior start is also compared with a start at lag 0 by marginal
  likelihood.
- ``"auto"`` (default): ``"coupled"`` while it has at most ``COUPLED_MAX``
  parameters (outputs x inputs x fir_lags), ``"per_output"`` beyond.

Notes
-----
The switch is by cost.  The coupled route factors matrices over all
``ny · nu · fir_lags`` parameters, once or more per output visited, so its cost
grows like ``n^5`` for an ``n x n`` plant and its memory like ``n^4``; the
per-output route factors ``ny`` problems of ``nu · fir_lags`` parameters.  Below
``COUPLED_MAX`` the coupled route costs a fraction of a second and uses the
cross-output noise correlation (a disturbance common to several outputs), so
it is kept there; ``benchmarks/scaling.py`` prints both costs by plant size.

The stage-1 standard errors that place the priors' starts cost
``outputs² x inputs x lags x (order x (outputs + inputs))²``; the per-output route
looks for each channel's first significant coefficient within ``SE1_LAGS`` lags only
(a channel with none there starts at lag 0 and its prior's scale decides), where
the coupled route extends the search to all ``fir_lags`` lags.

The whitened regressor is never formed: its columns are lagged copies of a few
filtered signals, so its Gram follows from lag cross-products
(:func:`identify._gram.lag_gram`), and the VARX order search and stage 1 use
Gram matrices the same way.  Where the Gram route's ``y'y - z'z`` would lose
more than ``identify._gram.GRAM_TOL`` (noise-free data, near-collinear inputs)
the explicit matrices are QR-factored instead.  Records longer than
``identify._gram.LONG_RECORD`` samples never hold a lagged matrix at all: the lag
Gram's first block row is summed directly over blocks of rows, the QR fallbacks
update the triangular factor of ``[X | y]`` block by block, and the stage-1
filtered outputs are built block by block, so the extra memory is a few
``(samples, channels)`` arrays whatever the record length (the results equal the
in-memory route's up to rounding).  The hyperparameter search starts from the
stage-1 Markov estimate (:func:`identify._kernel_stage1.hyper_start`) with ``σ²``
profiled out; stage 1 itself is :mod:`identify._kernel_stage1`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.signal import lfilter

from ._blocks import BlockProblem, block_search, cols, earlier_starts, runs, take
from ._common import Run, whole
from ._decoupled import ZERO_START, output_problem, plugin_noise, tune_output
from ._gram import gram_parts, is_long, lag_gram, past_blocks, qr_parts, qr_parts_blocked
from ._kernel_hold import hold_of, move_lr, read_hold
from ._kernel_stage1 import SE1_LAGS, Stage1, hyper_start, stage1
from ._probe import read_probes
from ._tc import KERNELS, Marginal, fit_hyper
from ._triangular import inv_upper
from .checks import check_rank
from .errors import IdentifyError
from .kernel_varx import kernel_varx
from .result import MarkovEstimate
from .varx import DEFAULT_MAX_ORDER

__all__ = ["holds", "kernel"]

MAX_ITER = 200
STRUCTURES = ("fir", "varx")
ROUTES = ("auto", "coupled", "per_output")
_OPTIONS = {
    "structure": "fir",
    "order": None,
    "max_order": DEFAULT_MAX_ORDER,
    "max_iter": MAX_ITER,
    "stderr": True,
    "dead_time": True,
    "kernel": "dc",
    "lead": 0,
    "delay_search": None,
    "fir_lags": None,
    "route": "auto",
    "hold": None,
    "probes": None,
}

# The "fir" structure estimates this many times the requested lags and returns
# the first ``lags``: a FIR cut off while the response is still live pushes the
# rest of it into the prewhitening noise model and shrinks the tail.  Measured on
# Wood-Berry with p12's time constant +50 % (T = 31.5 min, 8 % of its peak left
# at lag 80), 6 seeds: β of p12 -0.023..-0.043 at 80 internal lags, -0.062..-0.074
# at 120 (noise-free -0.069); nominal η0 unchanged.
FIR_LAG_FACTOR = 1.5
# route="auto": the coupled stage 2 while it has at most this many parameters
# (outputs x inputs x fir_lags), the per-output stage 2 beyond (see the module doc).
COUPLED_MAX = 1200


@dataclass(frozen=True, eq=False)
class Posterior:
    """Stage 2's result in the channel-major layout (channel ``ch``'s lags ``skip[ch]..n_fir-1``).

    ``x`` is ``[log c, shape, log σ²]`` per channel (one ``log σ²`` per output for the
    per-output route: ``s2`` then has one entry per output).
    """

    theta: np.ndarray
    pinv: np.ndarray | None
    s2: np.ndarray
    skip: np.ndarray
    c: np.ndarray
    shape: np.ndarray
    fun: float
    nit: int
    ok: bool
    cond: float
    probe_response: np.ndarray | None = None  # (probes, lags, outputs, inputs), per-output route


def _coupled_problem(rec, s1: Stage1, N: int):
    """The coupled stage-2 regression: ``(Gk, bk, zz, perp, n_eq, offs, cond)``.

    Equations ``i' = Σ_i W[i', i] (equation i)`` whitened by ``W'W = Σ^{-1}``; ``Xw'Xw``
    and ``Xw'yw`` from the lag cross-products of the whitened signals, never the
    ``(ny rows, n_par)`` matrix (unless the Gram route is inexact: then its QR).
    """
    ny, nu, nb = rec.ny, rec.nu, rec.ny * rec.nu
    t0, rows, lo = s1.t0, s1.rows, s1.lo
    Lw = cholesky(s1.Sigma, lower=True, check_finite=False)
    W = solve_triangular(Lw, np.eye(ny), lower=True, check_finite=False)
    blocked = is_long(rec.n)
    offs = np.concatenate([[0], np.cumsum(N - lo)[:-1]])
    n_kept = int(np.sum(N - lo))
    if blocked:
        V, Vw = None, _whitened_inputs(rec, s1.A, W)
    else:
        # filtered inputs v[i, a, b] = (δ_ia - Σ_j A_j[i, a] q^-j) u_b
        V = np.empty((ny, rec.n, ny, nu))  # equation i, sample, channel (a, b)
        for i in range(ny):
            for a in range(ny):
                poly = np.concatenate([[1.0 if i == a else 0.0], -s1.A[:, i, a]])
                V[i, :, a] = lfilter(poly, [1.0], rec.u, axis=0)  # (samples, nu); v[t] uses u[t-n..t]
        Vw = np.einsum("ij,jtp->itp", W, V.reshape(ny, rec.n, nb))
    Yw = s1.yF @ W.T
    # the equations stacked: one lag Gram of the ny signal sets, lag-major (k, channel) -> channel-major
    Gl, bl = lag_gram(Vw, N, t0, Yw.T[:, :, None], blocked)
    # (lag k, channel) -> the kept lags lo..N-1 of each channel, one block copy per channel pair
    Gl4, bl2 = Gl.reshape(N, nb, N, nb), bl.reshape(N, nb)
    Gk = np.empty((n_kept, n_kept))
    for a in range(nb):
        ra = slice(offs[a], offs[a] + N - lo[a])
        for b in range(nb):
            Gk[ra, offs[b] : offs[b] + N - lo[b]] = Gl4[lo[a] :, a, lo[b] :, b]
    bk = np.concatenate([bl2[lo[a] :, a] for a in range(nb)])
    gram = gram_parts(Gk, bk[:, None], np.array([[np.sum(Yw * Yw)]]))
    keep_lo = np.concatenate([ch * N + np.arange(lo[ch], N) for ch in range(nb)])
    if gram is None and blocked:
        # the whitened regressor of equation i is the lagged Vw[i] (W mixes equations, not times)
        def blocks():
            for i in range(ny):
                for P, Yb in past_blocks(Vw[i], N, t0, rec.n, Yw[:, i : i + 1]):
                    yield P.reshape(-1, N, nb).transpose(0, 2, 1).reshape(-1, nb * N)[:, keep_lo], Yb

        R, Z, EE = qr_parts_blocked(blocks(), n_kept)
        Gk, bk, perp = R.T @ R, R.T @ Z[:, 0], np.diag(EE)
    elif gram is None:
        assert V is not None  # only long records skip V, and they take the blocked branch
        Psi = np.zeros((ny, rows, nb, N))  # equation i, row t, parameter (a, b, k)
        for k in range(1, N + 1):
            Psi[:, :, :, k - 1] = V[:, t0 - k : rec.n - k].reshape(ny, rows, nb)
        Xw = np.einsum("ij,jtp->itp", W, Psi.reshape(ny, rows, nb * N)[:, :, keep_lo])
        R, Z, perp = qr_parts(Xw.reshape(ny * rows, n_kept), Yw.T.reshape(ny * rows, 1))
        Gk, bk = R.T @ R, R.T @ Z[:, 0]
    else:
        R, Z, perp = gram[0], gram[1], np.diag(gram[2])
    cond = check_rank("kernel", R, f"whitened lag-{N} regressor matrix")
    return Gk, bk, float(Z[:, 0] @ Z[:, 0]), float(perp[0]), ny * rows, offs, cond


def _whitened_inputs(rec, A: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``Vw[i] = Σ_j W[i, j] V[j]`` (equation, sample, channel) without holding every ``V[j]`` at once.

    ``V[j][:, (a, b)] = (δ_ja - Σ_k A_k[j, a] q^-k) u_b``: the inputs filtered for
    equation ``j``; the whitening ``W`` mixes equations, sample by sample.
    """
    ny, nu = rec.ny, rec.nu
    Vw = np.zeros((ny, rec.n, ny, nu))
    for j in range(ny):
        for a in range(ny):
            poly = np.concatenate([[1.0 if j == a else 0.0], -A[:, j, a]])
            f = lfilter(poly, [1.0], rec.u, axis=0)  # (samples, nu): one (samples, inputs) temporary
            for i in range(ny):
                Vw[i, :, a] += W[i, j] * f
    return Vw.reshape(ny, rec.n, ny * nu)


def _coupled(rec, s1: Stage1, N: int, kern: str, max_iter: int, want_se: bool) -> Posterior:
    """Stage 2 with all outputs coupled (the exact posterior under the full VARX whitening)."""
    ny, nu, nb = rec.ny, rec.nu, rec.ny * rec.nu
    Gk, bk, zz, perp, n_eq, offs, cond = _coupled_problem(rec, s1, N)
    lo = s1.lo

    def problem(sk):
        # the kept columns are one contiguous run per channel: copy blocks, not elements
        rr = runs(offs, lo, N, sk, range(nb))
        return Marginal(take(Gk, rr, rr), bk[cols(rr)], zz, perp, n_eq, N - sk, kern)

    s2_ls = max(perp / max(n_eq - int(np.sum(N - s1.skip)), 1), 1e-12)
    x0 = hyper_start(s1.h1, s1.skip, nu, s2_ls, kern)
    if ny > 1:  # outputs one at a time, the rest integrated out (identify._blocks); then the joint posterior
        prob = BlockProblem(Gk, bk, zz, perp, n_eq, N, offs, nu, kern)
        res, skip, post = block_search(prob, s1.skip, lo, x0, max_iter, want_se)
        th, s2, pinv = post.theta, post.s2, post.pinv
        c = np.exp(res.x[:nb])
    else:
        skip = s1.skip
        obj = problem(skip)
        res, parts = fit_hyper(obj, None, s2_ls, max_iter, x0=x0, profile=True)
        skip, moved = earlier_starts(lambda sk: problem(sk).value(res.x), float(res.fun), skip, lo, range(nb))
        if moved:
            obj = problem(skip)
            res, parts = fit_hyper(obj, None, s2_ls, max_iter, x0=res.x, profile=True)
        c, s2, _, L, th, _ = parts
        pinv = None
        if want_se:
            Ui = inv_upper(L.T)[0]  # P^{-1} = Ui Ui' (L.T is upper, Fortran-ordered)
            pinv = np.einsum("ij,ij->i", Ui, Ui)
    shape = res.x[nb : nb * (2 + (kern == "dc"))].reshape(-1, nb)
    return Posterior(
        th, pinv, np.array([s2]), skip, c, shape, float(res.fun), int(res.nit), bool(res.success), cond
    )


def _per_output(
    rec, s1: Stage1, N: int, kern: str, max_iter: int, want_se: bool, hold: dict | None = None, probes=None
) -> Posterior:
    """Stage 2 as one MISO posterior per output (:mod:`identify._decoupled`); with ``hold``
    (:func:`._kernel_hold.read_hold`) at the held hyperparameters, but where ``tune_output``'s
    ``held`` tunes; with ``probes`` ((probes, lags, outputs, inputs)) each channel's expected
    response to its own probe (:func:`identify._probe.output_response`)."""
    ny, nu = rec.ny, rec.nu
    nb, ns = ny * nu, 1 + (kern == "dc")
    th, pinv, s2, skip, c, shape = [], [], np.empty(ny), s1.skip.copy(), np.empty(nb), np.empty((ns, nb))
    fun, nit, ok, cond = 0.0, 0, True, 0.0
    vhat = plugin_noise(rec.y, rec.u, s1.h1)
    response = None if probes is None else np.zeros(probes.shape)
    for i in range(ny):
        chans = slice(i * nu, (i + 1) * nu)
        lo = np.zeros(nu, dtype=int) if ZERO_START else s1.lo[chans]
        pr = output_problem(rec.y, rec.u, s1.A, s1.Sigma, vhat, i, s1.t0, N, lo)
        s2_ls = max(pr.perp / max(pr.n_eq - int(np.sum(N - s1.skip[chans])), 1), 1e-12)
        x0 = hyper_start(s1.h1[:, i : i + 1], s1.skip[chans], nu, s2_ls, kern)
        held = None
        if hold is not None:
            held = {"gam": hold["gamma"][i], "shape": hold["shape"][:, i], "skip": hold["skip"][i]}
            held["mask"], held["move_lr"] = ~hold["free"][i], move_lr(nb)
        probe_i = None if probes is None else probes[:, :, i, :]
        out = tune_output(pr, s1.skip[chans], s1.lo[chans], x0, kern, max_iter, want_se, held, probe_i)
        if response is not None:
            response[:, :, i, :] = out["probe_response"]
        th.append(out["theta"])
        pinv.append(out["pinv"])
        s2[i], skip[chans] = out["s2"], out["skip"]
        c[chans] = np.exp(out["x"][:nu])
        shape[:, chans] = out["x"][nu:-1].reshape(ns, nu)
        fun, nit, ok, cond = fun + out["fun"], nit + out["nit"], ok and out["success"], max(cond, pr.cond)
    pinv_all = np.concatenate(pinv) if want_se else None
    return Posterior(np.concatenate(th), pinv_all, s2, skip, c, shape, fun, nit, ok, cond, response)


def holds(ny: int, nu: int, lags: int, **options) -> bool:
    """Whether :func:`kernel` with these options returns ``info["hold"]`` (and takes ``hold``): the
    ``"fir"`` structure on the per-output route, which ``route="auto"`` takes past ``COUPLED_MAX``.

    Why hold: each record's own marginal-likelihood search moves its hyperparameters, and now
    and then far (a decay λ from 0.6 to 0.8 that frees a channel's tail), which gives the
    verdict statistics of a plant with many channels heavy tails; records estimated at one
    set of hyperparameters are one linear estimator of the data, so records compared
    with each other (a noise floor and the record it judges) differ by the data alone.
    A held prior also holds what the first record did not show: a channel absent there keeps
    a scale and decay that shrink a response appearing later to almost nothing, and the
    output's other channels take it up.  The hold's ``free`` mask names the channels to tune
    on every record instead (``scenarios`` frees those the control model lacks).
    """
    if options.get("structure", _OPTIONS["structure"]) != "fir":
        return False
    n_fir = options.get("fir_lags") or int(np.ceil(FIR_LAG_FACTOR * lags))
    return _route(str(options.get("route") or "auto"), ny, nu, n_fir) == "per_output"


def _route(route: str, ny: int, nu: int, n_fir: int) -> str:
    """The stage-2 route: ``route`` itself, or for ``"auto"`` by the coupled size (``COUPLED_MAX``)."""
    if route != "auto":
        return route
    return "coupled" if ny * nu * n_fir <= COUPLED_MAX else "per_output"


def _fir(run: Run, o: dict, n_fir: int):
    """The "fir" structure: ``(h, stderr, settings, residual_std, info, converged)``."""
    rec, N = run.rec, n_fir
    ny, nu = rec.ny, rec.nu
    shift, kern = o["dead_time"], o["kernel"]
    route = _route(o["route"], ny, nu, N)
    # per-output route: starts searched over SE1_LAGS lags only (see the module Notes)
    se_lags = None if route == "coupled" else SE1_LAGS
    hold = read_hold(o["hold"], route, ny, nu, N, kern)
    order = o["order"] if o["order"] is not None or hold is None else hold["order"]
    s1 = stage1(rec, order, o["max_order"], N, shift, o["lead"], o["delay_search"], se_lags)
    probes = read_probes(o["probes"], run.lags, ny, nu)
    if route == "coupled":
        if probes is not None:
            raise IdentifyError("kernel: probes needs the per-output route; give route='per_output'")
        post = _coupled(rec, s1, N, kern, o["max_iter"], o["stderr"])
    else:
        post = _per_output(rec, s1, N, kern, o["max_iter"], o["stderr"], hold, probes)
    skip = post.skip
    keep = np.concatenate([ch * N + np.arange(skip[ch], N) for ch in range(ny * nu)])
    full = np.zeros(ny * nu * N)
    full[keep] = post.theta
    h = full.reshape(ny, nu, N).transpose(2, 0, 1).copy()
    # per-parameter σ²: one for the coupled route, one per output for the per-output route
    s2 = np.repeat(post.s2, keep.size // post.s2.size) if route == "coupled" else post.s2[keep // (nu * N)]
    se = None
    if o["stderr"]:
        # skipped lags carry no parameter; report the stage-1 VARX error there
        full = s1.se1.transpose(1, 2, 0).reshape(-1).copy()
        full[keep] = np.sqrt(s2 * post.pinv)
        se = full.reshape(ny, nu, N).transpose(2, 0, 1)
    sigma2 = float(post.s2[0]) if route == "coupled" else post.s2.tolist()
    hyper = {
        "c": post.c.reshape(ny, nu).tolist(),
        "lambda": post.shape[0].reshape(ny, nu).tolist(),
        **({"rho": post.shape[1].reshape(ny, nu).tolist()} if kern == "dc" else {}),
        "sigma2": sigma2,
        "objective": post.fun,
        "iterations": post.nit,
        "converged": post.ok,
    }
    settings = {
        "structure": "fir",
        "prewhitening_order": s1.order,
        "kernel": kern.upper(),
        "lead": o["lead"],
        "delay_search": o["delay_search"],
        "max_iter": o["max_iter"],
        "fir_lags": N,
    }
    if o["route"] != "auto" or route != "coupled":
        settings["route"] = route
    info = {
        "hyperparameters": hyper,
        "prewhitening_order": s1.order,
        "condition": post.cond,
        "innovation_cov": s1.Sigma,
        "skipped_lags": skip.reshape(ny, nu),
    }
    if route != "coupled":
        info["route"] = route
        info["hold"] = hold_of(post.c, post.s2, post.shape, post.skip, ny, nu, N, kern, hold, s1.order)
    if hold is not None:
        settings["held"] = True
    if post.probe_response is not None:
        info["probe_response"] = post.probe_response
    out = run.lags
    resid = np.sqrt(np.diag(s1.Sigma) * post.s2)
    return h[:out], None if se is None else se[:out], settings, resid, info, [post.ok]


def _check_names(o: dict) -> None:
    """The named options (structure, kernel, route) are known ones, and ``probes`` has its structure."""
    if o["structure"] not in STRUCTURES:
        raise IdentifyError(f"kernel: structure = {o['structure']!r}; use 'fir' or 'varx'")
    if o["kernel"] not in KERNELS:
        raise IdentifyError(f"kernel: kernel = {o['kernel']!r}; use 'tc' or 'dc'")
    if o["route"] not in ROUTES:
        raise IdentifyError(f"kernel: route = {o['route']!r}; use 'auto', 'coupled' or 'per_output'")
    if o["probes"] is not None and o["structure"] != "fir":
        raise IdentifyError("kernel: probes needs structure='fir' on the per-output route")


def kernel(r, u, y, *, lags: int = 80, measured=None, u_limits=None, **options) -> MarkovEstimate:
    """Markov parameters from a TC-kernel-regularised, closed-loop-consistent estimate.

    Parameters
    ----------
    r : (samples, setpoints) array_like
        Setpoints (excitation check; the regressions use ``u`` and ``y``).
    u : (samples, inputs) array_like
    y : (samples, outputs) array_like
    lags : int
        Number N of Markov parameters.
    measured : (samples, k) array_like, optional
        Measured disturbances, identified as extra input channels.
    u_limits : (u_min, u_max), optional
    **options
        ``structure`` (``"fir"`` default or ``"varx"``, see the module doc),
        ``kernel`` (``"dc"`` default or ``"tc"``), ``order`` (int: VARX
        order; ``"varx"``: default 20; ``"fir"``: default by BIC over
        ``1..max_order``), ``max_order`` (int, 40), ``max_iter`` (int, 200:
        L-BFGS-B iterations), ``"fir"`` only: ``dead_time`` (bool),
        ``lead`` (int >= 0, 0), ``delay_search`` (int >= 0 or None:
        how many earlier starts the delay search tries; default None, all down to lag 0),
        ``fir_lags`` (int >= lags; default 1.5 x lags: lags estimated before
        the result is truncated to ``lags``, see ``FIR_LAG_FACTOR``) and
        ``route`` (``"auto"`` default, ``"coupled"`` or ``"per_output"``: the
        stage 2, see the module doc), ``hold`` (the ``info["hold"]`` of another
        estimate of the per-output route: its hyperparameters instead of a search, but
        for the channels its ``free`` (outputs x inputs, bool) marks; the held prior
        starts searched from there down to lag 0 and ``σ²`` profiled, by this record's
        marginal likelihood; see :func:`holds`), ``probes`` ((probes, lags, outputs, inputs)
        changes of the true Markov parameters, per-output route: ``info["probe_response"]``
        gives each channel's expected estimate change when its own true response alone changes
        by the probe, on this record's regressors and hyperparameters, see
        :mod:`identify._probe`); ``stderr`` (bool), the common options.

    Returns
    -------
    MarkovEstimate
        ``stderr``: ``"fir"`` - the posterior standard deviation of each
        ``h_k`` (given the stage-1 whitening filter, whose own uncertainty is
        ignored); ``"varx"`` - the posterior covariance of the predictor
        propagated by linearisation, outputs taken as independent.
        ``info["hyperparameters"]`` holds ``c``, ``lambda`` (per channel for
        ``"fir"``, per regressor channel and output for ``"varx"``), ``rho``
        (DC only), ``sigma2`` (one per output for the per-output route) and
        ``objective`` (``-2 log L`` per equation row; summed over the outputs
        for the per-output route); ``"fir"``: ``info["skipped_lags"]`` (outputs,
        inputs) - the lags before each channel's prior starts (``h`` = 0 there);
        ``info["route"]`` when the per-output route ran (``settings["route"]``
        whenever the route was not the automatic coupled one), with
        ``info["hold"]``: this estimate's hyperparameters as option ``hold`` takes them.

    Notes
    -----
    On noise-free data the estimate is exact up to the regularisation bias,
    which vanishes with the noise scale (floored at 1e-12).
    """
    run = Run("kernel", r, u, y, lags, measured, u_limits, options, _OPTIONS)
    o = run.opts
    _check_names(o)
    o["order"] = whole("kernel", "order", o["order"], allow_none=True)
    o["max_iter"] = whole("kernel", "max_iter", o["max_iter"])
    o["lead"] = whole("kernel", "lead", o["lead"], minimum=0)
    o["delay_search"] = whole("kernel", "delay_search", o["delay_search"], minimum=0, allow_none=True)
    n_fir = o["fir_lags"]
    if n_fir is None:
        n_fir = int(np.ceil(FIR_LAG_FACTOR * run.lags))
    n_fir = whole("kernel", "fir_lags", n_fir, minimum=run.lags)
    if o["structure"] == "fir":
        o["max_order"] = whole("kernel", "max_order", o["max_order"])
        h, se, settings, resid, info, ok = _fir(run, o, n_fir)
    else:
        h, se, settings, resid, info, ok = kernel_varx(
            run, o["order"], o["max_iter"], o["stderr"], o["kernel"]
        )
    if not all(ok):
        run.warnings.append("kernel: the marginal-likelihood search stopped before converging (max_iter)")
    return run.result(h, se, settings, residual_std=resid, info=info)
