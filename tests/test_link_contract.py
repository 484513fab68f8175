"""The link's contract (gcs.link.requests): every request returns its result or raises one
typed error naming the vehicle: LinkTimeout (nothing answered), CommandRejected (the code
and what the vehicle said), LinkLost (the transport failed, with its cause); the generic
waiter; the handler table; transport failures logged with their cause."""

import asyncio
import os
import tty

import pytest
from pymavlink.dialects.v20 import common as mav

from gcs.errors import CommandRejected, LinkLost, LinkTimeout
from gcs.link.urls import Endpoint, parse
from gcs.link.vehicle import VehicleLink
from tests.stubkit import ORIGIN, free_udp_port, running_stub
from tests.test_link import _vehicle_frames

pytestmark = pytest.mark.timeout(60)


async def _stub_link(srv, i=0):
    link = VehicleLink(f"UAV{i + 1}", Endpoint("udpin", "127.0.0.1", srv.out_ports[i]), ORIGIN, None,
                       expect_sysid=i + 1)
    link.time_scale = srv.cfg.speed_factor
    await link.open()
    await link.wait_heartbeat(5)
    link.heartbeat()                       # a ground station heard: the vehicle sends it its STATUSTEXT
    await asyncio.sleep(0.1)
    return link


def test_a_refused_command_raises_with_its_code_and_what_the_vehicle_said():
    """The stub, like PX4, refuses to arm until its estimator is ready, and says why."""
    async def go(srv):
        link = await _stub_link(srv)
        with pytest.raises(CommandRejected) as e:
            await link.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert e.value.vehicle == "UAV1" and e.value.result == mav.MAV_RESULT_TEMPORARILY_REJECTED
        assert "Arming denied" in e.value.reason and "TEMPORARILY_REJECTED" in e.value.reason
        assert str(e.value).startswith("vehicle UAV1: COMPONENT_ARM_DISARM rejected (Arming denied")
        # accept=None: any answer is returned, as set_mode does before it trusts the HEARTBEAT
        got = await link.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, accept=None)
        assert got == mav.MAV_RESULT_TEMPORARILY_REJECTED
        with pytest.raises(CommandRejected, match="UAV1: DO_SET_CAM_TRIGG_DIST rejected .*UNSUPPORTED"):
            await link.command(mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, 1)
        link.close()
    with running_stub(1, speed_factor=1.0) as srv:
        asyncio.run(go(srv))


def test_a_mode_the_vehicle_will_not_take_is_a_rejection_with_its_reason():
    """OFFBOARD armed without setpoints: PX4 (and the stub) ACKs twice, accepted then
    temporarily rejected, and says so; set_mode waits for the HEARTBEAT, then raises."""
    async def go(srv):
        link = await _stub_link(srv)
        while True:                                           # armed once the estimator is ready
            try:
                await link.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                break
            except CommandRejected:
                await asyncio.sleep(0.2)
        with pytest.raises(CommandRejected, match="UAV1: switch to OFFBOARD rejected .*Offboard"):
            await link.set_mode(0x00060000, 1.0)
        link.close()
    with running_stub(1, speed_factor=4.0) as srv:
        asyncio.run(go(srv))


def test_silence_is_a_timeout_that_names_the_vehicle_the_request_and_the_tries():
    async def go():
        port = free_udp_port()
        peer = await asyncio.get_running_loop().create_datagram_endpoint(asyncio.DatagramProtocol,
                                                                         local_addr=("127.0.0.1", port))
        link = VehicleLink("UAV9", parse(f"udpout://127.0.0.1:{port}"), ORIGIN, None)
        await link.open()
        with pytest.raises(LinkTimeout, match=r"vehicle UAV9: no answer to NAV_LAND after 3 tries of 0.05 s") as e:
            await link.command(mav.MAV_CMD_NAV_LAND, timeout_s=0.05, tries=3)
        assert (e.value.what, e.value.tries) == ("NAV_LAND", 3)
        with pytest.raises(LinkTimeout, match="UAV9: no answer to PARAM_REQUEST_READ COM_OF_LOSS_T after 2 tries"):
            await link.param("COM_OF_LOSS_T", timeout_s=0.05, tries=2)
        with pytest.raises(LinkTimeout, match="UAV9: no answer to HEARTBEAT"):
            await link.expect("HEARTBEAT", timeout_s=0.05)
        for bad in (0, -1):                                  # a requested 0 is not the default
            with pytest.raises(ValueError, match="tries must be at least 1"):
                await link.command(mav.MAV_CMD_NAV_LAND, tries=bad)
        link.close()
        peer[0].close()
    asyncio.run(go())


