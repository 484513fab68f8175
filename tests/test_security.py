"""MAVLink 2 signing on both sides, and a ground station that flies only its own systems.
pymavlink plays the attacker: unsigned, wrongly signed, and replayed frames."""

import asyncio
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from gcs.errors import GcsError  # noqa: E402
from gcs.link.urls import Endpoint  # noqa: E402
from gcs.link.vehicle import VehicleLink  # noqa: E402
from px4wire import px4, signing  # noqa: E402
from px4wire.errors import WireError  # noqa: E402
from sitl_stub.link import Link  # noqa: E402
from tests.stubkit import ORIGIN, Client, running_stub, wait_for  # noqa: E402

pytestmark = pytest.mark.timeout(150)
KEY = bytes(range(32))


def _key_file(tmp_path, text: str, mode: int = 0o600):
    p = tmp_path / "key"
    p.write_text(text)
    p.chmod(mode)
    return p


def test_key_files_hex_or_passphrase_and_the_refusals(tmp_path):
    assert signing.load_key(_key_file(tmp_path, KEY.hex() + "\n")) == KEY
    import hashlib
    assert signing.load_key(_key_file(tmp_path, "correct horse")) == hashlib.sha256(b"correct horse").digest()
    for text, mode, why in (("secret", 0o644, "readable by other users"), ("  \n", 0o600, "empty")):
        with pytest.raises(WireError, match=why):
            signing.load_key(_key_file(tmp_path, text, mode))
    with pytest.raises(WireError, match="cannot read"):
        signing.load_key(tmp_path / "missing")


def test_the_stubs_fast_signed_frames_are_pymavlinks():
    frames = []
    link = Link(1, frames.append)
    link.enable_signing(KEY, 3)
    ref = mav.MAVLink(None, srcSystem=1, srcComponent=mav.MAV_COMP_ID_AUTOPILOT1)
    ref.signing.secret_key, ref.signing.sign_outgoing, ref.signing.link_id = KEY, True, 3
    ref.signing.timestamp = link.mav.signing.timestamp
    for msg in (mav.MAVLink_heartbeat_message(2, 12, 157, 393216, 3, 3),
                mav.MAVLink_global_position_int_message(1234, 473977420, 85455940, 500000, 12000, -120, 340, 0, 9000)):
        ref.seq = link.mav.seq
        want = msg.pack(ref)
        assert link._frame(msg) == bytes(want)
    rx = mav.MAVLink(None)
    signing.enable(rx, KEY)
    assert rx.decode(bytearray(want)).get_type() == "GLOBAL_POSITION_INT"


def _attacker(server, key=None):
    """A pymavlink sender aimed at vehicle 0's listening port, from a socket of its own."""
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{server.ports[0]['offboard_listen']}", source_system=255,
                                      dialect="common")
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    return conn


def _rogue_try_everything(conn) -> None:
    for _ in range(3):
        conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)
        main, sub = px4.decode_mode(px4.OFFBOARD_MODE)
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub,
                                   0, 0, 0, 0)
        conn.mav.command_long_send(1, 1, mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 20)
        conn.mav.set_position_target_local_ned_send(0, 1, 1, mav.MAV_FRAME_LOCAL_NED, px4.TYPE_MASK_VELOCITY,
                                                    0, 0, 0, 5, 0, -1, 0, 0, 0, 0, 0)
        time.sleep(0.1)


def test_a_signed_stub_obeys_only_correctly_signed_fresh_frames(tmp_path):
    with running_stub(1, signing_key=KEY, ekf_ready_s=0.2) as server:
        v = server.vehicles[0]
        legit = Client(server, heartbeat=False)
        legit.conn.setup_signing(KEY, sign_outgoing=True)
        legit.heartbeat()
        hb = legit.recv("HEARTBEAT", 3.0)
        assert hb is not None and legit.mav.signing.goodsig_count > 0      # its telemetry is signed
        assert wait_for(lambda: v.ekf_ready(server.now()), 5.0)
        # no key, then the wrong key: nothing they send is obeyed
        link = server.endpoints[0].links[0]
        for key in (None, bytes(32)):
            before = link.rx_bad
            rogue = _attacker(server, key)
            _rogue_try_everything(rogue)
            # every one of its 15 frames has arrived and been refused (no time left to chance)
            assert wait_for(lambda before=before: link.rx_bad >= before + 15, 3.0), (key, link.rx_bad - before)
            assert not v.armed and v.mode == px4.HOLD_MODE and v.last_sp_time == float("-inf"), key
            assert v.pos[2] > -0.5 and not v.in_air, key                   # still on the ground
            rogue.close()
        # the key holder arms; a replay of its ARM after it disarmed is refused
        arm = legit.mav.command_long_encode(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        arm_frame = bytes(arm.pack(legit.mav))
        legit.conn.write(arm_frame)
        assert wait_for(lambda: v.armed, 3.0)
        acks = legit.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert acks and acks[-1].result == mav.MAV_RESULT_ACCEPTED and not v.armed
        replay = _attacker(server)
        for _ in range(3):
            replay.write(arm_frame)
            time.sleep(0.1)
        time.sleep(0.3)
        assert not v.armed
        replay.close()
        legit.close()


def _sender(port: int, sysid: int, key=None):
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=sysid, dialect="common")
    conn.mav.srcComponent = 1
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    return conn


