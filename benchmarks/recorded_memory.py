"""Peak memory of ``mpm diagnose`` on a large recorded CSV against the bytes of the columns it uses.

Writes a ROWS x 40-column CSV (the seven columns of a simulated Table 8 record among 33 unused
ones, a text tag among them), runs ``mpm diagnose`` on it in a fresh subprocess and prints its peak
resident memory (``resource.getrusage(RUSAGE_CHILDREN).ru_maxrss``), the same for a subprocess
that only imports the package (the interpreter's own share), and both against the used columns'
bytes (rows x 7 x 8).  Goal: peak <= 10x the used columns' bytes.

    python benchmarks/recorded_memory.py [--rows 500000] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def write_csv(path: Path, rows: int) -> int:
    from mpm_testbed.scenarios.run import simulate_record
    from mpm_testbed.scenarios.schema import load_scenario

    scn = load_scenario(ROOT / "scenarios/paper/table8.toml")
    from dataclasses import replace

    rec = simulate_record(replace(scn, samples=rows))
    used = np.column_stack([np.arange(rows, dtype=float), rec.r, rec.u, rec.y])
    rng = np.random.default_rng(0)
    names = ["time", "r_yT", "r_yB", "u_R", "u_S", "y_yT", "y_yB"]
    extra = [f"tag{k:02d}" for k in range(33)]
    with open(path, "w") as fh:
        fh.write(",".join(["Tag", *names[:4], *extra[:16], *names[4:], *extra[16:32]]) + "\n")
        block = 50_000
        for a in range(0, rows, block):
            noise = rng.standard_normal((min(block, rows - a), 32))
            u = used[a : a + block]
            for k in range(u.shape[0]):
                fh.write(
                    "FIC-101,"
                    + ",".join(f"{v:.10g}" for v in u[k, :4])
                    + ","
                    + ",".join(f"{v:.6g}" for v in noise[k, :16])
                    + ","
                    + ",".join(f"{v:.10g}" for v in u[k, 4:])
                    + ","
                    + ",".join(f"{v:.6g}" for v in noise[k, 16:])
                    + "\n"
                )
    return used.nbytes


def peak_rss(cmd: list[str]) -> tuple[int, float, int]:
    """(peak RSS in bytes, seconds, exit code) of ``cmd`` run as a fresh child of a fresh helper."""
    helper = (
        "import resource, subprocess, sys, time; t = time.perf_counter();"
        " rc = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL).returncode;"
        " print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, time.perf_counter() - t, rc)"
    )
    out = subprocess.run([sys.executable, "-c", helper, *cmd], capture_output=True, text=True, check=True)
    kb, sec, rc = out.stdout.split()
    return int(kb) * 1024, float(sec), int(rc)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=500_000)
    ap.add_argument("--keep", metavar="DIR", help="keep the CSV in DIR")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(args.keep or tmp)
        csv = d / "big.csv"
        t = time.perf_counter()
        used_bytes = write_csv(csv, args.rows)
        print(
            f"wrote {csv.stat().st_size / 1e6:.1f} MB ({args.rows} rows x 40 columns)"
            f" in {time.perf_counter() - t:.1f} s"
        )
        base, _, _ = peak_rss(
            [sys.executable, "-c", "import mpm_testbed.scenarios.recorded.diagnosis, mpm_testbed.identify"]
        )
        model = ROOT / "scenarios/wood_berry_model.toml"
        rss, sec, rc = peak_rss(
            [sys.executable, "-m", "mpm_testbed", "diagnose", "--data", str(csv), "--model", str(model)]
        )
        mb = 1 / 2**20
        print(f"used columns: 7 x {args.rows} float64 = {used_bytes * mb:.1f} MiB")
        print(
            f"peak RSS of mpm diagnose: {rss * mb:.1f} MiB = {rss / used_bytes:.1f}x the used columns"
            f" (exit {rc}, {sec:.1f} s)"
        )
        print(
            f"peak RSS of the imports alone: {base * mb:.1f} MiB; above it:"
            f" {(rss - base) * mb:.1f} MiB = {(rss - base) / used_bytes:.1f}x"
        )
        print(
            f"file size: {csv.stat().st_size * mb:.1f} MiB; peak = {rss / csv.stat().st_size:.2f}x the file"
        )


if __name__ == "__main__":
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    main()
