"""gcs.link: parameters set bytewise over UDP (against the stub), and the TCP and serial
transports (a loopback TCP peer and a pseudo-terminal pair, no hardware)."""

import asyncio
import contextlib
import os
import tty

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from gcs.errors import GcsError, LinkTimeout
from gcs.link.urls import Endpoint, parse
from gcs.link.vehicle import VehicleLink
from tests.stubkit import ORIGIN, await_for, free_udp_port, running_stub

pytestmark = pytest.mark.timeout(60)


def _vehicle_frames(enc):
    return [mav.MAVLink_heartbeat_message(2, 12, 29, 0x03040000, 3, 3).pack(enc)]


def test_param_set_int_bytewise_and_float_against_the_stub():
    async def go(srv):
        link = VehicleLink("UAV1", Endpoint("udpin", "127.0.0.1", srv.out_ports[0]), ORIGIN, None, expect_sysid=1)
        await link.open()
        await link.wait_heartbeat(5)
        assert await link.param_set("COM_OBL_RC_ACT", 5) == 5.0
        assert await link.param_set("COM_OF_LOSS_T", 1.5) == 1.5
        with pytest.raises(LinkTimeout, match="UAV1: no answer to PARAM_REQUEST_READ NOPE after 1 try of 0.2 s"):
            await link.param_set("NOPE", 1, timeout_s=0.2, tries=1)
        with pytest.raises(ValueError, match="tries must be at least 1"):
            await link.param("COM_OBL_RC_ACT", tries=0)
        link.close()
    with running_stub(1, speed_factor=2.0) as srv:
        asyncio.run(go(srv))
        assert srv.vehicles[0].params["COM_OBL_RC_ACT"] == 5
        assert srv.vehicles[0].params["COM_OF_LOSS_T"] == pytest.approx(1.5)


def test_tcp_link_hears_heartbeats_and_gets_acks():
    async def go():
        enc = mav.MAVLink(None, 1, 1)
        parser = mav.MAVLink(None)

        async def vehicle(reader, writer):
            for f in _vehicle_frames(enc):
                writer.write(f)
            half = mav.MAVLink_heartbeat_message(2, 12, 29, 0, 3, 3).pack(enc)
            writer.write(half[:7])                                   # a frame split across reads
            await asyncio.sleep(0.05)
            writer.write(half[7:])
            while True:
                data = await reader.read(1024)
                if not data:
                    return
                for m in parser.parse_buffer(data) or []:
                    if m.get_type() == "COMMAND_LONG":
                        writer.write(mav.MAVLink_command_ack_message(m.command, 0).pack(enc))
        server = await asyncio.start_server(vehicle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        link = VehicleLink("TCP1", parse(f"tcp://127.0.0.1:{port}"), ORIGIN, None)
        await link.open()
        await link.wait_heartbeat(3)
        assert link.state.sysid == 1
        assert await link.command(mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, 1) == 0
        assert await await_for(lambda: link.state.custom_mode == 0, 2.0)   # the split frame arrived whole
        link.close()
        server.close()
    asyncio.run(go())


@pytest.mark.parametrize("name, url, message", [
    ("TCP2", "tcp://127.0.0.1:9", "vehicle TCP2: cannot connect to tcp:127.0.0.1:9"),
    ("SER2", "serial:///dev/does-not-exist:57600", "vehicle SER2: cannot open serial port /dev/does-not-exist")])
def test_a_link_that_cannot_open_is_a_clear_error(name, url, message):
    async def go():
        link = VehicleLink(name, parse(url), ORIGIN, None)
        with pytest.raises(GcsError, match=message):
            await link.open()
    asyncio.run(go())


@contextlib.contextmanager
def _pseudo_terminal():
    """(master fd, the slave's device path) of a raw pseudo-terminal: a serial port."""
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    try:
        yield master, os.ttyname(slave)
    finally:
        os.close(master)
        os.close(slave)


def test_serial_link_over_a_pseudo_terminal():
    async def go(master, name):
        enc = mav.MAVLink(None, 7, 1)
        link = VehicleLink("SER", parse(f"serial://{name}:57600"), ORIGIN, None)
        await link.open()
        os.write(master, _vehicle_frames(enc)[0])
        await link.wait_heartbeat(3)
        assert link.state.sysid == 7
        link.heartbeat()
        loop = asyncio.get_running_loop()
        data = await asyncio.wait_for(loop.run_in_executor(None, os.read, master, 1024), 3)
        got = [m.get_type() for m in mav.MAVLink(None).parse_buffer(data) or []]
        assert got == ["HEARTBEAT"]
        link.close()
    with _pseudo_terminal() as (master, name):
        asyncio.run(go(master, name))


def test_geodesy_puts_spawn_offsets_in_the_common_frame():
    async def go(srv):
        links = [VehicleLink(f"V{i}", Endpoint("udpin", "127.0.0.1", srv.out_ports[i]), ORIGIN, None,
                             expect_sysid=i + 1) for i in range(2)]
        for lk in links:
            await lk.open()
        for lk in links:
            await lk.wait_heartbeat(5)
        assert await await_for(lambda: all(lk.state.pos_ned_m is not None for lk in links), 3.0)
        return [lk.state.pos_ned_m[:2] for lk in links]
    spawns = np.array([[0.0, 0.0], [30.0, -40.0]])
    with running_stub(2, speed_factor=2.0, spawns_ned_m=spawns) as srv:
        pos = asyncio.run(go(srv))
    np.testing.assert_allclose(np.array(pos), spawns, atol=0.05)


def test_timesync_measures_the_links_latency_and_commands_survive_loss():
    """Against the stub with 100 ms each way (simulated, speed factor 2: 50 ms real) and 20 %
    loss: the TIMESYNC round trip gives the one-way latency, a position's age includes it,
    and commands and parameters still get through on retries."""
    from sitl_stub.faults import Faults

    async def go(srv):
        link = VehicleLink("UAV1", Endpoint("udpin", "127.0.0.1", srv.out_ports[0]), ORIGIN, None, expect_sysid=1)
        await link.open()
        await link.wait_heartbeat(5)
        for _ in range(20):
            link.timesync()
            await asyncio.sleep(0.05)
        assert 0.045 < link.state.latency_s < 0.08, link.state.latency_s
        import time
        assert link.state.age_s(time.monotonic(), 2.0) >= link.state.latency_s
        for _ in range(5):
            assert await link.param_set("COM_OBL_RC_ACT", 4) == 4.0
            assert await link.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 33, 20000) == mav.MAV_RESULT_ACCEPTED
        link.close()
    with running_stub(1, speed_factor=2.0, faults=Faults(loss=0.2, latency_s=0.1)) as srv:
        asyncio.run(go(srv))


