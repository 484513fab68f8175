"""Where `gcs fly` spends its time: flies benchmarks/fly.py's mission (N stub vehicles in
formation) and samples the ground station with py-spy mid-flight, then prints the
functions with the largest share of the samples, inclusive and self. The baseline is
the flight's own total: every figure is a share of the same run's samples. Prints a
table; asserts nothing. docs/performance.md shows its output before and after.

    .venv/bin/python benchmarks/profile_fly.py [--vehicles 100] [--seconds 30] [--sample 12] [--top 25]

The sampling starts `--wait` seconds after launch (connection, preflight and the climb
take about 15 s at 100 vehicles) and lasts `--sample` seconds.
"""

from __future__ import annotations

import argparse
import collections
import json
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from fly import mission  # noqa: E402

IDLE = ("selectors.py", "threading.py", "concurrent/futures/thread.py", "TlogWriter._run")


def py_spy() -> str | None:
    found = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    return found if Path(found).exists() else None


def aggregate(raw: Path) -> tuple[int, collections.Counter, collections.Counter]:
    """(samples, inclusive, self) per function from py-spy's raw (collapsed) output, with
    line numbers dropped; stacks of threads waiting (the selector, idle workers) left out."""
    incl: collections.Counter = collections.Counter()
    own: collections.Counter = collections.Counter()
    total = 0
    for line in raw.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames = [re.sub(r":\d+\)$", ")", f) for f in stack.split(";")]
        if any(marker in frames[-1] for marker in IDLE):
            continue
        n = int(count)
        total += n
        for f in set(frames):
            incl[f] += n
        own[frames[-1]] += n
    return total, incl, own


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vehicles", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=30.0, help="formation flight time")
    ap.add_argument("--wait", type=float, default=22.0, help="seconds after launch before sampling")
    ap.add_argument("--sample", type=float, default=12.0, help="seconds sampled")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--speed-factor", type=float, default=1.0)
    a = ap.parse_args()
    spy = py_spy()
    print(f"## where gcs fly spends its time: {a.vehicles} stub vehicles, 50 Hz, sampled {a.sample:g} s"
          f" from {a.wait:g} s after launch (py-spy, 200 Hz)")
    if spy is None:
        print("py-spy failed: not installed (pip install py-spy)")
        return
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.json"
        path.write_text(json.dumps(mission(a.vehicles, a.seconds)))
        fly = subprocess.Popen([sys.executable, "-m", "gcs", "fly", str(path), "--quiet", "--no-plots", "--hold",
                                "--out", str(Path(tmp) / "run"), "--speed-factor", str(a.speed_factor)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        time.sleep(a.wait)
        raw = Path(tmp) / "raw.txt"
        spied = subprocess.run([spy, "record", "-p", str(fly.pid), "-d", str(max(1, round(a.sample))), "-r", "200",
                                "-f", "raw", "-o", str(raw), "--nonblocking"], capture_output=True, text=True)
        try:
            fly.wait(timeout=a.seconds * 3 + 120)
        except subprocess.TimeoutExpired:
            fly.kill()
        if spied.returncode != 0 or not raw.exists():
            print(f"py-spy failed: {(spied.stderr.strip().splitlines() or ['?'])[-1]}")
            return
        total, incl, own = aggregate(raw)
    print(f"{total} samples of the ground station's busy threads")
    for title, table in (("inclusive (the function and what it calls)", incl), ("self", own)):
        print(f"{'share':>6}  {title}")
        rows = [(f, c) for f, c in table.most_common() if "asyncio" not in f and "runpy" not in f
                and "__main__" not in f][:a.top]
        for f, c in rows:
            print(f"{100 * c / max(total, 1):5.1f}%  {f}")


if __name__ == "__main__":
    main()
