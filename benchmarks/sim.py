"""Simulation speed: the paper mission (50 s, three vehicles) with control and physics
both at the paper's 1 ms step, against real time; and one control step's time against
the number of vehicles; each for the compiled kernels and, as the baseline in the same
run, the numpy reference. Prints a table; asserts nothing.

    .venv/bin/python benchmarks/sim.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs import mission  # noqa: E402
from gcs.control.step import Gains, Obstacles, control_step, initial_state  # noqa: E402
from gcs.planning import plan_leader_path  # noqa: E402
from gcs.planning.formation import follower_tables  # noqa: E402
from gcs.sim import simulate  # noqa: E402


def step_time(m, n: int, repeat: int, backend: str) -> float:
    """Median wall time (ms) of one control_step for n vehicles in a grid formation."""
    plan = plan_leader_path(m)
    side = int(np.ceil(np.sqrt(n)))
    offsets = np.array([[-(k // side) * 8.0, (k % side - side // 2) * 8.0] for k in range(n)])
    offsets -= offsets[0]
    tables = follower_tables(plan.fitted.path, offsets, obstacles=plan.grid.obstacles)
    rng = np.random.default_rng(0)
    pos = tables.points_m[:, 100] + rng.normal(0, 1.0, (n, 2))
    vel = np.tile([3.5, 3.5], (n, 1))
    obs = Obstacles.of(m.obstacles, m.moving_obstacles, m.control.clearance_m)
    g = Gains.of(m)
    adj = np.ones((n, n)) - np.eye(n)
    st = initial_state(tables, pos, vel)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        control_step(5.0, pos, vel, st, tables, obs, g, adj, offsets, 0, 0.02, backend=backend)
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="1 s of flight and small swarms (a smoke run)")
    a = ap.parse_args()
    m = mission.load(ROOT / "missions" / "paper.json")
    simulate(m, duration_s=1.0)                     # warm caches (and the compiled kernels' disk cache)
    dur = 1.0 if a.quick else m.sim.duration_s
    print(f"## The paper mission: {dur:g} s of flight, three vehicles")
    print(f"{'':<32} {'compiled':>20} {'numpy (baseline)':>24} {'ratio':>7}")
    for label, rate in (("control at the mission's rate", None), ("control and physics at 1 ms", 1000.0)):
        el = {}
        for backend in ("compiled", "numpy"):
            t0 = time.perf_counter()
            simulate(m, "improved", control_rate_hz=rate, backend=backend, duration_s=dur)
            el[backend] = time.perf_counter() - t0
        print(f"{label:<32} {el['compiled']:6.2f} s {dur / el['compiled']:6.0f}x real"
              f"   {el['numpy']:6.2f} s {dur / el['numpy']:6.1f}x real {el['numpy'] / el['compiled']:6.0f}x")
    print("(target for 1 ms, compiled: >= 20x real time, < 2.5 s)")
    print("\n## One control step (L1, coordination, avoidance, V_out) against vehicle count")
    print(f"{'n':>6} {'compiled ms':>12} {'numpy ms':>10} {'ratio':>7}   (target: under 1 ms at n = 100)")
    for n in (3, 10) if a.quick else (3, 10, 100, 1000):
        rep = 5 if a.quick else 200 if n <= 100 else 20
        c, p = step_time(m, n, rep, "compiled"), step_time(m, n, rep, "numpy")
        print(f"{n:>6} {c:>12.3f} {p:>10.3f} {p / c:>7.0f}x")


if __name__ == "__main__":
    main()