def test_a_fix_that_waited_in_a_queue_is_as_old_as_the_vehicles_clock_says():
    """Fixes every 0.1 s arriving at once, then one stamped 1.1 s that arrives at 2.0 s (it
    waited 0.9 s in a queue): its age is 0.9 s by the vehicle's clock, not the 0 s since it
    arrived; on a vehicle whose clock runs at twice real time (the stub sped up) the same
    fix is half as old in real seconds."""
    from gcs.link.vehicle import VehicleState

    for rate in (1.0, 2.0):
        s = VehicleState()
        for k in range(11):
            s.clock.append((k * 0.1 * rate, 100.0 + k * 0.1))
        s.clock.append((1.1 * rate, 102.0))
        s.pos_time_s, s.pos_rx_s = 1.1 * rate, 102.0
        assert s.age_s(102.0, rate) == pytest.approx(0.9)
        assert s.age_s(102.5, rate) == pytest.approx(1.4)
        fresh = VehicleState(pos_time_s=1.0, pos_rx_s=101.0, latency_s=0.02)
        fresh.clock.append((1.0, 101.0))
        assert fresh.age_s(101.1) == pytest.approx(0.12)          # no clock evidence: since arrival + latency


def test_the_boot_clocks_running_maximum_is_the_scan_of_its_window():
    """BootClock keeps max(tb - rx * rate) over its last samples incrementally: on random
    jittered samples, with the rate changed now and then, it equals the plain scan."""
    import numpy as np

    from gcs.link.state import BootClock

    rng = np.random.default_rng(3)
    c, rate = BootClock(window=7), 1.0
    for k in range(400):
        c.append((0.02 * k, 100.0 + 0.02 * k + rng.exponential(0.01)))
        if k % 97 == 0:
            rate = float(rng.choice([1.0, 2.0, 5.0]))
        scan = max(tb - rx * rate for tb, rx in c.samples)
        assert c.best(rate) == scan and len(c) == min(k + 1, 7)


