"""`gcs sweep` on dask.distributed: a LocalCluster on this machine by default, or an
existing cluster (`--scheduler tcp://HOST:8786`, whose workers have this package).

Each run is one task, gcs.sim.sweep.run_one over a RunSpec that carries its mission's text.
Rows are appended to runs.csv as runs finish, in the order they finish, and flushed, so
an interrupted sweep keeps what it did. A sweep into a folder that already has a runs.csv
skips the runs that are in it and succeeded, and runs again the ones that failed. A run
that fails, whether by an error of its own or by a worker that died under it, is a row
with the error. It never stops the sweep.
"""

from __future__ import annotations

import csv
import logging
import sys
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path

from gcs.errors import GcsError
from gcs.sim import sweep


def run_task(spec: sweep.RunSpec) -> dict:
    """run_one, with any exception (not only a GcsError) turned into the run's error row."""
    try:
        return sweep.run_one(spec)
    except Exception as e:                       # a bug in one run must not lose the other rows
        return sweep.base_row(spec, f"{type(e).__name__}: {e}")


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
            futures = client.map(run_task, todo, pure=False)
            spec_of = {fut.key: spec for fut, spec in zip(futures, todo)}
            for done, fut in enumerate(as_completed(futures), 1):
                try:
                    row = fut.result()
                except Exception as e:           # the worker died (KilledWorker) or the task was lost
                    row = sweep.base_row(spec_of[fut.key], f"{type(e).__name__}: {e}")
                rows.append(row)
                writer.writerow(sweep.csv_row(row))
                f.flush()
                if on_row is not None:
                    on_row(row, done, len(todo))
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
