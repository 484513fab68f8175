"""The PX4 behaviours the stub imitates, checked by the same test on the stub and on real
PX4 1.16 SITL (marker px4; PX4 from $PX4_SITL or the shared build, skipped without):
the OFFBOARD switch rule, the latched UDP partner, parameters, stream rates, offboard
loss and COM_OBL_RC_ACT, and MAVSDK's set-then-start flow."""

from __future__ import annotations

import asyncio
import os
import socket
import struct
import time

import pytest
from pymavlink import mavutil

from px4wire import px4
from tests.px4kit import Client, start_px4, start_stub

M = mavutil.mavlink
PX4_INSTANCE = 9                     # ports 14549 / 14589: clear of the flight tests' 0..8
pytestmark = pytest.mark.timeout(240)


@pytest.fixture(scope="module", params=["stub", pytest.param("px4", marks=pytest.mark.px4)])
def target(request):
    t = start_stub() if request.param == "stub" else start_px4(PX4_INSTANCE)
    yield t
    t.stop()


@pytest.fixture
def client(target):
    c = Client(target)
    assert c.wait(lambda s: s.msg("HEARTBEAT") is not None and s.msg("GLOBAL_POSITION_INT") is not None, 20), \
        f"{target.kind}: no telemetry"
    # speak first: pymavlink's udpin sends nothing until it has heard the vehicle, and the
    # vehicle's partner is whoever it hears first (the partner test depends on it)
    c.c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    time.sleep(0.2)
    yield c
    if c.armed:                                      # leave the vehicle disarmed on the ground, in hold,
        c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)      # for the next test
    if c.mode != px4.HOLD_MODE:
        c.command(M.MAV_CMD_DO_SET_MODE, 1, px4.AUTO, px4.AUTO_LOITER)
    c.close()


def _ready_to_arm(c: Client) -> None:
    """Estimator ready (PX4 rejects arming for a few seconds after boot)."""
    assert c.wait(lambda s: not s.armed, 10)
    end = time.monotonic() + 20
    while time.monotonic() < end:
        if c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED:
            return
        time.sleep(1.0)
    pytest.fail(f"{c.t.kind}: never accepted ARM")


def _set_param(c: Client, name: str, value: float, int32: bool = False) -> None:
    t0 = time.monotonic()
    carried = struct.unpack("<f", struct.pack("<i", int(value)))[0] if int32 else float(value)
    c.c.mav.param_set_send(c.t.sysid, 1, name.encode(), carried,
                           M.MAV_PARAM_TYPE_INT32 if int32 else M.MAV_PARAM_TYPE_REAL32)
    assert c.wait(lambda s: any(p.param_id == name for p in s.since(t0, "PARAM_VALUE")), 3), name


def test_arming_rules_and_auto_disarm(client):
    """Disarmed, the switch to OFFBOARD is accepted with no setpoint, but arming in OFFBOARD
    is then refused until setpoints flow; armed in hold on the ground, the vehicle
    disarms itself COM_SPOOLUP_TIME + COM_DISARM_PRFLT after arming (commander's
    handleAutoDisarm), timed on the vehicle's clock between its "Armed by" and "Disarmed by"
    texts; later only where PX4's disarm() said "Disarming denied: not landed" meanwhile
    (its land detector not yet sure: the hysteresis holds and it disarms when it is)."""
    c = client
    assert c.wait(lambda s: not s.armed, 10)
    time.sleep(1.5)                                  # no setpoint younger than COM_OF_LOSS_T
    c.set_offboard()
    assert c.wait(lambda s: s.mode == px4.OFFBOARD_MODE, 2), f"{c.t.kind}: mode {c.mode:#x}"
    assert c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) != M.MAV_RESULT_ACCEPTED
    assert not c.armed
    assert c.command(M.MAV_CMD_DO_SET_MODE, 1, px4.AUTO, px4.AUTO_LOITER) == M.MAV_RESULT_ACCEPTED
    assert c.wait(lambda s: s.mode == px4.HOLD_MODE, 2)
    _set_param(c, "COM_DISARM_PRFLT", 4.0)
    try:
        t0 = time.monotonic()
        _ready_to_arm(c)
        assert c.wait(lambda s: s.armed, 2)
        assert c.wait(lambda s: not s.armed, 12), f"{c.t.kind}: still armed on the ground"
        text = lambda start: lambda m: m.text.startswith(start)  # noqa: E731
        # the text may trail the heartbeat: wait for it
        c.wait(lambda s: any(map(text("Disarmed by auto preflight disarming"), s.since(t0, "STATUSTEXT"))), 2)
        armed = c.vehicle_s_at(t0, text("Armed by"), "STATUSTEXT")
        disarmed = c.vehicle_s_at(t0, text("Disarmed by auto preflight disarming"), "STATUSTEXT")
        assert armed and disarmed, f"{c.t.kind}: no arming or disarming text"
        held_s = disarmed[1] - armed[1]
        denied = any(m.text.startswith("Disarming denied") for m in c.since(armed[0], "STATUSTEXT"))
        assert held_s >= 4.8 and (held_s <= 5.4 or denied), f"{c.t.kind}: disarmed {held_s:.2f} s after arming"
    finally:
        _set_param(c, "COM_DISARM_PRFLT", 10.0)