def test_the_reason_for_a_failure_is_the_newest_warning_not_an_info_text():
    """PX4 says "Armed by external command" (info) on every arm: a later refusal must be
    explained by the newest warning or worse, and by nothing when there is none."""
    async def go():                                  # a link belongs to an event loop
        link = VehicleLink("UAV1", Endpoint("udpin", "127.0.0.1", 0), ORIGIN, None, expect_sysid=1)
        assert link.last_text() is None
        link.state.texts.append((1.0, mav.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available"))
        link.state.texts.append((2.0, mav.MAV_SEVERITY_INFO, "Armed by external command"))
        assert link.last_text() == "Switching to Offboard is currently not available"
        link.state.texts.clear()
        link.state.texts.append((2.0, mav.MAV_SEVERITY_INFO, "Armed by external command"))
        assert link.last_text() is None
    asyncio.run(go())


def test_two_vehicles_on_one_port_each_hear_and_answer_their_own():
    """the stub serving two vehicles on one UDP port (--shared-port, as one
    radio carries several), and two links on one connection sharing one socket: each
    link takes its own system's telemetry and nobody else's, a parameter set through one
    reaches only that vehicle, an arm through one arms only that vehicle, and neither
    reports the other as stray traffic."""
    async def go(srv):
        ep = Endpoint("udpin", "127.0.0.1", srv.out_ports[0])
        links = [VehicleLink(f"V{i + 1}", ep, ORIGIN, None, expect_sysid=i + 1) for i in range(2)]
        await links[0].open(links)
        for lk in links:
            await lk.wait_heartbeat(5)
        assert await await_for(lambda: all(lk.state.pos_ned_m is not None for lk in links), 3.0)
        assert [lk.state.sysid for lk in links] == [1, 2]
        np.testing.assert_allclose([lk.state.pos_ned_m[:2] for lk in links], [[0.0, 0.0], [30.0, -40.0]], atol=0.05)
        assert await links[1].param_set("MPC_XY_VEL_P_ACC", 1.2) == pytest.approx(1.2)
        assert srv.vehicles[1].params["MPC_XY_VEL_P_ACC"] == pytest.approx(1.2)
        assert srv.vehicles[0].params["MPC_XY_VEL_P_ACC"] == pytest.approx(1.8)
        while srv.now() < srv.cfg.ekf_ready_s + 0.5:
            await asyncio.sleep(0.05)
        assert await links[0].command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED
        assert await await_for(lambda: links[0].state.armed, 3.0)        # its heartbeat says so
        assert srv.world.armed.tolist() == [True, False]
        assert links[0].state.armed and not links[1].state.armed
        assert all(not lk.notices for lk in links), [lk.notices for lk in links]
        for lk in links:
            lk.close()
    spawns = np.array([[0.0, 0.0], [30.0, -40.0]])
    port = free_udp_port()
    with running_stub(2, out_ports=[port, port], speed_factor=2.0, spawns_ned_m=spawns, shared_port=True) as srv:
        assert len({p["offboard_listen"] for p in srv.ports}) == 1
        asyncio.run(go(srv))


def test_vehicles_sharing_a_connection_must_each_name_their_sysid(paper_doc):
    from gcs.errors import MissionError
    from gcs.mission import parse

    for v in paper_doc["vehicles"]:
        v["connection"] = "udpin:0.0.0.0:14550"
    with pytest.raises(MissionError, match=r"^vehicles\[0\]\.sysid: vehicles UAV1, UAV2, UAV3 share connection"):
        parse(paper_doc)
    for k, v in enumerate(paper_doc["vehicles"]):
        v["sysid"] = k + 1
    assert [v.sysid for v in parse(paper_doc).vehicles] == [1, 2, 3]


def test_two_vehicles_on_one_serial_radio_each_take_their_own_frames():
    """Over serial: one telemetry radio (a pseudo-terminal), systems 7 and 8 on
    it, two links sharing the port; each link latches its own system, and what each sends
    goes out on the one port addressed from the ground station."""
    async def go(master, name):
        url = parse(f"serial://{name}:57600")
        links = [VehicleLink(f"R{s}", url, ORIGIN, None, expect_sysid=s) for s in (7, 8)]
        await links[0].open(links)
        os.write(master, _vehicle_frames(mav.MAVLink(None, 8, 1))[0] + _vehicle_frames(mav.MAVLink(None, 7, 1))[0])
        for lk in links:
            await lk.wait_heartbeat(3)
        assert [lk.state.sysid for lk in links] == [7, 8] and all(not lk.notices for lk in links)
        links[1].heartbeat()
        loop = asyncio.get_running_loop()
        data = await asyncio.wait_for(loop.run_in_executor(None, os.read, master, 1024), 3)
        assert [m.get_type() for m in mav.MAVLink(None).parse_buffer(data) or []] == ["HEARTBEAT"]
        for lk in links:
            lk.close()
    with _pseudo_terminal() as (master, name):
        asyncio.run(go(master, name))
