"""`gcs fly` at scale: for 3, 10, 50 and 100 stub vehicles in formation at 50 Hz (or --rate; real
time), the achieved setpoint rate per vehicle, the control tick's p50/p99/max lateness
and the ground station's CPU. Prints a table; asserts nothing.

    .venv/bin/python benchmarks/fly.py [--counts 3,10,50,100] [--seconds 20] [--rate 50]

Each run generates a mission: the leader and a square grid of followers 20 m apart, an
open 600 m area, no obstacles; flies it with `gcs fly --quiet`; and reads the run
folder (summary.json, flight.tlog).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from pymavlink import mavutil  # noqa: E402


def mission(n: int, seconds: float, rate_hz: float = 50.0) -> dict:
    """The leader at the route's start and its followers on a grid behind it, 20 m apart
    (slots never on the leader's, spawned in their slots), the whole formation inside an
    open 600 m area along a diagonal route."""
    from gcs.planning.formation import from_sf

    base = json.loads((ROOT / "missions" / "paper.json").read_text())
    side = int(np.ceil(np.sqrt(max(n - 1, 1))))
    pad = max(0.0, 22.0 * side - 220.0)            # a bigger grid (over 100): the area grows round it
    start, goal = np.array([220.0, 220.0]) + pad, np.array([480.0, 480.0]) + pad
    tangent = (goal - start) / np.linalg.norm(goal - start)
    vehicles = []
    for k in range(n):
        row, col = divmod(k - 1, side)
        off = np.zeros(2) if k == 0 else np.array([-20.0 * (row + 1), 20.0 * (col - (side - 1) / 2)])
        pos = start + from_sf(off[None], tangent[None])[0]
        vehicles.append({"id": f"V{k}", "role": "leader" if k == 0 else "follower", "position_m": pos.round(3).tolist(),
                         "velocity_m_s": [0, 0], "altitude_m": 10 + (k % 5) * 2, "offset_m": [*off.tolist(), 0.0],
                         "connection": "stub"})
    size = 600 + 2 * pad
    base.update(area={"size_m": [size, size], "cells": [int(size / 2.5)] * 2}, route={"start_m": start.tolist(),
                                                                         "goal_m": goal.tolist()},
                obstacles=[], popup_obstacles=[], moving_obstacles=[], vehicles=vehicles)
    base["sim"]["duration_s"] = seconds
    base["control"]["rate_hz"] = rate_hz
    base["flight"]["connect_timeout_s"] = 30
    return base


def run(n: int, seconds: float, speed_factor: float = 1.0, rate_hz: float = 50.0) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.json"
        path.write_text(json.dumps(mission(n, seconds, rate_hz)))
        out = Path(tmp) / "run"
        # --hold: the landing is not what is measured, and from 10-18 m it costs 15 s a run
        proc = subprocess.run([sys.executable, "-m", "gcs", "fly", str(path), "--quiet", "--no-plots", "--hold",
                               "--out", str(out),
                               "--speed-factor", str(speed_factor)],
                              capture_output=True, text=True, timeout=600)
        if proc.returncode not in (0, 4):           # 4: completed, cut short by the time limit (what is measured)
            return {"n": n, "error": (proc.stderr.strip().splitlines() or ["?"])[-1]}
        summary = json.loads((out / "summary.json").read_text())
        conn = mavutil.mavlink_connection(str(out / "flight.tlog"))
        stamps = {}
        while True:
            m = conn.recv_match(type="SET_POSITION_TARGET_LOCAL_NED")
            if m is None:
                break
            stamps.setdefault(m.target_system, []).append(m._timestamp)
        rates, gaps = [], []
        for ts in stamps.values():
            ts = np.array(ts)
            rates.append((len(ts) - 1) / (ts[-1] - ts[0]))
            gaps.append(np.diff(ts).max())
        # tlog stamps are wall time: per simulated second at a speed factor K
        return {"n": n, "rate_min": min(rates) / speed_factor, "rate_mean": float(np.mean(rates)) / speed_factor,
                "max_gap_ms": 1e3 * max(gaps) * speed_factor,
                **summary["tick_lateness_ms"], "cpu": summary["gcs_cpu_s"] / summary["wall_s"],
                "lag_p99": summary["receive_lag_ms"]["p99"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--counts", default="3,10,50,100")
    ap.add_argument("--seconds", type=float, default=20.0, help="formation flight time per run")
    ap.add_argument("--rate", type=float, default=50.0, help="control rate, Hz")
    ap.add_argument("--speed-factor", type=float, default=1.0,
                    help="simulated seconds per real second (for smoke runs; the figures are for real time at 1)")
    a = ap.parse_args()
    print(f"## gcs fly on the bundled stub, {a.rate:g} Hz control, {a.seconds:g} s of formation,"
          f" speed factor {a.speed_factor:g}")
    print(f"{'N':>4} {'setpoint Hz (min/mean)':>24} {'max gap ms':>11} {'late p50 ms':>12} {'p99 ms':>8} {'max ms':>8}"
          f" {'p99 first/last 30 s':>20} {'gcs CPU':>8} {'rx lag p99 ms':>14}")
    for n in (int(x) for x in a.counts.split(",")):
        r = run(n, a.seconds, a.speed_factor, a.rate)
        if "error" in r:
            print(f"{n:>4}  failed: {r['error']}")
            continue
        halves = f"{r['first_30s_p99']:.2f} / {r['last_30s_p99']:.2f}" if "last_30s_p99" in r else "-"
        print(f"{n:>4} {r['rate_min']:>11.1f} / {r['rate_mean']:<10.1f} {r['max_gap_ms']:>11.1f} {r['p50']:>12.2f}"
              f" {r['p99']:>8.2f} {r['max']:>8.2f} {halves:>20} {100 * r['cpu']:>7.0f}% {r['lag_p99']:>14.2f}")
    print("(target: 100 vehicles at 50 Hz over 120 s with p99 lateness under 2 ms, no setpoint gap over 2 periods"
          " (40 ms), under 25 % of a core, the last 30 s no worse than the first; CPU is the gcs process alone,"
          " the stub runs beside it; rx lag: how long position fixes waited to be read)")


if __name__ == "__main__":
    main()