def test_offboard_needs_one_fresh_setpoint_and_no_warm_up(client):
    """Armed: the switch is refused with no setpoint younger than COM_OF_LOSS_T (1 s), and
    accepted with a single setpoint sent 0.1 s before (commander's offboard check)."""
    c = client
    _ready_to_arm(c)
    assert c.wait(lambda s: s.armed, 3)
    c.velocity(0, 0, 0)
    time.sleep(1.6)                                  # that setpoint is now too old
    c.set_offboard()
    time.sleep(0.5)
    assert c.mode != px4.OFFBOARD_MODE, f"{c.t.kind}: OFFBOARD accepted on a stale setpoint"
    c.velocity(0, 0, 0)
    time.sleep(0.1)
    c.set_offboard()
    assert c.wait(lambda s: s.mode == px4.OFFBOARD_MODE, 2), f"{c.t.kind}: one fresh setpoint was not enough"


def test_the_udp_partner_is_latched_from_the_first_datagram(client, target):
    """Garbage from another local port neither takes the telemetry away from the ground
    station nor gets any of it (PX4's mavlink_receiver initialises its partner once)."""
    c = client
    rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rogue.bind(("127.0.0.1", 0))
    rogue.settimeout(0.05)
    rng = __import__("random").Random(3)
    for _ in range(300):
        rogue.sendto(bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 200))), ("127.0.0.1", target.vehicle_port))
    t0 = time.monotonic()
    got = 0
    while time.monotonic() - t0 < 2.0:
        try:
            rogue.recvfrom(65536)
            got += 1
        except TimeoutError:
            pass
    rogue.close()
    assert got == 0, f"{target.kind}: {got} datagrams went to the rogue sender"
    assert len(c.since(t0, "GLOBAL_POSITION_INT")) > 40, f"{target.kind}: the ground station lost its stream"


def _param(c: Client, name: str, tries: int = 3):
    """PARAM_VALUE for name, asking up to `tries` times (a request can be lost, as any
    ground station knows: PX4's parser can still be inside a garbage frame)."""
    for _ in range(tries):
        t0 = time.monotonic()
        c.c.mav.param_request_read_send(c.t.sysid, 1, name.encode(), -1)
        if c.wait(lambda s, t0=t0: any(p.param_id == name for p in s.since(t0, "PARAM_VALUE")), 1.0):
            return [p for p in c.since(t0, "PARAM_VALUE") if p.param_id == name][-1]
    return None


def test_parameters_read_and_set_bytewise(client):
    c = client
    loss_t = _param(c, "COM_OF_LOSS_T")
    assert loss_t is not None and loss_t.param_type == M.MAV_PARAM_TYPE_REAL32
    assert loss_t.param_value == pytest.approx(1.0)
    vel_p = _param(c, "MPC_XY_VEL_P_ACC")
    assert vel_p is not None and vel_p.param_value == pytest.approx(1.8)       # the model's own parameters too
    act = _param(c, "COM_OBL_RC_ACT")
    assert act is not None and act.param_type == M.MAV_PARAM_TYPE_INT32
    old = struct.unpack("<i", struct.pack("<f", act.param_value))[0]
    want = 4 if old != 4 else 5
    t0 = time.monotonic()
    c.c.mav.param_set_send(c.t.sysid, 1, b"COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", want))[0],
                           M.MAV_PARAM_TYPE_INT32)
    assert c.wait(lambda s: any(p.param_id == "COM_OBL_RC_ACT" and struct.unpack("<i", struct.pack("<f",
                                                                                                   p.param_value))[0]
                                == want for p in s.since(t0, "PARAM_VALUE")), 3)


