"""`gcs sweep`'s throughput: runs per minute of the plain serial loop (gcs.sim.sweep.run in
this process, one run after the other: the baseline), of the local process pool it used
before, of Dask on a LocalCluster (gcs.sim.sweep_dask, what `gcs sweep` runs on; its
start-up counted), and of Dask on a cluster started by hand (`dask scheduler` and two
`dask worker` processes on loopback, as a user would start one; the sweep's own wall
time, the cluster's start-up printed beside it), over the same grid in the same command.
Asserts nothing.

    .venv/bin/python benchmarks/sweep.py [--missions missions/scenarios] [--seeds 2] [--workers 2]
                                         [--runs 300] [--no-hand-cluster]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from gcs.sim import sweep, sweep_dask  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--missions", nargs="+", default=[str(ROOT / "missions" / "scenarios")])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--runs", type=int, default=None, help="this many runs: the grid's seeds extended as needed")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=None, help="cut every run to S seconds (smoke runs)")
    ap.add_argument("--no-hand-cluster", action="store_true", help="skip the hand-started scheduler's rows")
    a = ap.parse_args()
    specs = sweep.grid(a.missions, a.seeds, ("improved",), duration_s=a.duration)
    if a.runs is not None:                            # more seeds of every mission, then cut to the count
        per = -(-a.runs // max(1, len(specs) // a.seeds))
        specs = sweep.grid(a.missions, max(per, 1), ("improved",), duration_s=a.duration)[:a.runs]
    sweep.run_one(specs[0])                           # the kernels loaded once before any timing
    print(f"## gcs sweep: {len(specs)} runs, improved, PX4-like vehicle, {a.workers} workers")
    print(f"{'executor':<48} {'wall s':>8} {'runs/min':>9} {'x serial':>9} {'/ pool':>7} {'errors':>7}")
    rates: dict[str, float] = {}

    def row(name: str, go: Callable[[], list[dict]], key: str = "") -> None:
        t0 = time.perf_counter()
        rows = go()
        wall = time.perf_counter() - t0
        rate = 60.0 * len(rows) / wall
        rates.setdefault("serial", rate)
        if key:
            rates[key] = rate
        pool = f"{rates['pool'] / rate:>7.2f}" if "pool" in rates and key != "pool" else f"{'':>7}"   # wall / pool's
        print(f"{name:<48} {wall:>8.1f} {rate:>9.1f} {rate / rates['serial']:>9.2f} {pool}"
              f" {sum(1 for r in rows if r['error']):>7}", flush=True)

    row("serial loop (baseline)", lambda: sweep.run(specs, workers=1))
    row(f"process pool, {a.workers} processes", lambda: sweep.run(specs, workers=a.workers), key="pool")
    row(f"Dask LocalCluster, {a.workers} workers, start-up in", lambda: _dask(specs, a.workers, None))
    if not a.no_hand_cluster:
        with _hand_cluster(a.workers) as (address, start_s):
            row(f"Dask, hand-started cluster ({a.workers} workers)", lambda: _dask(specs, a.workers, address))
            print(f"  (the hand-started cluster took {start_s:.1f} s to start, not counted above:"
                  " a user starts it once for many sweeps)")
    print("(/ pool: this row's wall time over the process pool's; the bar for Dask is 1.2)")


def _dask(specs: list, workers: int, scheduler: str | None) -> list[dict]:
    with tempfile.TemporaryDirectory() as tmp:
        rows, _ = sweep_dask.run(specs, Path(tmp) / "runs.csv", scheduler=scheduler, workers=workers)
    return rows


@contextmanager
def _hand_cluster(workers: int) -> Iterator[tuple[str, float]]:
    """`dask scheduler` on a loopback ephemeral port and `workers` `dask worker` processes
    (one thread each), as a user starts them; (its address, the seconds until every worker
    had joined). Stopped on the way out."""
    dask = str(Path(sys.executable).with_name("dask"))
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        info = Path(tmp) / "scheduler.json"
        quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                   "--scheduler-file", str(info)], **quiet)]
        try:
            procs += [subprocess.Popen([dask, "worker", "--scheduler-file", str(info), "--nthreads", "1",
                                        "--no-dashboard", "--host", "127.0.0.1"], **quiet)
                      for _ in range(workers)]
            address = _wait_for_workers(info, workers)
            yield address, time.perf_counter() - t0
        finally:
            _stop(procs, info)


def _stop(procs: list[subprocess.Popen], info: Path) -> None:
    """Stop the hand-started cluster: the scheduler shuts its workers down (a SIGTERM to a
    `dask worker` took some 9 s to end it), then whatever is left is terminated."""
    from distributed import Client

    try:
        with Client(json.loads(info.read_text())["address"], timeout="2s") as c:
            c.shutdown()
    except Exception:                   # not started, or gone: the processes are stopped below
        pass
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()


def _wait_for_workers(info: Path, workers: int, timeout_s: float = 60.0) -> str:
    from distributed import Client

    deadline = time.monotonic() + timeout_s
    while not info.exists() or not info.read_text().strip():
        if time.monotonic() > deadline:
            raise SystemExit("benchmarks/sweep.py: dask scheduler did not start")
        time.sleep(0.05)
    address = json.loads(info.read_text())["address"]
    with Client(address, timeout="10s") as c:
        c.wait_for_workers(workers, timeout=timeout_s)
    return address


if __name__ == "__main__":
    main()
