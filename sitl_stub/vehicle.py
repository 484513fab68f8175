"""One stub vehicle's PX4 behaviour (docs/px4-behaviour.md): modes, arming, commands, offboard
and its failsafe, landing, auto-disarm, parameters and telemetry. The commander, the auto
modes and the telemetry streams are parts of their own, each given the vehicle through the
interface sitl_stub.interface declares for it.

It reads and writes its row of the World's arrays and answers on its Links; time is
simulated seconds passed in by the caller (docs/architecture.md rule 9). No sockets.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mav

from px4wire import px4
from sitl_stub.automodes import AutoModes
from sitl_stub.commands import Commander
from sitl_stub.link import Link
from sitl_stub.params import ParamTable, model_values
from sitl_stub.telemetry import Telemetry
from sitl_stub.world import TelemetryFrame, World

BRAKE_FROM_M_S = 0.5          # faster than this at a switch to a position mode, the vehicle brakes first


class Px4Vehicle:
    def __init__(self, index: int, sysid: int, world: World, params: ParamTable | None = None,
                 ekf_ready_s: float = 3.0):
        self.i, self.sysid, self.world = index, sysid, world
        self.params = params or ParamTable({"MAV_SYS_ID": sysid})
        self.ekf_ready_s = ekf_ready_s
        if world.params.model == "px4":
            world.set_vehicle_params(index, model_values(self.params))
        self.links: list[Link] = []
        self.mode = px4.HOLD_MODE                  # PX4 multicopter boots in AUTO.LOITER
        self.failsafe = False
        self.landed_state = mav.MAV_LANDED_STATE_ON_GROUND
        self.arm_time = -math.inf
        self.touchdown_time: float | None = None
        self.took_off = False
        self.last_sp_time = -math.inf
        self.takeoff_alt_m = 0.0
        self.muted = False                         # fault: a vehicle that never answers
        self.deny_arm = False                      # fault: a preflight check that fails
        self.flyaway: tuple[float, float, float] | None = None   # fault: (from s, vn, ve): in OFFBOARD
        self.mode_switch: tuple[float, int] | None = None        # fault: (at s, custom mode): out of OFFBOARD
        self.brake: tuple[float,
                          np.ndarray] | None = None       # braking into a hold: (since s, velocity at the switch)
        # it flies (vn, ve) m/s whatever it is sent (a bad estimate, a frame bug); modes still work
        self.now = 0.0
        # its parts, each given the vehicle through its own interface (sitl_stub.interface)
        self.streams = Telemetry(self)
        self.commander = Commander(self, self.streams)
        self.auto = AutoModes(self)

    # ------------------------------------------------------------------ helpers
    @property
    def armed(self) -> bool:
        return bool(self.world.armed[self.i])

    @property
    def pos(self) -> np.ndarray:
        return self.world.state.pos_ned_m[self.i]

    @property
    def in_air(self) -> bool:
        return self.landed_state in (mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_TAKEOFF,
                                     mav.MAV_LANDED_STATE_LANDING)

    def ekf_ready(self, now: float) -> bool:
        return now >= self.ekf_ready_s

    def stream_ok(self, now: float) -> bool:
        """PX4 1.16's condition for OFFBOARD (commander's offboard check): the latest setpoint
        is younger than COM_OF_LOSS_T. One setpoint is enough; there is no warm-up."""
        return now - self.last_sp_time <= self.params["COM_OF_LOSS_T"]

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT on every link that has heard a GCS; texts over 50 bytes go in chunks
        sharing an id, as MAVLink 2 defines."""
        raw = text.encode()
        chunks = [raw[k:k + 50] for k in range(0, len(raw), 50)] or [b""]
        if len(chunks) > 1 and len(chunks[-1]) == 50:
            chunks.append(b"")                      # a short last chunk marks the end
        self._text_id = (getattr(self, "_text_id", 0) % 65535) + 1
        text_id = self._text_id if len(chunks) > 1 else 0
        for link in self.links:
            if link.gcs_heard:
                for seq, chunk in enumerate(chunks):
                    link.send(mav.MAVLink_statustext_message(severity, chunk, text_id, seq))

    def ack(self, link: Link, command: int, result: int) -> None:
        link.send(mav.MAVLink_command_ack_message(command, result))

    def set_mode(self, mode: int) -> None:
        if mode != self.mode:
            self.mode = mode
            self.failsafe = False
            if mode in (px4.HOLD_MODE, px4.LAND_MODE, px4.RTL_MODE, px4.TAKEOFF_MODE) or px4.decode_mode(mode)[0] in (
                    px4.POSCTL, px4.ALTCTL):
                self._hold_here()

    def _hold_here(self) -> None:
        """Hold where it is; a vehicle moving in the air first brakes, as PX4's position
        modes do (brake_step)."""
        p = self.pos.copy()
        self.world.pos_sp[self.i] = p if self.in_air else (p[0], p[1], 0.0)
        self.world.vel_sp[self.i] = 0.0
        v = self.world.state.vel_ned_m_s[self.i, :2].copy()
        self.brake = None
        holds = self.mode == px4.HOLD_MODE or px4.decode_mode(self.mode)[0] in (px4.POSCTL, px4.ALTCTL)
        if holds and self.in_air and np.hypot(*v) > BRAKE_FROM_M_S:
            self.brake = (self.now, v)
            self.world.pos_sp[self.i, :2] = np.nan
            self.world.vel_sp[self.i, :2] = v

    def brake_step(self) -> None:
        """While braking into a hold: the horizontal velocity setpoint ramps from the speed
        at the switch to zero at MPC_ACC_HOR, then the vehicle holds where it is. PX4 1.16
        SIH, from 4.4 m/s in OFFBOARD to AUTO.LOITER: decelerating at up to 2.9 m/s2
        (MPC_ACC_HOR 3, jerk-limited), stopped 7.2 m on after 3.8 s, then within 0.5 m of
        there; the stub so: at most 3 m/s2, 7.6 m (docs/px4-behaviour.md). Its velocity
        step to zero had braked at up to 8 m/s2, which the ground station's monitor read
        as an acceleration violation before the mode switch's heartbeat came."""
        if self.brake is None:
            return
        t0, v0 = self.brake
        a = self.params["MPC_ACC_HOR"]
        left = 1.0 - a * (self.now - t0) / np.hypot(*v0)
        if left > 0.0:
            self.world.vel_sp[self.i, :2] = v0 * left
            return
        self.brake = None
        self.world.vel_sp[self.i, :2] = 0.0
        self.world.pos_sp[self.i, :2] = self.pos[:2]

    def arm(self, now: float) -> None:
        self.world.armed[self.i] = True
        self.arm_time = now
        self.took_off = False
        self._hold_here()
        self.statustext(mav.MAV_SEVERITY_INFO, "Armed by external command")     # commander's arm()

    def disarm(self, reason: str | None = None) -> None:
        self.world.armed[self.i] = False
        self.world.pos_sp[self.i] = (np.nan, np.nan, 0.0)
        self.world.vel_sp[self.i] = 0.0
        if reason:
            self.statustext(mav.MAV_SEVERITY_INFO, reason)

    # ------------------------------------------------------------------ input
    def on_message(self, msg: mav.MAVLink_message, link: Link, now: float) -> None:
        """Handle one parsed message that arrived on `link`."""
        if self.muted:
            return
        t = msg.get_type()
        if t == "HEARTBEAT":
            if msg.type == mav.MAV_TYPE_GCS:
                link.gcs_heard = True
            return
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.sysid):
            return                                 # for another system: ignored
        handler = _HANDLERS.get(t)
        if handler is not None:
            handler(self, msg, link, now)

    def _on_command_long(self, msg, link: Link, now: float) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self.commander.command(msg.command, p, link, now)

    def _on_command_int(self, msg, link: Link, now: float) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z)
        self.commander.command(msg.command, p, link, now)

    def _on_set_position_target_local_ned(self, msg, link: Link, now: float) -> None:
        if msg.coordinate_frame not in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_NED):
            return
        m = msg.type_mask
        pos = np.array([msg.x, msg.y, msg.z], float)
        vel = np.array([msg.vx, msg.vy, msg.vz], float)
        use_pos = np.array([not m & 1, not m & 2, not m & 4])
        use_vel = np.array([not m & 8, not m & 16, not m & 32])
        if msg.coordinate_frame == mav.MAV_FRAME_BODY_NED:        # velocities about the current yaw
            c, s = math.cos(self.world.yaw_rad[self.i]), math.sin(self.world.yaw_rad[self.i])
            vel[:2] = (c * vel[0] - s * vel[1], s * vel[0] + c * vel[1])
            pos[:2] = self.pos[:2] + (c * pos[0] - s * pos[1], s * pos[0] + c * pos[1])
            pos[2] = self.pos[2] + pos[2]
        if not (use_pos.any() or use_vel.any()):
            return
        self.last_sp_time = now
        self._sp = (np.where(use_pos, pos, np.nan), np.where(use_vel, vel, 0.0))
        if self.mode == px4.OFFBOARD_MODE and not self.failsafe:
            self.apply_setpoint_now()

    def _flying_away(self) -> bool:
        fa = self.flyaway
        return fa is not None and self.now >= fa[0] and self.mode == px4.OFFBOARD_MODE and self.in_air

    def apply_setpoint_now(self) -> None:
        sp = getattr(self, "_sp", None)
        if sp is None or not self.armed or self._flying_away():
            return
        pos, vel = sp
        if not self.in_air and vel[2] >= 0 and np.isnan(pos[2]):
            pos = pos.copy()
            pos[2] = 0.0                            # on the ground: stay there until told to climb
        self.world.pos_sp[self.i] = pos
        self.world.vel_sp[self.i] = vel

    def _on_ping(self, msg, link: Link, now: float) -> None:
        if msg.target_system == 0:                 # a ping request: answer it to its sender
            link.send(mav.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_timesync(self, msg, link: Link, now: float) -> None:
        if msg.tc1 == 0:
            link.send(mav.MAVLink_timesync_message(int(now * 1e9), msg.ts1))

    def telemetry(self, now: float, frame: TelemetryFrame) -> None:
        """Every stream that is due, on every link (sitl_stub.telemetry)."""
        self.streams.send_due(now, frame)

    # ------------------------------------------------------------------ time
    def update(self, now: float) -> None:
        """Run PX4's timed logic: take-off, landing, failsafe, auto-disarm."""
        self.now = now
        z = self.pos[2]
        vz = self.world.state.vel_ned_m_s[self.i, 2]
        armed = self.armed
        if armed and z < -0.5:
            if not self.took_off:
                self.took_off = True
            if self.landed_state != mav.MAV_LANDED_STATE_LANDING:
                self.landed_state = mav.MAV_LANDED_STATE_IN_AIR
        self.auto.setpoints(z, armed)
        self.auto.land_detector(now, z, vz, armed)
        self._update_failsafes(now)

    def _update_failsafes(self, now: float) -> None:
        """Offboard loss, and the injected faults: someone else's mode switch, a fly-away."""
        if (self.mode == px4.OFFBOARD_MODE and self.armed and not self.failsafe
                and now - self.last_sp_time > self.params["COM_OF_LOSS_T"]):
            self._offboard_lost()
        if self.mode_switch is not None and now >= self.mode_switch[0] and self.mode == px4.OFFBOARD_MODE:
            self.set_mode(self.mode_switch[1])       # someone else's switch: once
            self.mode_switch = None
        if self.flyaway is not None and self._flying_away() and not self.failsafe:
            self.world.pos_sp[self.i] = (np.nan, np.nan, self.pos[2])
            self.world.vel_sp[self.i] = (self.flyaway[1], self.flyaway[2], 0.0)

    def _offboard_lost(self) -> None:
        """COM_OF_LOSS_T passed without a setpoint: PX4's failsafe runs COM_OBL_RC_ACT."""
        self.statustext(mav.MAV_SEVERITY_CRITICAL, "Failsafe activated")
        act = int(self.params["COM_OBL_RC_ACT"])
        target = {px4.OBL_POSITION: px4.custom_mode(px4.POSCTL), px4.OBL_ALTITUDE: px4.custom_mode(px4.ALTCTL),
                  px4.OBL_RTL: px4.RTL_MODE, px4.OBL_HOLD: px4.HOLD_MODE}.get(act, px4.LAND_MODE)
        self.set_mode(target)
        self.failsafe = True                       # after set_mode, which clears it

_HANDLERS = {
    "COMMAND_LONG": Px4Vehicle._on_command_long,
    "COMMAND_INT": Px4Vehicle._on_command_int,
    "SET_POSITION_TARGET_LOCAL_NED": Px4Vehicle._on_set_position_target_local_ned,
    "PARAM_REQUEST_LIST": lambda v, msg, link, now: v.commander.param_request_list(link),
    "PARAM_REQUEST_READ": lambda v, msg, link, now: v.commander.param_request_read(msg, link),
    "PARAM_SET": lambda v, msg, link, now: v.commander.param_set(msg),
    "TIMESYNC": Px4Vehicle._on_timesync,
    "PING": Px4Vehicle._on_ping,
}
