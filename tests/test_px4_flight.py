"""gcs fly on real PX4 1.16 SITL (SIH quadrotors, one per vehicle, started by gcs.sitl at
the mission's positions): the paper mission and head_on complete with margins, and a
ground station killed mid-formation leaves every vehicle landing by itself; the three
flights fly at the same time (flown_on_px4). Marker px4; skipped with a reason when no PX4
build is found ($PX4_SITL or the shared build beside the repo)."""

from __future__ import annotations

import concurrent.futures
import contextlib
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


HEAD_ON = ROOT / "missions" / "scenarios" / "head_on.json"
KILL_FIRST_INSTANCE = 6                  # the SIGKILL flight's PX4 instances: 6-8, system ids 7-9


@pytest.fixture(scope="module")
def flown_on_px4(tmp_path_factory, paper_mission):
    """Three PX4 flights at the same time, each on its own three SIH instances: the paper
    mission (0-2), head_on (3-5; the hardest encounter of the scenario suite: a moving
    obstacle down the route at the leader, closing at 9 m/s) and the paper mission with its
    ground station SIGKILLed mid-formation (6-8). PX4 runs in real time only: one after the
    other they took 105, 105 and 51 s; together nine instances and three ground stations
    use about 1.4 of two cores. {name: result}; every process is gone when it returns."""
    from gcs import mission

    build = require_px4()
    paper_doc = json.loads((ROOT / "missions" / "paper.json").read_text())
    docs = {"paper": paper_doc, "head_on": json.loads(HEAD_ON.read_text())}
    missions = {"paper": paper_mission, "head_on": mission.load(HEAD_ON)}
    runs, procs, results = {}, {}, {}
    with contextlib.ExitStack() as stack, concurrent.futures.ThreadPoolExecutor(1) as pool:
        kill = pool.submit(_kill_mid_formation, tmp_path_factory.mktemp("px4_kill"), paper_doc, paper_mission, build)
        for k, name in enumerate(docs):                   # LIFO: ground stations killed before their PX4s
            swarm = stack.enter_context(Px4Swarm(missions[name], build, first_instance=3 * k))
            folder = tmp_path_factory.mktemp(f"px4_{name}")
            (folder / "mission.json").write_text(json.dumps(swarm.mission_json(docs[name])))
            runs[name] = folder / "run"
            procs[name] = _fly(folder / "mission.json", runs[name])[0]
            stack.callback(procs[name].kill)
        for name, proc in procs.items():
            _, stderr = proc.communicate(timeout=300)
            results[name] = (missions[name], proc.returncode, stderr, runs[name])
        try:
            results["kill"] = kill.result(timeout=300)
        except Exception as e:                            # raised again in its own test
            results["kill"] = e
    return results


def _with_margins(flown: tuple) -> dict:
    """One of flown_on_px4's flights: it completed, landed and disarmed all, with no safety
    violation, every vehicle CLEARANCE_M outside every safe radius and the minimum
    separation apart; the metrics' vehicles."""
    m, returncode, stderr, out = flown
    events = (out / "events.log").read_text()
    assert returncode == 0, stderr + events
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


def test_the_paper_mission_completes_on_three_px4_instances(flown_on_px4, paper_mission):
    m = paper_mission
    met = _with_margins(flown_on_px4["paper"])
    ref = metrics.method_metrics(simulate(m, "improved"), m)["vehicles"]       # the PX4-like model
    for i, v in enumerate(m.vehicles):
        if i != m.leader_index:
            fly_rms, sim_rms = met[v.id]["formation_error_rms_m"], ref[v.id]["formation_error_rms_m"]
            assert sim_rms / 1.3 <= fly_rms <= sim_rms * 1.3, (v.id, fly_rms, sim_rms)


def test_a_head_on_moving_obstacle_on_px4_is_evaded_with_the_margins(flown_on_px4):
    """gcs sweep's bars on the real autopilot rather than the model."""
    met = _with_margins(flown_on_px4["head_on"])
    assert set(met) == {"UAV1", "UAV2", "UAV3"}


def _kill_mid_formation(folder, doc: dict, m, build) -> dict | str:
    """Fly the paper mission on instances KILL_FIRST_INSTANCE.., SIGKILL the ground station
    3 s into the formation, and watch PX4's GCS link (UDP 14550, where every instance sends)
    until all three have disarmed or 60 s passed: when each left OFFBOARD, for which mode,
    when it disarmed (s after the kill), and every position heard. A reason to skip if that
    port is taken."""
    try:
        watch_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        watch_sock.bind(("127.0.0.1", 14550))
        watch_sock.close()
    except OSError:
        return "UDP 14550 (PX4's GCS link) is taken on this machine"
    with Px4Swarm(m, build, first_instance=KILL_FIRST_INSTANCE) as swarm:
        ids = [k + 1 for k in swarm.instances]
        watch = mavutil.mavlink_connection("udpin:127.0.0.1:14550", source_system=254)
        path = folder / "paper_px4.json"
        path.write_text(json.dumps(swarm.mission_json(doc)))
        out = folder / "run"
        proc, _ = _fly(path, out)
        try:
            events = out / "events.log"
            end = time.monotonic() + 120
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
                if s not in ids:                              # the other flights' instances share the port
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
    return {"ids": ids, "left": left, "landed_mode": landed_mode, "disarmed": disarmed, "pos": pos}


def test_sigkill_mid_formation_on_px4_every_vehicle_leaves_offboard_and_lands(flown_on_px4, paper_mission):
    """COM_OBL_RC_ACT (land, set by gcs fly before arming) is what PX4 runs when the
    setpoints stop: every vehicle out of OFFBOARD within 1.5 s, landed and disarmed,
    and none comes within the minimum separation of another meanwhile."""
    m, got = paper_mission, flown_on_px4["kill"]
    if isinstance(got, Exception):
        raise got
    if isinstance(got, str):
        pytest.skip(got)
    ids, left, landed_mode, disarmed, pos = got["ids"], got["left"], got["landed_mode"], got["disarmed"], got["pos"]
    assert len(ids) == len(m.vehicles)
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
