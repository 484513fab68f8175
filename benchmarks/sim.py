"""Simulation speed: the paper mission (three vehicles) with control and physics both
at a 1 ms step, against real time; one control step's time against the number of
vehicles; each for the compiled kernels and, as the baseline in the same run, the numpy
oracle the tests hold them to (tests/oracle/); and `gcs sim` of a 1000-vehicle formation
against real time. Prints a table; asserts nothing.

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
from tests.oracle import control as oracle  # noqa: E402
from tests.oracle import sim as oracle_sim  # noqa: E402

# the baseline: the numpy oracle the tests hold the compiled laws to (tests/oracle/)
STEP = {"compiled": control_step, "numpy": oracle.step}
SIMULATE = {"compiled": simulate, "numpy": oracle_sim.simulate}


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
        STEP[backend](5.0, pos, vel, st, tables, obs, g, adj, offsets, 0, 0.02)
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def large_formation(n: int, seconds: float):
    """benchmarks/fly.py's mission of n vehicles as a loaded Mission."""
    import json
    import tempfile

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from fly import mission as fly_mission

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.json"
        path.write_text(json.dumps(fly_mission(n, seconds)))
        return mission.load(path)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="1 s of flight and small swarms (a smoke run)")
    a = ap.parse_args()
    m = mission.load(ROOT / "missions" / "paper.json")
    simulate(m, duration_s=1.0)                     # warm caches (and the compiled kernels' disk cache)
    dur = 1.0 if a.quick else m.sim.duration_s
    print(f"## The paper mission: {dur:g} s of flight, three vehicles")
    print(f"{'':<32} {'compiled':>20} {'numpy oracle (baseline)':>24} {'ratio':>7}")
    for label, rate in (("control at the mission's rate", None), ("control and physics at 1 ms", 1000.0)):
        el = {}
        for backend in ("compiled", "numpy"):
            t0 = time.perf_counter()
            SIMULATE[backend](m, "improved", control_rate_hz=rate, duration_s=dur)
            el[backend] = time.perf_counter() - t0
        print(f"{label:<32} {el['compiled']:6.2f} s {dur / el['compiled']:6.0f}x real"
              f"   {el['numpy']:6.2f} s {dur / el['numpy']:6.1f}x real {el['numpy'] / el['compiled']:6.0f}x")
    print("(target for 1 ms, compiled: >= 20x real time, < 2.5 s)")
    print("\n## One control step (L1, coordination, avoidance, V_out) against vehicle count")
    print(f"{'n':>6} {'compiled ms':>12} {'oracle ms':>10} {'ratio':>7}")
    for n in (3, 10) if a.quick else (3, 10, 100, 1000):
        rep = 5 if a.quick else 200 if n <= 100 else 20
        c, p = step_time(m, n, rep, "compiled"), step_time(m, n, rep, "numpy")
        print(f"{n:>6} {c:>12.3f} {p:>10.3f} {p / c:>7.0f}x")
    print("(target, compiled: under 0.1 ms at n = 100 and under 1 ms at n = 1000)")
    n, dur = (50, 2.0) if a.quick else (1000, 10.0)
    big = large_formation(n, dur)
    simulate(big, "improved", duration_s=0.5)        # its planning and warm-up are not what is timed
    t0 = time.perf_counter()
    simulate(big, "improved", duration_s=dur)
    el = time.perf_counter() - t0
    print(f"\n## gcs sim of a {n}-vehicle formation (benchmarks/fly.py's grid, 20 m apart, 50 Hz control)")
    print(f"{dur:g} s simulated in {el:.2f} s: {dur / el:.2f}x real time (target: at least 1x)")


if __name__ == "__main__":
    main()
