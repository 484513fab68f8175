"""The stub behaves like PX4 1.16 on the wire (docs/px4-behaviour.md), checked with pymavlink."""

import random
import struct
import threading
import time

import numpy as np
import pymap3d
import pytest
from pymavlink.dialects.v20 import common as mav

from px4wire import px4
from sitl_stub.params import DEFAULTS
from tests.stubkit import Client, Streamer, fuzzed_frames, running_stub, wait_for

K = 5.0                     # speed factor: simulated seconds per real second
pytestmark = pytest.mark.timeout(60)


def ready_client(srv, index=0) -> Client:
    c = Client(srv, index)
    assert c.recv("HEARTBEAT", 5) is not None
    assert wait_for(lambda: srv.now() > srv.cfg.ekf_ready_s + 0.1, 5)
    return c


def results(acks):
    return [a.result for a in acks]


def mode_of(c: Client, timeout=3.0, cond=None):
    hb = c.recv("HEARTBEAT", timeout, cond=cond)
    return None if hb is None else hb.custom_mode


def take_off_offboard(c: Client, stream: Streamer, alt=5.0):
    """Arm and climb in OFFBOARD with the stream that is already running."""
    assert wait_for(lambda: c.server.now() > c.server.cfg.ekf_ready_s + 1.2, 5)
    assert results(c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1))[-1] == mav.MAV_RESULT_ACCEPTED
    assert results(c.command(mav.MAV_CMD_DO_SET_MODE, 1, px4.OFFBOARD, 0))[-1] == mav.MAV_RESULT_ACCEPTED
    stream.vel_ned = (0.0, 0.0, -2.0)
    assert wait_for(lambda: c.server.world.state.pos_ned_m[0, 2] < -alt, 10)
    stream.vel_ned = (0.0, 0.0, 0.0)


def test_boot_identity_and_mode_layout():
    with running_stub(1, speed_factor=K) as srv:
        c = Client(srv)
        hb = c.recv("HEARTBEAT", 5)
        assert (hb.type, hb.autopilot) == (mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4)
        assert hb.base_mode == 29 and hb.custom_mode == 0x03040000 == px4.HOLD_MODE
        assert hb.system_status == mav.MAV_STATE_STANDBY
        assert px4.mode_name(hb.custom_mode) == "AUTO.LOITER"
        assert px4.decode_mode(0x00060000) == (px4.OFFBOARD, 0) and px4.mode_name(0x06040000) == "AUTO.LAND"
        assert c.recv("HEARTBEAT", 3).get_srcSystem() == 1


