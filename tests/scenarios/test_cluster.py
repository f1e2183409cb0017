"""A Dask cluster as on real machines: ``dask scheduler`` and two ``dask worker`` processes on loopback.

``mpm montecarlo --scheduler ADDRESS`` must give the records of the local process pool, and
a worker killed mid-study (SIGKILL of its process group: nanny and worker, a lost machine)
must cost only its runs, which the scheduler gives to the other worker.  Every process the
fixture starts runs in its own session and is killed with its group when the module ends.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mpm_testbed.scenarios.cli import main
from mpm_testbed.scenarios.montecarlo.executors import BLAS_VARIABLES, WORKER_MALLOC, cluster_environ
from mpm_testbed.scenarios.montecarlo.record import RunRecord
from mpm_testbed.scenarios.montecarlo.study import strip_timings

distributed = pytest.importorskip("distributed")

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
SMALL = str(Path(__file__).parents[1] / "data" / "mc_small.toml")
RUNS = 10
START_SECONDS = 90  # a loaded 2-core machine starts a Python process with Dask in several seconds


def _dask_cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "dask", *args]


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    proc.wait(timeout=30)


class Cluster:
    """A scheduler and named workers, each process the leader of its own process group."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.file = tmp / "scheduler.json"
        self.env = {**os.environ, **cluster_environ()}
        self.procs: list[subprocess.Popen] = []
        self.workers: dict[str, subprocess.Popen] = {}

    def _start(self, cmd: list[str], log: str) -> subprocess.Popen:
        with open(self.tmp / log, "wb") as fh:
            proc = subprocess.Popen(
                cmd, cwd=self.tmp, env=self.env, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True
            )
        self.procs.append(proc)
        return proc

    def start(self, workers: int) -> str:
        self._start(
            _dask_cli(
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(self.file),
            ),
            "scheduler.log",
        )
        deadline = time.monotonic() + START_SECONDS
        while not self.file.exists() or not self.file.read_text().strip():
            if time.monotonic() > deadline or self.procs[0].poll() is not None:
                raise RuntimeError(f"no scheduler: {(self.tmp / 'scheduler.log').read_text()[-2000:]}")
            time.sleep(0.1)
        self.address = json.loads(self.file.read_text())["address"]
        assert self.address.startswith("tcp://127.0.0.1:")
        for k in range(workers):
            name = f"w{k}"
            cmd = ["worker", "--scheduler-file", str(self.file), "--host", "127.0.0.1", "--name", name]
            cmd += ["--nthreads", "1", "--nworkers", "1", "--no-dashboard"]
            self.workers[name] = self._start(_dask_cli(*cmd), f"{name}.log")
        with self.client() as c:
            c.wait_for_workers(workers, timeout=START_SECONDS)
        return self.address

    def client(self):
        return distributed.Client(self.address, timeout=START_SECONDS)

    def stop(self) -> None:
        for proc in reversed(self.procs):
            _stop(proc)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    cl = Cluster(tmp_path_factory.mktemp("dask"))
    try:
        cl.start(2)
        yield cl
    finally:
        cl.stop()


@pytest.fixture(scope="module")
def pool_records(tmp_path_factory):
    out = tmp_path_factory.mktemp("pool")
    assert (
        main(["montecarlo", SMALL, "--runs", str(RUNS), "--workers", "2", "--out", str(out), "--no-progress"])
        == 0
    )
    return _records(out)


def _records(out: Path) -> dict[int, dict]:
    lines = (Path(out) / "records" / "mc_small.varx.jsonl").read_text().splitlines()
    recs = [RunRecord.from_json(json.loads(x)) for x in lines[1:]]
    return {r.run: strip_timings(r) for r in recs}


def test_workers_run_with_one_blas_thread_and_the_malloc_settings(cluster):
    want = {**dict.fromkeys(BLAS_VARIABLES, "1"), **WORKER_MALLOC}
    with cluster.client() as c:
        seen = c.run(lambda: {k: os.environ.get(k) for k in want})
        stealing = c.run_on_scheduler(
            lambda: __import__("dask").config.get("distributed.scheduler.work-stealing")
        )
    assert len(seen) == 2 and all(v == want for v in seen.values())
    assert stealing is False


def test_scheduler_gives_the_records_of_the_process_pool(cluster, pool_records, tmp_path):
    runs = 6
    rc = main(
        ["montecarlo", SMALL, "--runs", str(runs), "--scheduler", cluster.address, "--out", str(tmp_path)]
    )
    assert rc == 0
    got = _records(tmp_path)
    assert sorted(got) == list(range(runs))
    assert [got[k] for k in range(runs)] == [pool_records[k] for k in range(runs)]
    assert all(r["error"] is None for r in got.values())


def test_a_worker_killed_mid_study_costs_only_its_runs(cluster, pool_records, tmp_path):
    cmd = [sys.executable, "-m", "mpm_testbed.scenarios.cli", "montecarlo", SMALL, "--runs", str(RUNS)]
    cmd += ["--scheduler", cluster.address, "--out", str(tmp_path), "--no-progress"]
    study = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True
    )
    try:
        rec_file = tmp_path / "records" / "mc_small.varx.jsonl"
        victim, busy = None, []
        with cluster.client() as c:
            deadline = time.monotonic() + START_SECONDS
            while victim is None and time.monotonic() < deadline and study.poll() is None:
                written = len(rec_file.read_text().splitlines()) - 1 if rec_file.exists() else 0
                if written >= 1:  # the study is under way: kill a worker that holds a run
                    names = {a: w["name"] for a, w in c.scheduler_info()["workers"].items()}
                    for addr, tasks in c.processing().items():
                        if tasks and names.get(addr) in cluster.workers:
                            victim, busy = names[addr], list(tasks)
                            break
                time.sleep(0.02)
            assert victim is not None, "no worker was running a run while the study was under way"
            os.killpg(cluster.workers[victim].pid, signal.SIGKILL)
            cluster.workers[victim].wait(timeout=30)
            written_at_kill = len(rec_file.read_text().splitlines()) - 1
            out, _ = study.communicate(timeout=300)
            left = [w["name"] for w in c.scheduler_info()["workers"].values()]
    finally:
        _stop(study)
    assert study.returncode == 0, out.decode(errors="replace")[-2000:]
    assert busy and written_at_kill < RUNS  # killed mid-study, holding at least one run
    assert left == [n for n in cluster.workers if n != victim]
    got = _records(tmp_path)
    assert len(rec_file.read_text().splitlines()) == RUNS + 1  # header + every run exactly once
    assert sorted(got) == list(range(RUNS))  # the killed worker's runs rescheduled
    assert [got[k] for k in range(RUNS)] == [pool_records[k] for k in range(RUNS)]
    assert all(r["error"] is None for r in got.values())
