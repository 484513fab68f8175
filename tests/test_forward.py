"""gcs fly --forward: a second MAVLink endpoint standing in for
QGroundControl sees every vehicle, its requests reach the vehicle they name, and a mode
switch it sends mid-formation ends the flight under flight.on_abort."""

from __future__ import annotations

import json
import subprocess
import sys
import time

from pymavlink import mavutil

from px4wire import px4
from tests.conftest import PAPER, low


def test_a_qgc_beside_gcs_sees_every_vehicle_and_its_mode_switch_ends_the_flight(tmp_path, paper_doc):
    low(paper_doc)
    paper_doc["sim"]["duration_s"] = 26
    path = tmp_path / "m.json"
    path.write_text(json.dumps(paper_doc))
    qgc = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=250, source_component=190)
    port = qgc.port.getsockname()[1]
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "gcs", "fly", str(path), "--speed-factor", "4", "--quiet",
                             "--no-plots", "--out", str(out), "--forward", f"udpout://127.0.0.1:{port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    heard, param_from, switched = set(), None, False
    try:
        end = time.monotonic() + 150
        while proc.poll() is None and time.monotonic() < end:
            m = qgc.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            kind, sysid = m.get_type(), m.get_srcSystem()
            if kind == "HEARTBEAT" and m.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4 and sysid not in heard:
                heard.add(sysid)
                if heard == {1, 2, 3}:        # QGC's hello, and a parameter gcs itself never asks for
                    qgc.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                    qgc.mav.param_request_read_send(2, 1, b"MPC_XY_VEL_P_ACC", -1)
            elif kind == "PARAM_VALUE" and m.param_id == "MPC_XY_VEL_P_ACC":
                param_from = sysid
            elif (not switched and kind == "HEARTBEAT" and sysid == 1 and (out / "events.log").exists()
                  and "formation: flying" in (out / "events.log").read_text()):
                time.sleep(2.0 / 4)          # a little into the formation, then a person's mode switch in QGC
                qgc.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                                          mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4.AUTO,
                                          px4.AUTO_LOITER, 0, 0, 0, 0)
                switched = True
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
        qgc.close()
    assert heard == {1, 2, 3}
    assert param_from == 2                            # routed to UAV2 only, its answer back through gcs
    assert switched and proc.returncode == 2, stderr
    assert "UAV1 (now AUTO.LOITER) left OFFBOARD mid-formation" in stderr.strip().splitlines()[-1], stderr
    events = (out / "events.log").read_text()
    assert f"forwarding every vehicle's frames to udpout://127.0.0.1:{port}" in events
    assert "abort: UAV2 holding" in events and "abort: UAV3 holding" in events, events


def test_forward_to_something_that_is_not_udp_is_one_line(tmp_path):
    out = subprocess.run([sys.executable, "-m", "gcs", "fly", str(PAPER), "--forward", "tcp://127.0.0.1:5760",
                          "--out", str(tmp_path / "r")], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--forward tcp://127.0.0.1:5760: only UDP" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