def test_arming_denied_until_estimator_ready_then_accepted():
    with running_stub(1, speed_factor=K) as srv:
        c = Client(srv)
        assert c.recv("HEARTBEAT", 5) is not None
        k = c.mark()
        assert results(c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == [mav.MAV_RESULT_TEMPORARILY_REJECTED]
        texts = "".join(m.text for _, m in c.all("STATUSTEXT", k))
        assert "Arming denied: Resolve system health failures first" in texts
        assert wait_for(lambda: srv.now() > 3.2, 5)
        assert results(c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == [mav.MAV_RESULT_ACCEPTED]
        assert c.recv("HEARTBEAT", 3, cond=lambda m: m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED) is not None


def test_offboard_refused_armed_without_stream_accepted_with_one():
    with running_stub(1, speed_factor=K) as srv:
        c = ready_client(srv)
        assert results(c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == [mav.MAV_RESULT_ACCEPTED]
        k = c.mark()
        acks = results(c.command(mav.MAV_CMD_DO_SET_MODE, 1, px4.OFFBOARD, 0))
        assert acks == [mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED]      # the two ACKs
        assert any("Switching to Offboard is currently not available" in m.text for _, m in c.all("STATUSTEXT", k))
        assert mode_of(c) == px4.HOLD_MODE
        with Streamer(c):
            t0 = srv.now()
            assert wait_for(lambda: srv.now() > t0 + 1.3, 5)          # about a second of setpoints
            assert results(c.command(mav.MAV_CMD_DO_SET_MODE, 1, px4.OFFBOARD, 0)) == [mav.MAV_RESULT_ACCEPTED] * 2
            assert mode_of(c, cond=lambda m: m.custom_mode == px4.OFFBOARD_MODE) == px4.OFFBOARD_MODE


def test_disarmed_switch_accepted_then_arming_refused_until_setpoints_flow():
    with running_stub(1, speed_factor=K) as srv:
        c = ready_client(srv)
        assert results(c.command(mav.MAV_CMD_DO_SET_MODE, 1, px4.OFFBOARD, 0))[-1] == mav.MAV_RESULT_ACCEPTED
        assert mode_of(c, cond=lambda m: m.custom_mode == px4.OFFBOARD_MODE) == px4.OFFBOARD_MODE
        assert results(c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == [mav.MAV_RESULT_TEMPORARILY_REJECTED]
        with Streamer(c):
            t0 = srv.now()
            assert wait_for(lambda: srv.now() > t0 + 1.3, 5)
            assert results(c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == [mav.MAV_RESULT_ACCEPTED]


@pytest.mark.parametrize("action,expected", [(5, px4.HOLD_MODE), (4, px4.LAND_MODE), (0, px4.custom_mode(px4.POSCTL))])
def test_offboard_loss_failsafe(action, expected):
    with running_stub(1, speed_factor=K, params={"COM_OBL_RC_ACT": action}) as srv:
        c = ready_client(srv)
        with Streamer(c) as stream:
            take_off_offboard(c, stream)
            k = c.mark()
        last_sp = stream.last_sent_sim_s
        fs = c.recv("STATUSTEXT", 5, cond=lambda m: "Failsafe activated" in m.text, since=k)
        assert fs is not None and fs.severity == mav.MAV_SEVERITY_CRITICAL
        delay = srv.now() - last_sp
        assert 1.0 <= delay <= 1.0 + 0.35, delay                       # COM_OF_LOSS_T = 1 s (+ a tick or two)
        hb = c.recv("HEARTBEAT", 3, cond=lambda m: m.custom_mode != px4.OFFBOARD_MODE)
        assert hb.custom_mode == expected and hb.system_status == mav.MAV_STATE_CRITICAL
        if expected == px4.HOLD_MODE:
            time.sleep(1.5)                                                 # brake from the climb, settle
            z0 = srv.world.state.pos_ned_m[0, 2]
            time.sleep(0.4)
            assert abs(srv.world.state.pos_ned_m[0, 2] - z0) < 0.1 and z0 < -4.0   # holds altitude
        else:
            assert wait_for(lambda: srv.world.state.pos_ned_m[0, 2] > -0.05, 10)   # descends and lands


def test_parameters_read_and_set_bytewise():
    with running_stub(1, speed_factor=K) as srv:
        c = Client(srv)
        k = c.mark()
        c.mav.param_request_list_send(1, 1)
        assert wait_for(lambda: len(c.all("PARAM_VALUE", k)) >= len(DEFAULTS), 5)
        got = {m.param_id: m for _, m in c.all("PARAM_VALUE", k)}
        assert set(got) == set(DEFAULTS) and all(m.param_count == len(DEFAULTS) for m in got.values())
        rc = got["COM_OBL_RC_ACT"]
        assert rc.param_type == mav.MAV_PARAM_TYPE_INT32
        assert struct.unpack("<i", struct.pack("<f", rc.param_value))[0] == 0         # bytewise, not converted
        assert got["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
        carried = struct.unpack("<f", struct.pack("<i", 5))[0]
        k = c.mark()
        c.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", carried, mav.MAV_PARAM_TYPE_INT32)
        echo = c.recv("PARAM_VALUE", 3, cond=lambda m: m.param_id == "COM_OBL_RC_ACT", since=k)
        assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 5
        assert srv.vehicles[0].params["COM_OBL_RC_ACT"] == 5
        k = c.mark()
        c.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
        assert c.recv("PARAM_VALUE", 3, cond=lambda m: m.param_id == "COM_OF_LOSS_T", since=k).param_value == 1.0


def _rate_hz(c: Client, name: str, since: int) -> float:
    stamps = [m.time_boot_ms for _, m in c.all(name, since)]
    return (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e3)


def test_default_rates_and_message_interval_honoured():
    with running_stub(1, speed_factor=2.0) as srv:
        c = Client(srv)
        k = c.mark()
        t0 = srv.now()
        assert c.pump_until(lambda: srv.now() > t0 + 2.0, 5)
        assert _rate_hz(c, "ATTITUDE", k) == pytest.approx(100, rel=0.05)
        assert _rate_hz(c, "GLOBAL_POSITION_INT", k) == pytest.approx(50, rel=0.05)
        assert _rate_hz(c, "LOCAL_POSITION_NED", k) == pytest.approx(30, rel=0.05)
        assert results(c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 100_000)) == [0]
        k = c.mark()
        t0 = srv.now()
        assert c.pump_until(lambda: srv.now() > t0 + 2.0, 5)
        assert _rate_hz(c, "ATTITUDE", k) == pytest.approx(10, rel=0.1)
        c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, -1)
        c.pump_until(lambda: False, 0.2)
        k = c.mark()
        c.pump_until(lambda: False, 0.3)
        assert c.all("ATTITUDE", k) == []
        c.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 0)         # back to default
        k = c.mark()
        c.pump_until(lambda: False, 0.5)
        assert len(c.all("ATTITUDE", k)) > 50


def test_other_system_ignored_unknown_command_unsupported_timesync_answered():
    with running_stub(2, speed_factor=K) as srv:
        c = ready_client(srv, 0)
        assert c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, target=2) == []      # sysid 2 is elsewhere
        assert not srv.world.armed.any()
        assert results(c.command(mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, 1)) == [mav.MAV_RESULT_UNSUPPORTED]
        k = c.mark()
        c.mav.timesync_send(0, 123456789)
        ts = c.recv("TIMESYNC", 3, since=k)
        assert ts.ts1 == 123456789 and ts.tc1 > 0


def test_takeoff_hold_land_and_auto_disarm():
    with running_stub(1, speed_factor=K) as srv:
        c = ready_client(srv)
        home = c.recv("HOME_POSITION", 5)
        assert results(c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == [0]
        assert results(c.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"),
                                 home.altitude / 1e3 + 6.0)) == [0]
        assert c.recv("HEARTBEAT", 3, cond=lambda m: m.custom_mode == px4.TAKEOFF_MODE) is not None
        assert c.recv("HEARTBEAT", 15, cond=lambda m: m.custom_mode == px4.HOLD_MODE
                      and m.system_status == mav.MAV_STATE_ACTIVE) is not None
        gp = c.recv("GLOBAL_POSITION_INT", 2)
        assert gp.relative_alt / 1e3 == pytest.approx(6.0, abs=0.3)
        assert c.recv("EXTENDED_SYS_STATE", 2).landed_state == mav.MAV_LANDED_STATE_IN_AIR
        assert results(c.command(mav.MAV_CMD_NAV_LAND)) == [0]
        assert c.recv("EXTENDED_SYS_STATE", 20, cond=lambda m: m.landed_state == mav.MAV_LANDED_STATE_ON_GROUND)
        t_land = srv.now()
        hb = c.recv("HEARTBEAT", 5, cond=lambda m: not m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None and 1.5 <= srv.now() - t_land <= 3.5                     # COM_DISARM_LAND = 2 s


def test_preflight_auto_disarm():
    """PX4's commander counts COM_SPOOLUP_TIME + COM_DISARM_PRFLT from arming."""
    with running_stub(1, speed_factor=K, params={"COM_DISARM_PRFLT": 3.0, "COM_SPOOLUP_TIME": 1.5}) as srv:
        c = ready_client(srv)
        k = c.mark()
        assert results(c.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == [0]
        msg = c.recv("STATUSTEXT", 8, cond=lambda m: "auto preflight disarming" in m.text, since=k)
        assert msg is not None and 4.4 <= srv.now() - srv.vehicles[0].arm_time <= 5.0
        assert not srv.world.armed[0]


def test_geodetic_positions_share_one_reference_and_local_origins_differ():
    spawns = np.array([[0.0, 0.0], [30.0, -40.0]])
    with running_stub(2, speed_factor=K, spawns_ned_m=spawns) as srv:
        lat0, lon0, alt0 = srv.cfg.origin_lla
        for i in range(2):
            c = Client(srv, i)
            gp = c.recv("GLOBAL_POSITION_INT", 5)
            n, e, d = pymap3d.geodetic2ned(gp.lat / 1e7, gp.lon / 1e7, gp.alt / 1e3, lat0, lon0, alt0)
            np.testing.assert_allclose([n, e], spawns[i], atol=0.05)
            lp = c.recv("LOCAL_POSITION_NED", 5)
            np.testing.assert_allclose([lp.x, lp.y, lp.z], 0.0, atol=1e-6)                 # its own origin
            c.close()


def test_body_frame_velocity_setpoint():
    with running_stub(1, speed_factor=K) as srv:
        c = ready_client(srv)
        with Streamer(c) as stream:
            take_off_offboard(c, stream, alt=3.0)
            srv.world.yaw_rad[0] = np.pi / 2                                             # facing east
            p0 = srv.world.state.pos_ned_m[0].copy()
            stream.vel_ned = (0, 0, 0)
            stream.client.velocity(2.0, 0.0, 0.0, frame=mav.MAV_FRAME_BODY_NED)
            stream_frame_body = [2.0, 0.0, 0.0]
            for _ in range(20):
                c.velocity(*stream_frame_body, frame=mav.MAV_FRAME_BODY_NED)
                time.sleep(0.01)
            stream.stop()
            time.sleep(0.05)
            moved = srv.world.state.pos_ned_m[0] - p0
            assert moved[1] > 0.1 and abs(moved[0]) < moved[1]


def test_fuzzed_input_leaves_every_vehicle_answering():
    with running_stub(2, speed_factor=K) as srv:
        victim, other = Client(srv, 0), ready_client(srv, 1)
        enc = mav.MAVLink(None, 255, 190)
        good = [m.pack(enc) for m in (
            mav.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
            mav.MAVLink_command_long_message(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0),
            mav.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 0x0DC7, 0, 0, 0, 1, 2, 3, 0, 0, 0, 0, 0),
            mav.MAVLink_param_set_message(1, 1, b"COM_OF_LOSS_T", 0.5, 9),
            mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))]
        sock = victim.conn.port
        addr = ("127.0.0.1", srv.ports[0]["offboard_listen"])
        for frame in fuzzed_frames(random.Random(1234), good):
            sock.sendto(frame, addr)
        time.sleep(0.3)
        assert srv.errors == []
        for c in (victim, other):                 # the very next request is answered
            k = c.mark()
            c.mav.param_request_read_send(c.target, 1, b"MAV_SYS_ID", -1)
            assert c.recv("PARAM_VALUE", 3, since=k) is not None
            assert c.recv("HEARTBEAT", 3) is not None
        assert srv.vehicles[0].links[0].rx_bad > 0


def test_a_switch_to_hold_at_speed_brakes_like_px4():
    """OFFBOARD at 4.4 m/s north, then AUTO.LOITER (a pilot's switch, another ground
    station, COM_OBL_RC_ACT 5): PX4 1.16 SIH brakes at up to 2.9 m/s2 (MPC_ACC_HOR 3) and
    stops 7.2 m on (docs/px4-behaviour.md); the stub within MPC_ACC_HOR and 25 % of that
    distance, stopped within 7 s (its step to zero had braked at 8 m/s2)."""
    with running_stub(1, speed_factor=K) as srv:
        c = ready_client(srv)
        with Streamer(c) as stream:
            take_off_offboard(c, stream)
            stream.vel_ned = (4.4, 0.0, 0.0)
            assert wait_for(lambda: abs(srv.world.state.vel_ned_m_s[0, 0] - 4.4) < 0.1, 10)
            time.sleep(2.0 / K)
            rows, t0 = [], srv.now()

            def sample():
                while srv.now() < t0 + 7.0:
                    if srv.vehicles[0].mode == px4.HOLD_MODE:          # from the switch on
                        rows.append((srv.now(), srv.world.state.vel_ned_m_s[0, 0], srv.world.state.pos_ned_m[0, 0]))
                    time.sleep(0.01)
            sampler = threading.Thread(target=sample)
            sampler.start()
            assert results(c.command(mav.MAV_CMD_DO_SET_MODE, 1, px4.AUTO, px4.AUTO_LOITER))[-1] == 0
            stream.stop()
            sampler.join()
    t, vx, x = np.array(rows).T
    keep = np.concatenate([[True], np.diff(t) > 1e-6])
    t, vx, x = t[keep], vx[keep], x[keep]
    t0, x0 = t[0], x[0]
    decel = -np.diff(vx) / np.diff(t)
    assert decel.max() <= DEFAULTS["MPC_ACC_HOR"][1] * 1.1, decel.max()
    assert abs(vx[-1]) < 0.3
    assert x.max() - x0 == pytest.approx(7.2, rel=0.25)
