"""`gcs sweep` on dask.distributed: a LocalCluster on this machine by default, or an
existing cluster (`--scheduler tcp://HOST:8786`, whose workers have this package).

A task is a batch of runs (gcs.sim.sweep.run_one over RunSpecs that carry their missions'
text), a few seconds of work: one task per run paid the scheduler's round trip per run
(a run lasts about 0.1-1 s), and a sweep of a few hundred runs lost to the process pool.
Every worker loads the compiled kernels when it starts (WarmKernels), not inside the
first task, so no task waits on it. Rows are appended to runs.csv as their batch
finishes, in the order batches finish, and flushed, so an interrupted sweep keeps what
it did. A sweep into a folder that already has a runs.csv
skips the runs that are in it and succeeded, and runs again the ones that failed. A run
that fails, whether by an error of its own or by a worker that died under it, is a row
with the error. It never stops the sweep.
"""

from __future__ import annotations

import csv
import logging
import math
import sys
from collections.abc import Callable, Sequence
from contextlib import ExitStack
from pathlib import Path

from gcs.errors import GcsError
from gcs.sim import sweep

BATCH_TASKS_PER_WORKER = 6   # batches per worker: few enough to amortise a task's round trip,
                             # enough that the last batch does not leave the other workers idle long
BATCH_MAX_RUNS = 8           # a batch of at most this many runs (a few seconds: rows keep streaming, and
                             # the last batches leave a worker idle for no longer than that)


def run_task(spec: sweep.RunSpec) -> dict:
    """run_one, with any exception (not only a GcsError) turned into the run's error row."""
    try:
        return sweep.run_one(spec)
    except Exception as e:                       # a bug in one run must not lose the other rows
        return sweep.base_row(spec, f"{type(e).__name__}: {e}")


def run_batch(specs: Sequence[sweep.RunSpec]) -> list[dict]:
    """run_task over a batch, rows in the batch's order."""
    return [run_task(s) for s in specs]


def batches(specs: Sequence[sweep.RunSpec], workers: int) -> list[list[sweep.RunSpec]]:
    """specs cut into consecutive batches: about BATCH_TASKS_PER_WORKER per worker, none
    longer than BATCH_MAX_RUNS runs, every spec in exactly one."""
    size = max(1, min(BATCH_MAX_RUNS, math.ceil(len(specs) / (BATCH_TASKS_PER_WORKER * max(1, workers)))))
    return [list(specs[i:i + size]) for i in range(0, len(specs), size)]


M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3      # glibc's mallopt parameters (malloc.h)
MALLOC_TRIM_BYTES, MALLOC_MMAP_BYTES = 64 << 20, 32 << 20


def keep_freed_memory() -> bool:
    """Let this process's malloc keep freed memory for reuse (glibc only; False elsewhere).

    Why: dask's nanny starts every worker with MALLOC_TRIM_THRESHOLD_=65536, which also
    fixes glibc's mmap threshold at 128 KB, so every array of a simulation's size is mapped
    and unmapped afresh, page faults and all. A run took 12 % longer in a worker than in the
    process pool's children for that alone (benchmarks/sweep.py). The thresholds set here
    are glibc's own dynamic ceilings, which a process that started without the variable
    reaches by itself."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        return bool(libc.mallopt(M_MMAP_THRESHOLD, MALLOC_MMAP_BYTES)) and bool(
            libc.mallopt(M_TRIM_THRESHOLD, MALLOC_TRIM_BYTES))
    except (OSError, AttributeError):       # not glibc: its allocator, as it is
        return False


def warm_plugin():
    """A distributed WorkerPlugin: each worker, as it joins (a later one too), keeps freed
    memory for reuse (keep_freed_memory) and loads the compiled kernels from numba's disk
    cache, before it takes a task."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class WarmKernels(WorkerPlugin):
        name = "gcs-warm-kernels"
        idempotent = True                # registered again by the next sweep on the same cluster: a no-op

        def setup(self, worker) -> None:
            from gcs.sim import warm

            keep_freed_memory()
            warm()

    return WarmKernels()


