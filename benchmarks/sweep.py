"""`gcs sweep`'s throughput: runs per minute of the plain serial loop (gcs.sim.sweep.run in
this process, one run after the other: the baseline), of the local process pool it used
before, and of Dask on a LocalCluster (gcs.sim.sweep_dask, what `gcs sweep` runs on; its
start-up counted), over the same grid in the same command. Asserts nothing.

    .venv/bin/python benchmarks/sweep.py [--missions missions/scenarios] [--seeds 2] [--workers 2]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from gcs.sim import sweep, sweep_dask  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--missions", nargs="+", default=[str(ROOT / "missions" / "scenarios")])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=None, help="cut every run to S seconds (smoke runs)")
    a = ap.parse_args()
    specs = sweep.grid(a.missions, a.seeds, ("improved",), duration_s=a.duration)
    sweep.run_one(specs[0])                           # the kernels loaded once before any timing
    print(f"## gcs sweep: {len(specs)} runs ({a.seeds} seeds), improved, PX4-like vehicle, {a.workers} workers")
    print(f"{'executor':<34} {'wall s':>8} {'runs/min':>9} {'x serial':>9} {'errors':>7}")
    base = None
    for name, go in (("serial loop (baseline)", lambda: sweep.run(specs, workers=1)),
                     (f"process pool, {a.workers} processes", lambda: sweep.run(specs, workers=a.workers)),
                     (f"Dask LocalCluster, {a.workers} workers", lambda: _dask(specs, a.workers))):
        t0 = time.perf_counter()
        rows = go()
        wall = time.perf_counter() - t0
        rate = 60.0 * len(rows) / wall
        base = base or rate
        print(f"{name:<34} {wall:>8.1f} {rate:>9.1f} {rate / base:>9.2f} {sum(1 for r in rows if r['error']):>7}")
    print("(Dask's figure includes starting its cluster, about 2 s; each worker loads the compiled kernels once)")


def _dask(specs: list, workers: int) -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        rows, _ = sweep_dask.run(specs, Path(tmp) / "runs.csv", workers=workers)
    return rows


if __name__ == "__main__":
    main()
