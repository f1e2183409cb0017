"""Executors for Monte Carlo studies: a process pool with one BLAS thread per worker, or Dask.

Any ``concurrent.futures.Executor`` works with :func:`mpm_testbed.scenarios.montecarlo.run_study`;
:func:`open_executor` builds the three the ``mpm montecarlo`` command offers.

Why pin BLAS.  Each run is a chain of small least-squares problems; with
OpenBLAS's default of one thread per core in every worker, K workers on K cores
oversubscribe the machine and run many times slower.  The variables must be in a
worker's environment before it loads numpy, so the pool uses the "spawn" start
method and the parent's environment holds ``OMP_NUM_THREADS =
OPENBLAS_NUM_THREADS = MKL_NUM_THREADS = 1`` while the pool lives (workers start
lazily, on submission); the previous values come back when it closes.  Dask's
nanny sets the same variables in its workers by default
(``distributed.nanny.pre-spawn-environ``).  In this process, where numpy may
already be loaded, :func:`single_blas_thread_here` limits the loaded BLAS
libraries through ``threadpoolctl``.

Why set glibc's malloc thresholds.  A run allocates and frees numpy temporaries
of a few MB (the whitened Gram and its Cholesky factor at every evaluation of
the marginal likelihood).  With glibc's default dynamic thresholds the heap top
is trimmed and regrown, so fresh pages fault in again and again; with
``MALLOC_TRIM_THRESHOLD_ = 65536`` (Dask's nanny default) every such array is
its own ``mmap``.  Workers this module starts get ``WORKER_MALLOC`` (``mmap``
only above 32 MB, trim only above 64 MB free), which was faster than both (the
figures are in CHANGELOG.md).  Glibc reads the variables when a process starts,
so they are set like the BLAS ones; other C libraries ignore them.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import AbstractContextManager, contextmanager

from ..errors import ScenarioError

__all__ = [
    "BLAS_VARIABLES",
    "QUIET_DASK",
    "WORKER_MALLOC",
    "cluster_environ",
    "open_executor",
    "pinned_blas",
    "single_blas_thread_here",
    "watch_parent",
    "worker_environ",
]

BLAS_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
# glibc malloc tunables for worker processes (see the module doc)
WORKER_MALLOC = {"MALLOC_MMAP_THRESHOLD_": str(32 << 20), "MALLOC_TRIM_THRESHOLD_": str(64 << 20)}


@contextmanager
def _environ(values: dict[str, str]) -> Iterator[None]:
    """``os.environ`` updated with ``values`` for the duration, then restored *exactly*.

    Exactly: a Dask nanny writes its ``pre-spawn-environ`` into the environment of
    the process that runs it (a ``LocalCluster``'s nannies run in ours), and those
    values must not outlive the cluster.
    """
    old = dict(os.environ)
    os.environ.update(values)
    try:
        yield
    finally:
        for k in set(os.environ) - set(old):
            del os.environ[k]
        os.environ.update(old)


def pinned_blas() -> AbstractContextManager[None]:
    """Set the BLAS thread variables to 1 in ``os.environ`` for the duration (children inherit them)."""
    return _environ(dict.fromkeys(BLAS_VARIABLES, "1"))


def worker_environ() -> AbstractContextManager[None]:
    """``os.environ`` for starting worker processes: one BLAS thread, ``WORKER_MALLOC`` (restored after)."""
    return _environ({**dict.fromkeys(BLAS_VARIABLES, "1"), **WORKER_MALLOC})


@contextmanager
def single_blas_thread_here() -> Iterator[None]:
    """One BLAS thread in *this* process for the duration (runs without an executor).

    Sets the variables (for libraries loaded later) and limits the BLAS libraries
    already loaded (``threadpoolctl``: OpenBLAS, MKL, BLIS on any platform), so an
    in-process study computes bit for bit what a pinned worker computes (the
    thread count changes the last bits of a least-squares solve).  Both are
    restored afterwards.
    """
    from threadpoolctl import threadpool_limits

    with pinned_blas(), threadpool_limits(limits=1, user_api="blas"):
        yield


PARENT_POLL_SECONDS = 0.5


def _exit_when_orphaned(parent: int, poll: float) -> None:
    while True:
        time.sleep(poll)
        if os.getppid() != parent:
            os._exit(1)  # no cleanup: the parent that wanted the results is gone


def watch_parent(parent: int, poll: float = PARENT_POLL_SECONDS) -> None:
    """In a worker: exit as soon as the process ``parent`` is no longer this process's parent.

    A pool worker otherwise outlives a parent killed with SIGKILL (it blocks reading its
    task queue forever), keeping the caller's pipes open and, through its inherited file
    descriptor, multiprocessing's resource tracker alive too.  A daemon thread polls
    ``os.getppid()``, which changes when the parent dies (the orphan is re-parented);
    this works on every POSIX system, unlike Linux's ``PR_SET_PDEATHSIG``, which also
    fires when the *thread* that started the worker ends.  The pool's initializer.
    """
    if os.getppid() != parent:
        os._exit(1)
    threading.Thread(target=_exit_when_orphaned, args=(parent, poll), daemon=True, name="mpm-parent").start()


# Dask settings for a LocalCluster.  A run is a fraction of a second of Python-heavy work holding the
# GIL; every wake-up of a worker's event loop (the tick monitor, the stack-sampling profiler, the
# memory and system monitors) has to take the GIL from it, and on a fully loaded machine the waking
# thread waits for a core, so the compute stalls.  The nanny's malloc setting is replaced by
# WORKER_MALLOC (module doc).  Figures in CHANGELOG.md; benchmarks/montecarlo.py measures them.
QUIET_DASK = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "2s",
    "distributed.scheduler.work-stealing": False,
    # the nanny's default MALLOC_TRIM_THRESHOLD_ = 65536 slows a run (module doc)
    **{f"distributed.nanny.pre-spawn-environ.{k}": v for k, v in WORKER_MALLOC.items()},
}


def cluster_environ() -> dict[str, str]:
    """Environment variables for the ``dask scheduler`` and ``dask worker`` processes of a cluster you run.

    One BLAS thread and ``WORKER_MALLOC`` for the workers, and ``QUIET_DASK`` as
    Dask reads configuration from the environment (``DASK_`` variables, ``__`` for
    nesting); the nanny's ``pre-spawn-environ`` is one dict literal, since Dask
    lower-cases the names of such variables and the malloc names are upper case.
    ``work-stealing`` is read by the scheduler, the rest by the workers and
    nannies, so both get the same set.
    """
    env = {**dict.fromkeys(BLAS_VARIABLES, "1"), **WORKER_MALLOC}
    spawn = "distributed.nanny.pre-spawn-environ."
    for key, value in QUIET_DASK.items():
        if not key.startswith(spawn):
            env["DASK_" + key.upper().replace(".", "__").replace("-", "_")] = str(value)
    env["DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON"] = repr(
        {k[len(spawn) :]: v for k, v in QUIET_DASK.items() if k.startswith(spawn)}
    )
    return env


def _dask():
    try:
        import distributed
    except ImportError:
        raise ScenarioError(
            "Dask is not installed; install the extra: pip install 'mpm-testbed[dask]'"
        ) from None
    return distributed


@contextmanager
def open_executor(
    workers: int | None = None, *, scheduler: str | None = None, local_cluster: bool = False
) -> Iterator[Executor | None]:
    """The executor of a study, closed on exit.

    Parameters
    ----------
    workers : int, optional
        Worker processes (default: the CPU count).  0 runs in this process (no executor).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``): runs go to its workers
        through ``Client.get_executor()``.  The workers must import this package and
        read the scenario file at the same path.
    local_cluster : bool
        Start a Dask ``LocalCluster`` of ``workers`` processes, one thread each, with
        the settings of ``QUIET_DASK`` (profiler off, slow monitors, no work stealing).

    Yields
    ------
    concurrent.futures.Executor or None

    Raises
    ------
    ScenarioError
        Bad ``workers``, both Dask options, or Dask missing.
    """
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 0):
        raise ScenarioError(f"workers = {workers!r}; give a whole number >= 0 (0: run in this process)")
    if scheduler is not None and local_cluster:
        raise ScenarioError("give either --scheduler ADDRESS or --local-cluster, not both")
    n = workers if workers is not None else (os.cpu_count() or 1)
    if scheduler is not None or local_cluster:
        distributed = _dask()
        if local_cluster:
            import dask

            with (
                worker_environ(),
                dask.config.set(QUIET_DASK),
                distributed.LocalCluster(
                    n_workers=max(n, 1),
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                ) as cluster,
                distributed.Client(cluster) as client,
            ):
                yield client.get_executor(pure=False)
        else:
            try:
                client = distributed.Client(scheduler, timeout=30)
            except (OSError, ValueError, TimeoutError) as exc:
                raise ScenarioError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
            with client:
                yield client.get_executor(pure=False)
        return
    if n == 0:
        with single_blas_thread_here():
            yield None
        return
    with worker_environ():
        pool = ProcessPoolExecutor(
            max_workers=n,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=watch_parent,
            initargs=(os.getpid(),),
        )
        try:
            yield pool
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