def _client(stack: ExitStack, scheduler: str | None, workers: int):
    """A distributed.Client: on a LocalCluster of `workers` single-threaded processes
    (the kernels hold the GIL), or on the scheduler named."""
    from distributed import Client, LocalCluster

    if scheduler is None:
        cluster = stack.enter_context(LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                   dashboard_address=None, silence_logs=logging.ERROR))
        return stack.enter_context(Client(cluster))
    try:
        return stack.enter_context(Client(scheduler, timeout="5s"))
    except (OSError, TimeoutError) as e:
        raise GcsError(f"--scheduler {scheduler}: cannot connect ({e})") from None


def run(specs: list[sweep.RunSpec], out_csv: Path, scheduler: str | None = None, workers: int = 2,
        on_row: Callable[[dict, int, int], None] | None = None) -> tuple[list[dict], int]:
    """Every spec's row (those already in out_csv first, then the new ones as they finish);
    and how many were skipped because out_csv had them. on_row(row, done, total) after each."""
    from distributed import as_completed

    kept = [r for r in sweep.read_csv(out_csv) if not r["error"]]     # other sweeps' rows too: they stay
    have = {sweep.row_key(r) for r in kept}
    todo = [s for s in specs if s.key not in have]
    wanted = {s.key for s in specs}
    rows = [r for r in kept if sweep.row_key(r) in wanted]
    skipped = len(specs) - len(todo)
    with open(out_csv, "w", newline="") as f:      # the kept rows; a failed run's row goes (it runs again)
        writer = csv.DictWriter(f, fieldnames=sweep.ROW_FIELDS)
        writer.writeheader()
        for r in kept:
            writer.writerow(sweep.csv_row(r))
        f.flush()
        if not todo:
            return rows, skipped
        with ExitStack() as stack:
            client = _client(stack, scheduler, workers)
            client.register_plugin(warm_plugin())
            n_workers = len(client.scheduler_info()["workers"]) or workers
            cut = batches(todo, n_workers)
            futures = client.map(run_batch, cut, pure=False)
            batch_of = {fut.key: b for fut, b in zip(futures, cut, strict=True)}
            done = 0
            for fut in as_completed(futures):
                try:
                    got = fut.result()
                except Exception as e:           # the worker died (KilledWorker) or the task was lost
                    got = [sweep.base_row(s, f"{type(e).__name__}: {e}") for s in batch_of[fut.key]]
                for row in got:
                    done += 1
                    rows.append(row)
                    writer.writerow(sweep.csv_row(row))
                    if on_row is not None:
                        on_row(row, done, len(todo))
                f.flush()
    return rows, skipped


def progress_printer(json_out: bool) -> tuple[Callable[[dict, int, int], None], Callable[[], None]]:
    """(on_row, close): a rich progress bar on a terminal, one line per run otherwise
    (a CI log); nothing on stdout, which --json keeps for the summary."""
    if sys.stderr.isatty() and not json_out:
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

        bar = Progress("[progress.description]{task.description}", BarColumn(), MofNCompleteColumn(),
                       TimeRemainingColumn(), console=Console(stderr=True))
        bar.start()
        task = bar.add_task("sweep", total=None)

        def on_row(row: dict, done: int, total: int) -> None:
            bar.update(task, completed=done, total=total,
                       description=f"{row['mission']} {row['method']} seed {row['seed']}")
        return on_row, bar.stop

    def line(row: dict, done: int, total: int) -> None:
        print(f"[{done}/{total}] {row['mission']} {row['method']} seed {row['seed']}: "
              + (f"error: {row['error']}" if row["error"] else f"{row['violations']} violations"),
              file=sys.stderr, flush=True)
    return line, lambda: None