def _telemetry(conn, lat=473977420) -> None:
    conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, px4.HOLD_MODE, 3)
    conn.mav.global_position_int_send(1000, lat, 85455940, 500000, 0, 0, 0, 0, 0)


def test_the_ground_station_rejects_unsigned_telemetry_and_names_the_key():
    async def go():
        link = VehicleLink("UAV1", Endpoint("udpin", "127.0.0.1", 0), ORIGIN, None, signing_key=KEY)
        await link.open()
        port = link.local_port
        unsigned, wrong = _sender(port, 1), _sender(port, 1, bytes(32))
        for _ in range(5):
            _telemetry(unsigned)
            _telemetry(wrong)
            await asyncio.sleep(0.05)
        with pytest.raises(GcsError, match="UAV1.*no heartbeat.*rejected.*signing key"):
            await link.wait_heartbeat(0.3)
        assert link.state.sysid is None and link.state.lla is None
        good = _sender(port, 1, KEY)
        _telemetry(good)
        await link.wait_heartbeat(2.0)
        await asyncio.sleep(0.1)
        assert link.state.sysid == 1 and link.state.lla is not None
        # a replayed signed frame (an old position) is refused: its timestamp is not newer
        old = bytes(good.mav.global_position_int_encode(1000, 470000000, 85455940, 500000, 0, 0, 0, 0, 0)
                    .pack(good.mav))
        good.write(old)
        await asyncio.sleep(0.1)
        assert link.state.lla[0] == pytest.approx(47.0)
        _telemetry(good)                                  # newer frames move it on
        await asyncio.sleep(0.1)
        bad_before = link._rx.signing.badsig_count
        good.write(old)
        await asyncio.sleep(0.1)
        assert link.state.lla[0] == pytest.approx(47.397742) and link._rx.signing.badsig_count == bad_before + 1
        # frames the link sends are signed: a keyed pymavlink parser accepts them
        rx = mav.MAVLink(None)
        signing.enable(rx, KEY)
        msg = mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, 8, 0, 0, 4, 3).pack(link._tx)
        assert rx.decode(bytearray(msg)).get_type() == "HEARTBEAT"
        for c in (unsigned, wrong, good):
            c.close()
        link.close()
    asyncio.run(go())


def test_the_ground_station_flies_only_the_named_system_and_ignores_the_rest():
    async def go():
        link = VehicleLink("UAV1", Endpoint("udpin", "127.0.0.1", 0), ORIGIN, None, expect_sysid=3)
        await link.open()
        port = link.local_port
        stranger, ours = _sender(port, 7), _sender(port, 3)
        _telemetry(stranger, lat=473000000)
        await asyncio.sleep(0.1)
        assert link.state.sysid is None
        _telemetry(ours)
        await link.wait_heartbeat(2.0)
        await asyncio.sleep(0.1)
        lla = link.state.lla
        for _ in range(5):
            _telemetry(stranger, lat=470000000)           # somebody else's position: never ours
            await asyncio.sleep(0.02)
        assert link.state.sysid == 3 and link.state.lla == lla
        assert link.ignored.get(7, 0) >= 5
        assert any("ignoring traffic from system 7" in n for n in link.notices)
        stranger.close()
        ours.close()
        link.close()
    asyncio.run(go())


def test_a_signed_flight_end_to_end(tmp_path, paper_doc):
    """gcs fly with a key file (relative to the mission): the bundled stub gets the same
    file, the flight completes, and every frame in the tlog is signed."""
    from tests.test_fly import _fly_doc

    _key_file(tmp_path, "formation passphrase")
    from tests.conftest import cut_short, low

    doc = dict(low(paper_doc), sim=dict(paper_doc["sim"], duration_s=6), flight=dict(paper_doc["flight"],
                                                                                     signing_key_file="key"))
    proc, out = _fly_doc(tmp_path, doc)
    assert cut_short(proc), proc.stderr + proc.stdout            # 6 s of formation: completed, not arrived
    events = (out / "events.log").read_text()
    assert "MAVLink 2 signed" in events and "finished: landed and disarmed" in events
    raw = (out / "flight.tlog").read_bytes()
    conn = mavutil.mavlink_connection(str(out / "flight.tlog"))
    n = signed = 0
    while (m := conn.recv_match()) is not None:
        if m.get_type() == "BAD_DATA":
            continue
        n += 1
        signed += bool(m.get_header().incompat_flags & mav.MAVLINK_IFLAG_SIGNED)
    assert raw and n > 100 and signed == n
