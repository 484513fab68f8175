"""gcs fly on real PX4 1.16 SITL (SIH quadrotors, one per vehicle, started by gcs.sitl at
the mission's positions): the paper mission completes with margins, and a ground station
killed mid-formation leaves every vehicle landing by itself. Marker px4; skipped with a
reason when no PX4 build is found ($PX4_SITL or the shared build beside the repo)."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pymap3d
import pytest
from pymavlink import mavutil

from gcs import metrics, px4
from gcs.sim import simulate
from gcs.sitl import Px4Swarm
from tests.conftest import ROOT
from tests.px4kit import require_px4

pytestmark = [pytest.mark.px4, pytest.mark.timeout(600)]
# closest approach to every safe radius: at least this far outside it (#11's bar). Evading
# M1 had pushed UAV1 to 0.57 m of O1's on PX4, through the tracking stage's speed correction;
# with the guards on the setpoint after it (gcs.control.step.guard) 1.8 m (O2), sim 2.0 m.
CLEARANCE_M = 1.0


def _fly(mission, out, timeout_s: float = 300):
    return subprocess.Popen([sys.executable, "-m", "gcs", "fly", str(mission), "--quiet", "--no-plots", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True), timeout_s


def _fly_on_px4_with_margins(tmp_path, doc: dict, m) -> dict:
    """Fly mission m (its document doc) on one PX4 instance per vehicle: it completes,
    lands and disarms all, with no safety violation, every vehicle CLEARANCE_M outside
    every safe radius and the minimum separation apart; the metrics' vehicles."""
    with Px4Swarm(m, require_px4(), first_instance=0) as swarm:
        path = tmp_path / "mission_px4.json"
        path.write_text(json.dumps(swarm.mission_json(doc)))
        out = tmp_path / "run"
        proc, timeout_s = _fly(path, out)
        stdout, stderr = proc.communicate(timeout=timeout_s)
    events = (out / "events.log").read_text()
    assert proc.returncode == 0, stderr + events
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and summary["safety_violations"] == [], summary
    assert "finished: landed and disarmed" in events
    met = json.loads((out / "metrics.json").read_text())["vehicles"]
    safe = {o.id: o.safe_radius_m for o in m.obstacles_known_at(np.inf) + m.moving_obstacles}
    for vid, v in met.items():
        assert v["min_vehicle_distance_m"] >= m.safety.min_separation_m, (vid, v["min_vehicle_distance_m"])
        for oid, d in v["min_obstacle_distance_m"].items():
            assert d - safe[oid] >= CLEARANCE_M, (vid, oid, d, safe[oid])
    return met


def test_the_paper_mission_completes_on_three_px4_instances(tmp_path, paper_doc, paper_mission):
    m = paper_mission
    met = _fly_on_px4_with_margins(tmp_path, paper_doc, m)
    ref = metrics.method_metrics(simulate(m, "improved"), m)["vehicles"]       # the PX4-like model
    for i, v in enumerate(m.vehicles):
        if i != m.leader_index:
            fly_rms, sim_rms = met[v.id]["formation_error_rms_m"], ref[v.id]["formation_error_rms_m"]
            assert sim_rms / 1.3 <= fly_rms <= sim_rms * 1.3, (v.id, fly_rms, sim_rms)


def test_a_head_on_moving_obstacle_on_px4_is_evaded_with_the_margins(tmp_path):
    """The hardest encounter of the scenario suite, flown on PX4 rather than the model: a
    moving obstacle down the route at the leader, closing at 9 m/s (gcs sweep's bars, on
    the real autopilot)."""
    from gcs import mission

    path = ROOT / "missions" / "scenarios" / "head_on.json"
    met = _fly_on_px4_with_margins(tmp_path, json.loads(path.read_text()), mission.load(path))
    assert set(met) == {"UAV1", "UAV2", "UAV3"}


def test_sigkill_mid_formation_on_px4_every_vehicle_leaves_offboard_and_lands(tmp_path, paper_doc, paper_mission):
    """COM_OBL_RC_ACT (land, set by gcs fly before arming) is what PX4 runs when the
    setpoints stop: every vehicle out of OFFBOARD within 1.5 s, landed and disarmed,
    and none comes within the minimum separation of another meanwhile."""
    build = require_px4()
    m = paper_mission
    try:
        watch_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        watch_sock.bind(("127.0.0.1", 14550))              # every instance's GCS link sends here
        watch_sock.close()
    except OSError:
        pytest.skip("UDP 14550 (PX4's GCS link) is taken on this machine")
    with Px4Swarm(m, build, first_instance=0) as swarm:
        watch = mavutil.mavlink_connection("udpin:127.0.0.1:14550", source_system=254)
        path = tmp_path / "paper_px4.json"
        path.write_text(json.dumps(swarm.mission_json(paper_doc)))
        out = tmp_path / "run"
        proc, _ = _fly(path, out)
        try:
            events = out / "events.log"
            end = time.monotonic() + 90
            while not (events.exists() and "formation: flying" in events.read_text()):
                assert time.monotonic() < end and proc.poll() is None, events.read_text() if events.exists() else ""
                watch.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                while watch.recv_match(blocking=False) is not None:
                    pass
                time.sleep(0.5)
            time.sleep(3.0)
            while watch.recv_match(blocking=False) is not None:
                pass
            proc.send_signal(signal.SIGKILL)
            proc.wait(5)
            t_kill = time.monotonic()
            left, landed_mode, disarmed, pos = {}, {}, {}, []
            last_hb = 0.0
            while time.monotonic() < t_kill + 60 and len(disarmed) < len(m.vehicles):
                if time.monotonic() - last_hb > 1.0:
                    watch.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                             0, 0, 0)
                    last_hb = time.monotonic()
                msg = watch.recv_match(blocking=True, timeout=0.1)
                if msg is None:
                    continue
                s, now = msg.get_srcSystem(), time.monotonic() - t_kill
                if s not in (1, 2, 3):                        # another PX4 instance on the shared GCS port
                    continue
                kind = msg.get_type()
                if kind == "HEARTBEAT" and msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4:
                    if msg.custom_mode != px4.OFFBOARD_MODE:
                        left.setdefault(s, now)
                        landed_mode.setdefault(s, msg.custom_mode)
                    if not msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                        disarmed.setdefault(s, now)
                elif kind == "STATUSTEXT" and "ailsafe" in msg.text:
                    left.setdefault(s, now)                   # sent at once; HEARTBEAT only at 1 Hz
                elif kind == "GLOBAL_POSITION_INT":
                    pos.append((s, msg.lat * 1e-7, msg.lon * 1e-7))
        finally:
            if proc.poll() is None:
                proc.kill()
            watch.close()
    ids = [k + 1 for k in swarm.instances]
    assert ids == [1, 2, 3]
    for s in ids:
        assert s in left, f"sysid {s} still in OFFBOARD after the kill"
        assert left[s] <= 1.5, (s, left[s])
        assert landed_mode[s] == px4.LAND_MODE, (s, px4.mode_name(landed_mode[s]))
        assert s in disarmed, f"sysid {s} did not land and disarm within 60 s"
    o = m.geodetic_origin
    last, closest = {}, np.inf
    for s, lat, lon in pos:
        last[s] = np.array(pymap3d.geodetic2ned(lat, lon, o.alt_m, o.lat_deg, o.lon_deg, o.alt_m)[:2])
        if len(last) == len(ids):
            p = np.array(list(last.values()))
            closest = min(closest, (np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(len(p)) * 1e9).min())
    assert closest > m.safety.min_separation_m, closest