def test_set_message_interval_sets_the_rate(client):
    c = client
    assert c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                     100_000) == M.MAV_RESULT_ACCEPTED
    time.sleep(0.5)
    t0 = time.monotonic()
    time.sleep(3.0)
    hz = len(c.since(t0, "GLOBAL_POSITION_INT")) / 3.0
    c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0)      # back to the default
    assert 8.0 <= hz <= 12.0, f"{c.t.kind}: {hz:.1f} Hz"
    assert c.command(999) == M.MAV_RESULT_UNSUPPORTED                                       # never ignored


def test_offboard_loss_runs_com_obl_rc_act(client):
    """Airborne in OFFBOARD, the setpoints stop: about COM_OF_LOSS_T later the vehicle runs
    COM_OBL_RC_ACT (4: land), then lands and disarms by itself."""
    c = client
    _set_param(c, "COM_OBL_RC_ACT", 4, int32=True)
    stop = {"run": True, "vd": 0.0}

    def stream():
        while stop["run"]:
            c.velocity(0, 0, stop["vd"])
            time.sleep(0.05)

    th = __import__("threading").Thread(target=stream, daemon=True)
    th.start()
    try:
        time.sleep(0.3)
        _ready_to_arm(c)
        c.set_offboard()
        assert c.wait(lambda s: s.mode == px4.OFFBOARD_MODE, 3)
        stop["vd"] = -1.5
        assert c.wait(lambda s: s.msg("GLOBAL_POSITION_INT").relative_alt > 4000, 15), f"{c.t.kind}: did not climb"
        stop["vd"] = 0.0
        time.sleep(1.0)
    finally:
        stop["run"] = False
        th.join(1)
    t_stop = time.monotonic()
    assert c.wait(lambda s: s.mode == px4.LAND_MODE, 3.0), f"{c.t.kind}: mode {c.mode:#x} after offboard loss"
    # when: the "Failsafe activated" text, sent at once (HEARTBEAT shows the mode only at 1 Hz)
    with c.lock:
        texts = [t for t, m in c.log if t >= t_stop and m.get_type() == "STATUSTEXT" and "ailsafe" in m.text]
    assert texts, f"{c.t.kind}: no failsafe STATUSTEXT"
    dt = texts[0] - t_stop
    assert 0.8 <= dt <= 1.5, f"{c.t.kind}: failsafe after {dt:.2f} s"
    assert c.wait(lambda s: not s.armed, 30), f"{c.t.kind}: did not land and disarm"


mavsdk = pytest.importorskip("mavsdk")


def test_mavsdk_set_then_start_flow(target):
    """MAVSDK's ordinary flow: one set_velocity_ned, then offboard.start(), accepted."""
    from mavsdk.asyncio import Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.component_type import ComponentType
    from mavsdk.plugins.telemetry import FlightMode

    port = int(target.url.rsplit(":", 1)[1])

    async def go():
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await m.first_autopilot(timeout_s=20)
            assert system is not None, "no autopilot discovered"
            action, offboard, tel = ActionAsync(system), OffboardAsync(system), TelemetryAsync(system)
            for _ in range(20):
                try:
                    await action.arm()
                    break
                except Exception:
                    await asyncio.sleep(1.0)
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await offboard.start()
            end = asyncio.get_running_loop().time() + 3.0
            mode = await tel.flight_mode()
            while mode != FlightMode.OFFBOARD and asyncio.get_running_loop().time() < end:
                await asyncio.sleep(0.1)
                mode = await tel.flight_mode()
            await offboard.stop()
            await action.disarm()
            return mode

    mode = asyncio.run(asyncio.wait_for(go(), 90))
    assert mode == FlightMode.OFFBOARD


if os.environ.get("PX4KIT_DEBUG"):                   # pragma: no cover
    print("px4 parity tests loaded")
