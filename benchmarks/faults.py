"""The paper mission flown by `gcs fly` on the stub through link faults: for packet loss
0 / 5 / 20 / 40 / 60 % (each direction) and one-way latency 0 / 50 / 100 / 250 ms (simulated
time), whether the mission completed, its minimum separation, its closest approach to an
obstacle (less that obstacle's safe radius) and each follower's formation error RMS
against the clean run (loss 0, latency 0) of the same command. Prints a table; asserts
nothing.

    .venv/bin/python benchmarks/faults.py [--loss 0,5,20,40,60] [--latency 0,50,100,250]
                                          [--speed-factor 4] [--duration S]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from gcs import mission as mission_mod  # noqa: E402

PAPER = ROOT / "missions" / "paper.json"


def fly(loss_pct: float, latency_ms: float, k: float, safe: dict[str, float], duration_s: float | None = None) -> dict:
    """One flight; safe: each obstacle's safe radius by id; duration_s: formation time
    (default the mission's)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        path = PAPER
        if duration_s is not None:
            doc = json.loads(PAPER.read_text())
            doc["sim"]["duration_s"] = duration_s
            path = Path(tmp) / "mission.json"
            path.write_text(json.dumps(doc))
        args = [sys.executable, "-m", "gcs", "fly", str(path), "--quiet", "--no-plots", "--speed-factor", str(k),
                "--out", str(out),
                f"--stub-arg=--loss={loss_pct / 100}", f"--stub-arg=--latency-ms={latency_ms}"]
        proc = subprocess.run(args, capture_output=True, text=True, timeout=900, cwd=ROOT)
        # exit 4: completed, the formation not arrived by the time limit (a --duration smoke run cuts it)
        row = {"loss_pct": loss_pct, "latency_ms": latency_ms, "completed": proc.returncode in (0, 4),
               "arrived": proc.returncode == 0}
        if proc.returncode not in (0, 4):
            row["error"] = (proc.stderr.strip().splitlines() or ["?"])[-1][:110]
        mpath, spath = out / "metrics.json", out / "summary.json"
        if mpath.exists():
            met = json.loads(mpath.read_text())["vehicles"]
            row["min_sep_m"] = min(v["min_vehicle_distance_m"] for v in met.values())
            row["obstacle_margin_m"], row["obstacle"] = min((d - safe[o], o) for v in met.values()
                                                            for o, d in v["min_obstacle_distance_m"].items())
            row["rms_m"] = {vid: v["formation_error_rms_m"] for vid, v in met.items()}
        if spath.exists():
            row["violations"] = len(json.loads(spath.read_text()).get("safety_violations", []))
        return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loss", default="0,5,20,40,60", help="loss percentages")
    ap.add_argument("--latency", default="0,50,100,250", help="one-way latencies, ms")
    ap.add_argument("--speed-factor", type=float, default=4.0)
    ap.add_argument("--duration", type=float, help="formation seconds (default the mission's; short for a smoke run)")
    a = ap.parse_args()
    losses = [float(x) for x in a.loss.split(",")]
    lats = [float(x) for x in a.latency.split(",")]
    m = mission_mod.load(PAPER)
    followers = [v.id for i, v in enumerate(m.vehicles) if i != m.leader_index]
    safe = {o.id: o.safe_radius_m for o in m.obstacles_known_at(1e9) + m.moving_obstacles}
    clean = fly(0.0, 0.0, a.speed_factor, safe, a.duration)
    print(f"paper mission, speed factor {a.speed_factor:g}; clean run: completed {clean['completed']}, follower RMS "
          + ", ".join(f"{f} {clean.get('rms_m', {}).get(f, float('nan')):.2f} m" for f in followers))
    head = f"{'loss %':>6} {'lat ms':>6}  {'done':>4} {'min sep m':>9} {'obst. margin m':>15} {'viol.':>5}  " + \
        "  ".join(f"{f + ' RMS/clean':>14}" for f in followers)
    print(head)
    print("-" * len(head))
    for loss in losses:
        for lat in lats:
            row = clean if loss == 0 and lat == 0 else fly(loss, lat, a.speed_factor, safe, a.duration)
            if "rms_m" in row:
                ratios = "  ".join(f"{row['rms_m'][f] / clean['rms_m'][f]:>14.2f}" if "rms_m" in clean else f"{'-':>14}"
                                   for f in followers)
                print(f"{loss:>6g} {lat:>6g}  {'yes' if row['completed'] else 'NO':>4} {row['min_sep_m']:>9.1f} "
                      f"{row['obstacle_margin_m']:>9.1f} ({row['obstacle']:>3}) {row.get('violations', 0):>5}  {ratios}"
                      + ("" if row["completed"] else f"   {row.get('error', '')}"), flush=True)
            else:
                print(f"{loss:>6g} {lat:>6g}  {'NO':>4}   {row.get('error', '')}", flush=True)


if __name__ == "__main__":
    main()
