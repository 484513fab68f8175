"""The first run on a fresh clone: `make setup` in a new clone of this repository, then
the first `gcs plan` and the first `gcs sim` of the paper mission, timed; against the
baseline of the same commands in the same clone with an empty numba cache, which is what
a first run cost before the set-up compiled the kernels. Asserts nothing.

    .venv/bin/python benchmarks/first_run.py            # clone, set up, measure (minutes)
    .venv/bin/python benchmarks/first_run.py --here     # this checkout, warm only (smoke)

Targets (issue: fast first run): first plan under 2 s, first sim under 3 s.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = (("gcs plan", ["plan", "missions/paper.json"]), ("gcs sim", ["sim", "missions/paper.json"]))


def timed(cmd: list[str], cwd: Path, env: dict | None = None) -> float:
    t0 = time.perf_counter()
    out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed: {out.stderr.strip()[-300:]}")
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--here", action="store_true", help="time this checkout's warm commands only (a smoke run)")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if a.here:
            clone, setup_s = ROOT, None
        else:
            clone = Path(tmp) / "clone"
            subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
            setup_s = timed(["make", "setup"], clone)
        gcs = str(clone / ".venv" / "bin" / "gcs") if (clone / ".venv").exists() else sys.executable
        pre = [gcs] if gcs != sys.executable else [sys.executable, "-m", "gcs"]
        print(f"## first run {'in this checkout (warm only)' if a.here else 'from a fresh clone'}")
        if setup_s is not None:
            print(f"make setup: {setup_s:.1f} s (venv, packages from uv's cache, bytecode, kernels compiled)")
        print(f"{'command':<10} {'first run s':>12} {'no kernel cache s':>18} {'ratio':>7}")
        for name, args in COMMANDS:
            first = timed(pre + args, clone)
            if a.here:
                print(f"{name:<10} {first:>12.2f} {'-':>18} {'-':>7}")
                continue
            cold_env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / f"cold-{name.split()[1]}"))
            cold = timed(pre + args, clone, cold_env)
            print(f"{name:<10} {first:>12.2f} {cold:>18.2f} {cold / first:>7.1f}")
        print("(targets: first gcs plan under 2 s, first gcs sim under 3 s)")


if __name__ == "__main__":
    main()
