"""Planner speed against pyastar2d (a C++ A* on numpy grids), and the threat/length
trade over 100 random maps of the paper's size. Prints tables; asserts nothing.

    .venv/bin/python benchmarks/plan.py [--quick]

Baseline: pyastar2d's 8-connected A* on the same grid (free cells weight 1, blocked
cells inf), timed in the same process, same start and goal.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.mission import Area, Obstacle  # noqa: E402
from gcs.planning import _kernel, build_grid, plan  # noqa: E402
from gcs.planning.astar import warm_up  # noqa: E402


def random_obstacles(rng, size_m: float, count: int, scale: float) -> list[Obstacle]:
    out = []
    for k in range(count):
        r = rng.uniform(4, 8) * scale
        c = tuple(rng.uniform(0.15, 0.85, 2) * size_m)
        out.append(Obstacle(id=f"O{k}", center_m=c, radius_m=r, safe_radius_m=r * 1.2,
                            influence_m=r * 1.2 + rng.uniform(20, 35) * scale, threat_weight=rng.uniform(0.5, 1.5)))
    return out


def timed(fn, repeat: int) -> float:
    """Median wall time of fn() in ms."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def speed_table(sizes: list[int]) -> None:
    import pyastar2d

    same_rows = []
    print("## Speed: median wall time per plan (ms), start and goal at opposite corners")
    print(f"{'cells':>12} {'plain':>9} {'paper':>9} {'cost':>9} {'pyastar2d':>10} {'paper/pya':>10} {'cost/pya':>9}"
          f" {'exp plain':>10} {'exp paper':>10} {'exp cost':>9}")
    for n in sizes:
        rng = np.random.default_rng(n)
        cell = 2.5
        size = n * cell
        scale = n / 80
        obs = random_obstacles(rng, size, 5 + n // 40, max(1.0, scale / 3))
        grid = build_grid(Area(size_m=(size, size), cells=(n, n)), obs)
        start, goal = (cell * 1.5, cell * 1.5), (size - cell * 1.5, size - cell * 1.5)
        grid.blocked[:3, :3] = grid.blocked[-3:, -3:] = False
        repeat = 15 if n <= 400 else 5
        res = {}
        for mode in ("plain", "paper", "cost"):
            r = plan(grid, start, goal, mode, 0.5)
            res[mode] = (statistics.median([plan(grid, start, goal, mode, 0.5).time_ms for _ in range(repeat)]),
                         r.expanded)
        weights = np.where(grid.blocked, np.inf, 1.0).astype(np.float32)
        s, g = grid.cell_of(start, "start"), grid.cell_of(goal, "goal")
        pya = timed(lambda weights=weights, s=s, g=g: pyastar2d.astar_path(weights, s, g, allow_diagonal=True), repeat)
        # our core on pyastar2d's own cost model (diagonal step 1, Chebyshev heuristic)
        args = (grid.blocked, grid.threat, np.array(s), np.array(g), 1.0, 1.0, 0.0, 0.0, _kernel.CHEBYSHEV, 1.0)
        same = timed(lambda args=args, g=g, n=n: _kernel.trace(_kernel.search(*args)[0], np.array(g), n), repeat)
        same_rows.append((n, same, pya, _kernel.search(*args)[1]))
        print(f"{n:>5}x{n:<6} {res['plain'][0]:>9.2f} {res['paper'][0]:>9.2f} {res['cost'][0]:>9.2f} {pya:>10.2f}"
              f" {res['paper'][0] / pya:>10.2f} {res['cost'][0] / pya:>9.2f}"
              f" {res['plain'][1]:>10} {res['paper'][1]:>10} {res['cost'][1]:>9}")
    print("(pyastar2d's diagonal step costs the same as a straight one, so its path is not the Euclidean"
          " shortest; the table below runs our core on that same cost model)\n")
    print("## Same problem, same cost model (diagonal 1, Chebyshev heuristic): our core vs pyastar2d")
    print(f"{'cells':>12} {'ours ms':>9} {'pyastar2d ms':>13} {'ratio':>7} {'expanded':>9}")
    for n, same, pya, exp in same_rows:
        print(f"{n:>5}x{n:<6} {same:>9.2f} {pya:>13.2f} {same / pya:>7.2f} {exp:>9}")
    print()


def trade_table(count: int) -> None:
    print(f"## Trade over {count} random maps of the paper's size (200 m, 80x80, 5 obstacles)")
    rng = np.random.default_rng(2021)
    ratios = {"paper": ([], []), "cost": ([], [])}
    area = Area(size_m=(200.0, 200.0), cells=(80, 80))
    done = 0
    while done < count:
        obs = random_obstacles(rng, 200.0, 5, 1.0)
        grid = build_grid(area, obs)
        start, goal = tuple(rng.uniform(5, 40, 2)), tuple(rng.uniform(160, 195, 2))
        try:
            base = plan(grid, start, goal, "plain", 0.5)
            routes = {m: plan(grid, start, goal, m, 0.5) for m in ratios}
        except Exception:
            continue                      # start or goal inside an obstacle: draw again
        if base.threat_cost <= 0:
            continue                      # no threat on the shortest path: nothing to trade
        for m, r in routes.items():
            ratios[m][0].append(r.threat_cost / base.threat_cost)
            ratios[m][1].append(r.length_m / base.length_m)
        done += 1
    print(f"{'mode':>6} {'threat p10':>11} {'median':>8} {'p90':>7} {'length p10':>11} {'median':>8} {'p90':>7}")
    for m, (t, length) in ratios.items():
        tp, lp = np.percentile(t, [10, 50, 90]), np.percentile(length, [10, 50, 90])
        print(f"{m:>6} {tp[0]:>11.3f} {tp[1]:>8.3f} {tp[2]:>7.3f} {lp[0]:>11.3f} {lp[1]:>8.3f} {lp[2]:>7.3f}")
    print("(ratios to plain A* on the same map: threat < 1 is safer, length > 1 is longer)\n")


def startup(count: int = 3) -> None:
    exe = ROOT / ".venv" / "bin" / "gcs"
    cmd = [str(exe) if exe.exists() else "gcs", "plan", str(ROOT / "missions" / "paper.json")]
    runs = []
    for _ in range(count):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        runs.append(time.perf_counter() - t0)
    print(f"## Start-up: `gcs plan missions/paper.json`, process start to exit: "
          f"first {runs[0]:.2f} s, warm {min(runs[1:]):.2f} s (target < 2 s warm)")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="small grids, few maps, two start-ups (a smoke run)")
    a = ap.parse_args()
    warm_up()
    speed_table([80, 160] if a.quick else [80, 400, 1000, 2000])
    trade_table(5 if a.quick else 100)
    startup(2 if a.quick else 3)


if __name__ == "__main__":
    main()
