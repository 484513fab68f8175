"""Stub fault wrappers (loss, latency, dead link, mute), position setpoints, and the CLI."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from px4wire import px4
from sitl_stub.faults import Faults
from tests.conftest import PAPER
from tests.stubkit import Client, Streamer, free_udp_port, running_stub, wait_for

pytestmark = pytest.mark.timeout(60)


def test_packet_loss_drops_about_that_fraction():
    with running_stub(1, speed_factor=2.0, faults=Faults(loss=0.4)) as srv:
        c = Client(srv)
        k = c.mark()
        t0 = srv.now()
        c.pump_until(lambda: srv.now() > t0 + 3.0, 5)
        # whole datagrams are lost, several frames each: count ATTITUDE against its 100 Hz
        got = len(c.all("ATTITUDE", k)) / ((srv.now() - t0) * 100)
        assert 0.4 < got < 0.8


def test_latency_delays_the_answer():
    with running_stub(1, speed_factor=1.0, faults=Faults(latency_s=0.15)) as srv:
        c = Client(srv)
        c.recv("HEARTBEAT", 5)
        t0 = time.monotonic()
        acks = c.command(mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, 1)
        assert acks and acks[0].result == mav.MAV_RESULT_UNSUPPORTED
        first = next(t for t, m in c.seen if m.get_type() == "COMMAND_ACK")
        assert first - t0 >= 0.28                      # 150 ms each way


def test_dead_link_and_muted_vehicle():
    with running_stub(2, speed_factor=4.0, faults=Faults(dead_at_s=2.0), muted=(1,)) as srv:
        alive, mute = Client(srv, 0), Client(srv, 1)
        assert alive.recv("HEARTBEAT", 3) is not None
        assert mute.recv("HEARTBEAT", 1.0) is None          # a vehicle that never answers
        assert mute.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.5) == []
        wait_for(lambda: srv.now() > 2.5, 5)
        k = alive.mark()
        alive.pump_until(lambda: False, 0.5)
        assert alive.all("HEARTBEAT", k) == [] and alive.all("ATTITUDE", k) == []


def test_position_setpoint_in_offboard():
    with running_stub(1, speed_factor=5.0) as srv:
        c = Client(srv)
        wait_for(lambda: srv.now() > 3.5, 5)

        def goto():
            c.mav.set_position_target_local_ned_send(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, px4.TYPE_MASK_POSITION,
                                                     4.0, -3.0, -6.0, 0, 0, 0, 0, 0, 0, 0, 0)
        with Streamer(c, send=goto):
            t0 = srv.now()
            wait_for(lambda: srv.now() > t0 + 1.3, 5)
            assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)[-1].result == 0
            assert c.command(mav.MAV_CMD_DO_SET_MODE, 1, px4.OFFBOARD, 0)[-1].result == 0
            ok = wait_for(lambda: np.linalg.norm(srv.world.state.pos_ned_m[0] - [4, -3, -6]) < 0.3, 15)
            assert ok, srv.world.state.pos_ned_m[0]


def test_cli_spawns_the_missions_vehicles_and_reports_ports(tmp_path):
    ready = tmp_path / "ports.json"
    outs = [free_udp_port() for _ in range(3)]
    proc = subprocess.Popen([sys.executable, "-m", "sitl_stub", "--mission", str(PAPER), "--in-ports", "0,0,0",
                             "--out-ports", ",".join(map(str, outs)), "--ready-file", str(ready),
                             "--speed-factor", "5", "--duration", "3"], stdout=subprocess.PIPE, text=True)
    try:
        assert wait_for(ready.exists, 20)
        info = json.loads(ready.read_text())
        assert [v["sysid"] for v in info["vehicles"]] == [1, 2, 3]
        assert all(v["offboard_listen"] > 0 for v in info["vehicles"])
        out, _ = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert proc.returncode == 0 and "stopped: 3.00 simulated s" in out


def test_cli_bad_arguments_are_one_line():
    out = subprocess.run([sys.executable, "-m", "sitl_stub", "--count", "2", "--out-ports", "1,2,3"],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert "--out-ports: expected 2 ports" in out.stderr
    for spec, said in (("2@x:hold", "expected I@T:MODE"), ("0@5:acro", "MODE is one of hold, land, position"),
                       ("3@5:hold", "no vehicle 3 (0..1)")):
        out = subprocess.run([sys.executable, "-m", "sitl_stub", "--count", "2", f"--mode-switch={spec}"],
                             capture_output=True, text=True, timeout=30)
        assert out.returncode != 0 and "Traceback" not in out.stderr and said in out.stderr, out.stderr


def test_gcs_link_streams_to_its_own_port_and_answers_there():
    import socket as _socket

    gcs_port = free_udp_port()
    sock = _socket.socket(_socket.AF_INET, _socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", gcs_port))
    sock.settimeout(3.0)
    gcs_in = free_udp_port()
    try:
        with running_stub(1, speed_factor=2.0, gcs_link=True, gcs_out_port=gcs_port, gcs_in_base=gcs_in) as srv:
            assert srv.ports[0]["gcs_listen"] == gcs_in and srv.ports[0]["gcs_target"] == gcs_port
            parser = mav.MAVLink(None)
            seen = set()
            end = time.monotonic() + 3
            while "HEARTBEAT" not in seen and time.monotonic() < end:
                seen |= {m.get_type() for m in parser.parse_buffer(sock.recv(4096)) or []}
            assert "HEARTBEAT" in seen
            enc = mav.MAVLink(None, 255, 190)
            sock.sendto(mav.MAVLink_param_request_read_message(1, 1, b"MAV_SYS_ID", -1).pack(enc), ("127.0.0.1",
                                                                                                    gcs_in))
            end = time.monotonic() + 3
            while "PARAM_VALUE" not in seen and time.monotonic() < end:
                seen |= {m.get_type() for m in parser.parse_buffer(sock.recv(4096)) or []}
            assert "PARAM_VALUE" in seen                                   # answered on the GCS link
    finally:
        sock.close()