def test_expect_waits_for_the_message_that_matches():
    async def go(srv):
        link = await _stub_link(srv)
        hb = await link.expect("HEARTBEAT", lambda m: m.get_srcSystem() == 1, timeout_s=3.0)
        assert hb.get_type() == "HEARTBEAT"
        pos = await link.expect("GLOBAL_POSITION_INT", timeout_s=3.0)
        assert abs(pos.lat * 1e-7 - ORIGIN[0]) < 0.01
        with pytest.raises(LinkTimeout):                      # the stub never sends a HEARTBEAT of a GCS
            await link.expect("HEARTBEAT", lambda m: m.type == mav.MAV_TYPE_GCS, timeout_s=0.5)
        assert not link._listeners["HEARTBEAT"]               # nothing left behind
        link.close()
    with running_stub(1, speed_factor=1.0) as srv:
        asyncio.run(go(srv))


def test_a_tcp_connection_closed_by_the_vehicle_fails_the_request_with_its_cause():
    async def go():
        enc = mav.MAVLink(None, 1, 1)
        hang_up = asyncio.Event()

        async def vehicle(reader, writer):
            for f in _vehicle_frames(enc):
                writer.write(f)
            await hang_up.wait()
            writer.close()
        server = await asyncio.start_server(vehicle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        link = VehicleLink("TCP1", parse(f"tcp://127.0.0.1:{port}"), ORIGIN, None)
        await link.open()
        await link.wait_heartbeat(3)
        asyncio.get_running_loop().call_later(0.2, hang_up.set)
        with pytest.raises(LinkLost, match=f"vehicle TCP1: link lost \\(tcp:127.0.0.1:{port} closed by the other"):
            await link.command(mav.MAV_CMD_NAV_LAND, timeout_s=1.0, tries=5)
        assert any("link lost" in n for n in link.notices)
        with pytest.raises(LinkLost):                         # and every later request at once
            await link.param("COM_OF_LOSS_T")
        link.close()
        server.close()
    asyncio.run(go())


def test_a_serial_port_that_goes_away_is_reported_with_its_cause():
    """The pseudo-terminal's other end closed (a radio unplugged): reads fail, and the link
    says so instead of going quiet (its reader thread once ended without a word)."""
    async def go(master, name):
        link = VehicleLink("SER", parse(f"serial://{name}:57600"), ORIGIN, None)
        await link.open()
        os.write(master, _vehicle_frames(mav.MAVLink(None, 7, 1))[0])
        await link.wait_heartbeat(3)
        os.close(master)
        for _ in range(100):
            if link.failure:
                break
            await asyncio.sleep(0.02)
        assert link.failure and link.failure.startswith(f"serial {name} read failed")
        assert any(n.startswith("SER: link lost: serial") for n in link.notices)
        link.close()
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    try:
        asyncio.run(go(master, os.ttyname(slave)))           # go closes the master
    finally:
        os.close(slave)


def test_a_udp_error_is_logged_once_with_its_cause():
    """Datagrams to a port nobody listens on: loopback answers ICMP port unreachable,
    which reaches the link as a socket error; it goes into the event log once."""
    async def go():
        link = VehicleLink("UAV5", parse(f"udpout://127.0.0.1:{free_udp_port()}"), ORIGIN, None)
        await link.open()
        for _ in range(5):
            link.heartbeat()
            await asyncio.sleep(0.05)
        errors = [n for n in link.notices if "UDP error" in n]
        assert len(errors) == 1 and "UAV5" in errors[0] and "refused" in errors[0].lower(), link.notices
        assert link.failure is None                           # the link stays: its age tells the flight
        link.close()
    asyncio.run(go())


def test_every_handled_message_type_exists_and_has_its_handler():
    for msg_type, method in VehicleLink.HANDLERS.items():
        assert hasattr(mav, f"MAVLINK_MSG_ID_{msg_type}"), msg_type
        assert callable(getattr(VehicleLink, method)), method
