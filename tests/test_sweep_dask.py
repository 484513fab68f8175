"""`gcs sweep` on dask.distributed: a LocalCluster runs the grid, rows stream into
runs.csv as runs finish, a rerun skips what is done (and runs a failed run again), a run
that fails is a row with its error and the sweep goes on."""

import csv
import json
import subprocess
import sys

import pytest

from gcs.sim import sweep, sweep_dask
from tests.conftest import ROOT

pytestmark = pytest.mark.timeout(300)
HEAD_ON = ROOT / "missions" / "scenarios" / "head_on.json"
DURATION_S = 12.0


def _specs(seeds: int) -> list[sweep.RunSpec]:
    return sweep.grid([str(HEAD_ON)], seeds, ("improved",), duration_s=DURATION_S)


def test_rows_stream_in_a_rerun_skips_them_and_a_broken_run_is_a_row(tmp_path):
    out = tmp_path / "runs.csv"
    broken = sweep.RunSpec(str(tmp_path / "broken.json"), 0, "improved", duration_s=DURATION_S,
                           mission_text='{"name": ')
    seen = []
    rows, skipped = sweep_dask.run(_specs(2) + [broken], out, workers=2, on_row=lambda r, d, t: seen.append((d, t)))
    assert skipped == 0 and sorted(seen) == [(1, 3), (2, 3), (3, 3)]
    errors = [r for r in rows if r["error"]]
    assert [r["mission"] for r in errors] == ["broken"] and "invalid JSON" in errors[0]["error"]
    # the same numbers as the plain loop in this process: a task is the pure run_one
    plain = {r["seed"]: r for r in sweep.run(_specs(2), workers=1)}
    for r in rows:
        if not r["error"]:
            assert r["follower_err_rms_whole_m"] == plain[r["seed"]]["follower_err_rms_whole_m"]
    with open(out) as f:
        assert len(list(csv.DictReader(f))) == 3              # every row, the failed one too
    # a rerun with one seed more: only it runs; the failed run is run again (and fails again)
    rows2, skipped2 = sweep_dask.run(_specs(3) + [broken], out, workers=1)
    assert skipped2 == 2 and len(rows2) == 4
    with open(out) as f:
        got = list(csv.DictReader(f))
    assert sorted((r["mission"], r["seed"]) for r in got) == [("broken", "0"), ("head_on", "0"), ("head_on", "1"),
                                                             ("head_on", "2")]
    assert sweep.read_csv(out)[0]["seed"] in (0, 1)           # read back as numbers


def test_any_exception_in_a_run_is_its_row_not_the_sweeps_end(monkeypatch):
    def boom(spec):
        raise ZeroDivisionError("a bug in one run")

    monkeypatch.setattr(sweep, "run_one", boom)
    row = sweep_dask.run_task(_specs(1)[0])
    assert row["error"] == "ZeroDivisionError: a bug in one run" and row["mission"] == "head_on"


def test_gcs_sweep_resumes_and_a_scheduler_that_is_not_there_is_one_line(tmp_path):
    out = tmp_path / "sw"
    cmd = [sys.executable, "-m", "gcs", "sweep", str(HEAD_ON), "--seeds", "1", "--duration", str(DURATION_S),
           "--out", str(out), "--json"]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=200)
    assert first.returncode == 0, first.stderr
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=200)
    assert again.returncode == 0 and "1 of 1 runs were already in" in again.stderr, again.stderr
    assert json.loads(again.stdout) == json.loads(first.stdout)
    gone = subprocess.run(cmd[:-1] + ["--scheduler", "tcp://127.0.0.1:9", "--seeds", "2"], capture_output=True,
                          text=True, timeout=120)
    assert gone.returncode == 2 and "Traceback" not in gone.stderr, gone.stderr
    line = gone.stderr.strip().splitlines()[-1]
    assert line.startswith("gcs: error: --scheduler tcp://127.0.0.1:9: cannot connect"), line


def test_batches_cut_the_runs_into_a_few_tasks_per_worker_each_run_in_one():
    specs = [sweep.RunSpec(str(HEAD_ON), s, "improved") for s in range(300)]
    cut = sweep_dask.batches(specs, 2)
    assert [s for b in cut for s in b] == specs                       # every run once, in order
    assert len(cut) == 38 and max(map(len, cut)) == 8                 # capped at BATCH_MAX_RUNS
    small = sweep_dask.batches(specs[:10], 2)
    assert len(small) == 10 and sweep_dask.batches([], 2) == []       # few runs: one a task, streaming per run
    mid = sweep_dask.batches(specs[:60], 2)
    assert len(mid) == 12 and {len(b) for b in mid} == {5}            # BATCH_TASKS_PER_WORKER a worker


def test_a_worker_has_the_kernels_loaded_before_its_first_task():
    """The plugin loads the compiled kernels as a worker joins: a task then finds them
    compiled (their dispatchers have a signature) without having run anything itself."""
    from distributed import Client, LocalCluster

    def loaded() -> bool:
        import sys

        kernel = sys.modules.get("gcs.sim._kernel")
        return kernel is not None and bool(kernel.run.signatures)

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        assert not any(client.run(loaded).values())
        client.register_plugin(sweep_dask.warm_plugin())
        assert all(client.run(loaded).values())
