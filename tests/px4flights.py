"""The real-PX4 flights of tests/test_px4_flight.py, two of them at the same time: PX4 runs in
real time only, so one after the other they were the suite's longest waits. Nothing else runs
beside them: with the stub's half of the parity tests beside them (0.2 of a core on
average) the ground stations' control ticks came up to 0.46 s late (p99 0.39 s, against
4-7 ms alone) and a flight aborted on a predicted obstacle violation."""

from __future__ import annotations

import contextlib
import json
import signal
import socket
import subprocess
import sys
import time

from pymavlink import mavutil

from gcs import mission
from gcs.flight.sitl import Px4Swarm
from px4wire import px4
from tests.conftest import PAPER, ROOT, low


def _fly(path, out) -> subprocess.Popen:
    """gcs fly on a mission file, quiet, no figures."""
    return subprocess.Popen([sys.executable, "-m", "gcs", "fly", str(path), "--quiet", "--no-plots", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


HEAD_ON = ROOT / "missions" / "scenarios" / "head_on.json"
V_OF_5 = ROOT / "missions" / "scenarios" / "v_of_5.json"
KILL_FIRST_INSTANCE = 6                  # the SIGKILL flight's PX4 instances: 6-8, system ids 7-9


def fly_all(tmp_path_factory, build) -> dict:
    """Three PX4 flights, each on its own three SIH instances: the paper mission (0-2) and
    head_on (3-5; the hardest encounter of the scenario suite: a moving obstacle down the
    route at the leader, closing at 9 m/s) at the same time, then the paper mission with its
    ground station SIGKILLed mid-formation (6-8). PX4 runs in real time only: one after the
    other they took 105, 105 and 51 s. Then a crossing through a V of five (0-4), alone.
    All three at once (nine instances, each about a fifth
    of a core, and three ground stations) overloaded two cores on a slow day: ticks up to
    2.9 s late, commands unanswered for 10 s, every flight aborted; two at once completed
    with every margin (ticks at most 0.45 s late). {name: result}; every process is gone
    when it returns."""
    paper_doc = json.loads(PAPER.read_text())
    paper_mission = mission.load(PAPER)
    # low (4-6 m, not 10-14; tests.conftest.low): about 14 s less climb and landing in PX4's
    # real time for each of the two stages; the horizontal flight, which is judged, is the same
    docs = {"paper": low(paper_doc), "head_on": low(json.loads(HEAD_ON.read_text()))}
    missions = {"paper": paper_mission, "head_on": mission.load(HEAD_ON)}
    runs, procs, results = {}, {}, {}
    with contextlib.ExitStack() as stack:
        for k, name in enumerate(docs):                   # LIFO: ground stations killed before their PX4s
            swarm = stack.enter_context(Px4Swarm(missions[name], build, first_instance=3 * k))
            folder = tmp_path_factory.mktemp(f"px4_{name}")
            (folder / "mission.json").write_text(json.dumps(swarm.mission_json(docs[name])))
            runs[name] = folder / "run"
            procs[name] = _fly(folder / "mission.json", runs[name])
            stack.callback(procs[name].kill)
        for name, proc in procs.items():
            _, stderr = proc.communicate(timeout=300)
            results[name] = (missions[name], proc.returncode, stderr, runs[name])
    try:
        # low (4-6 m, not 10-14): about 14 s less climb and landing in PX4's real time; the
        # test is about what PX4 does when the setpoints stop, not about altitude
        results["kill"] = _kill_mid_formation(tmp_path_factory.mktemp("px4_kill"), low(json.loads(PAPER.read_text())),
                                              paper_mission, build)
    except Exception as e:                                # raised again in its own test
        results["kill"] = e
    # then a crossing through a V of five, on five instances of its own (0-4), alone
    v5 = mission.load(V_OF_5)
    with contextlib.ExitStack() as stack:
        swarm = stack.enter_context(Px4Swarm(v5, build, first_instance=0))
        folder = tmp_path_factory.mktemp("px4_v_of_5")
        (folder / "mission.json").write_text(json.dumps(swarm.mission_json(low(json.loads(V_OF_5.read_text())))))
        proc = _fly(folder / "mission.json", folder / "run")
        stack.callback(proc.kill)
        _, stderr = proc.communicate(timeout=300)
        results["v_of_5"] = (v5, proc.returncode, stderr, folder / "run")
    return results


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
        proc = _fly(path, out)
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
            return {"ids": ids, **_after_the_kill(watch, ids, len(m.vehicles))}
        finally:
            if proc.poll() is None:
                proc.kill()
            watch.close()


def _after_the_kill(watch, ids: list[int], n: int) -> dict:
    """What PX4's GCS link says in the 60 s after the kill (or until all n disarmed): when
    each of the instances ids left OFFBOARD and for which mode, when it disarmed (s after
    the kill), and every position heard."""
    t_kill = time.monotonic()
    left, landed_mode, disarmed, pos = {}, {}, {}, []
    last_hb = 0.0
    while time.monotonic() < t_kill + 60 and len(disarmed) < n:
        if time.monotonic() - last_hb > 1.0:
            watch.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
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
    return {"left": left, "landed_mode": landed_mode, "disarmed": disarmed, "pos": pos}
