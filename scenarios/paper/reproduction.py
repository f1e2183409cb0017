"""``mpm reproduce``: the paper's Tables 1–8 from one command."""

from __future__ import annotations

import json
import multiprocessing
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from itertools import chain, repeat
from pathlib import Path
from typing import Any

from ..report.files import atomic_write, write_json
from ..report.markdown import reproduction_markdown
from ..report.plots import have_matplotlib, plot_markov, plot_signals
from ..run import estimate_markov, run_scenario, simulate_record
from ..schema import load_scenario

__all__ = ["PAPER_DIR", "ReproduceResult", "paper_tables", "reproduce"]

PAPER_DIR = Path(__file__).parent
PAPER_METHOD = "subspace"


def paper_tables() -> dict[str, Any]:
    """The paper's Tables 1–8 and conclusions, as transcribed (``scenarios/paper/tables.json``)."""
    return json.loads((PAPER_DIR / "tables.json").read_text())


@dataclass(frozen=True)
class ReproduceResult:
    tables: dict[str, dict[str, Any]]
    all_match: bool
    paper_method_matches: int
    out_dir: Path
    elapsed: float


def _table(k: int, seed: int, method: str, b_rec, b_est: dict) -> dict[str, Any]:
    """Table ``k``'s JSON document: ``method`` and the paper's method on one record, shared baseline."""
    paper = paper_tables()
    key = str(k)
    scn = load_scenario(PAPER_DIR / f"table{k}.toml").with_overrides(seed=seed, method=method)
    res = run_scenario(scn, baseline=(b_rec, b_est[method]), record=b_rec if k == 1 else None)
    alt = run_scenario(scn, method=PAPER_METHOD, baseline=(b_rec, b_est[PAPER_METHOD]), record=res.record)
    want = paper["conclusions"][key]
    got, got_alt = res.diagnosis.conclusions(), alt.diagnosis.conclusions()
    doc = res.to_json()
    doc.update(
        table=k,
        title=paper["tables"][key]["title"],
        paper={p: paper["tables"][key][p] for p in ("eta", "sigma", "alpha", "beta")},
        paper_conclusions=want,
        matches_paper=_same(got, want),
        paper_method={
            "method": PAPER_METHOD,
            "conclusions": got_alt,
            "matches_paper": _same(got_alt, want),
            "channels": alt.to_json()["channels"],
        },
    )
    return doc


def _pool(workers: int):
    """A fork-based process pool on Linux (no re-import cost per worker); ``None`` means run serially."""
    if workers < 2 or not sys.platform.startswith("linux"):
        return None
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"))


def reproduce(
    out_dir: str | Path = "mpm-out",
    *,
    seed: int | None = None,
    method: str | None = None,
    progress: Callable[[str], None] = print,
    plots: bool = True,
    workers: int | None = None,
) -> ReproduceResult:
    """Run Tables 1–8 with one shared nominal baseline; write JSON, figures and a report.

    Each table is run with ``method`` (default: the scenario's, the kernel
    estimator) and also with the paper's subspace method on the same record.
    Tables 2–8 run on ``workers`` processes (default: up to 2, one per core);
    each table's result depends only on the seed, never on the scheduling.
    """
    t_start = time.perf_counter()
    out = Path(out_dir)
    base = load_scenario(PAPER_DIR / "table1.toml").with_overrides(seed=seed, method=method)
    seed, method = base.seed, base.method
    b_rec = simulate_record(base, seed, plant=base.model)
    b_est = {m: estimate_markov(base, b_rec, m) for m in dict.fromkeys((method, PAPER_METHOD))}
    workers = min(2, os.cpu_count() or 1) if workers is None else workers
    pool = _pool(workers)
    try:
        rest = range(2, 9)
        args = (repeat(seed), repeat(method), repeat(b_rec), repeat(b_est))
        later = pool.map(_table, rest, *args) if pool else map(_table, rest, *args)
        docs: dict[str, dict[str, Any]] = {}
        for doc in chain([_table(1, seed, method, b_rec, b_est)], later):
            k = doc["table"]
            write_json(out / f"table{k}.json", doc)
            docs[str(k)] = doc
            progress(
                f"[{k}/8] table{k}: {doc['title']}: verdicts "
                f"{'match' if doc['matches_paper'] else 'DO NOT match'} the paper ({method}); "
                f"paper's subspace method: {'match' if doc['paper_method']['matches_paper'] else 'no match'}"
            )
    finally:
        if pool:
            pool.shutdown(cancel_futures=True)
    if plots and have_matplotlib():
        plot_signals(b_rec, out / "fig2_signals.png")
        plot_markov(
            base.model.markov(base.lags),
            {f"identified ({m})": b_est[m].h for m in b_est},
            (base.model.input_names, base.model.output_names),
            out / "fig3_markov.png",
        )
    elapsed = time.perf_counter() - t_start
    n_paper_ok = sum(d["paper_method"]["matches_paper"] for d in docs.values())
    all_ok = all(d["matches_paper"] for d in docs.values())
    atomic_write(out / "report.md", reproduction_markdown(docs, method, seed, elapsed, n_paper_ok))
    return ReproduceResult(docs, all_ok, n_paper_ok, out, elapsed)


def _same(got: dict[str, list[str]], want: dict[str, list[str]]) -> bool:
    norm = lambda d: {c: sorted(v) for c, v in d.items() if v}  # noqa: E731
    return norm(got) == norm(want)
