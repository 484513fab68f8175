"""How a stub vehicle answers commands and parameters as PX4 1.16's commander and MAVLink
receiver do (docs/px4-behaviour.md): arming and its refusals, mode switches (the double
ACK of a refused OFFBOARD), take-off, land, RTL, message intervals, parameter reads and
writes. The Commander acts on its vehicle only through sitl_stub.interface.Commandable."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mav

from px4wire import px4
from sitl_stub.link import Link
from sitl_stub.params import MODEL_FIELDS, model_values

if TYPE_CHECKING:
    from sitl_stub.interface import Commandable
    from sitl_stub.telemetry import Telemetry

ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = (mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_TEMPORARILY_REJECTED,
                                                         mav.MAV_RESULT_DENIED, mav.MAV_RESULT_UNSUPPORTED,
                                                         mav.MAV_RESULT_FAILED)
FORCE_MAGIC = 21196


class Commander:
    """A vehicle's commander and MAVLink receiver for commands and parameters."""

    def __init__(self, v: Commandable, streams: Telemetry):
        self.v, self.streams = v, streams

    def command(self, cmd: int, p: tuple[float, ...], link: Link, now: float) -> None:
        """Answer COMMAND_LONG or COMMAND_INT `cmd` with parameters p (param1 .. param7) from `link`."""
        v = self.v
        C = mav
        if cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            self._arm(p, link, now)
        elif cmd == C.MAV_CMD_DO_SET_MODE:
            self._set_mode_cmd(p, link, now)
        elif cmd == C.MAV_CMD_NAV_TAKEOFF:
            home_alt = v.world.homes_lla[v.i, 2]
            alt = v.params["MIS_TAKEOFF_ALT"] if math.isnan(p[6]) else max(0.5, p[6] - home_alt)
            v.takeoff_alt_m = alt
            v.ack(link, cmd, ACCEPTED)
            v.set_mode(px4.TAKEOFF_MODE)
        elif cmd == C.MAV_CMD_NAV_LAND:
            v.ack(link, cmd, ACCEPTED)
            v.set_mode(px4.LAND_MODE)
        elif cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            v.ack(link, cmd, ACCEPTED)
            v.set_mode(px4.RTL_MODE)
        elif cmd == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = not math.isnan(p[1]) and link.set_interval(_int(p[0]), p[1], now)
            v.ack(link, cmd, ACCEPTED if ok else DENIED)
        elif cmd == C.MAV_CMD_REQUEST_MESSAGE:
            msg = self.streams.message(_int(p[0]), now)
            v.ack(link, cmd, ACCEPTED if msg is not None else DENIED)
            if msg is not None:
                link.send(msg)
        elif cmd == C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            v.ack(link, cmd, ACCEPTED)
            link.send(self.streams.autopilot_version())
        else:
            v.ack(link, cmd, UNSUPPORTED)      # never ignored


    def _arm(self, p: tuple[float, ...], link: Link, now: float) -> None:
        v = self.v
        cmd = mav.MAV_CMD_COMPONENT_ARM_DISARM
        force = _int(p[1]) == FORCE_MAGIC
        if p[0] >= 0.5:
            if v.armed:
                return v.ack(link, cmd, ACCEPTED)
            if not force and v.deny_arm:
                v.statustext(mav.MAV_SEVERITY_CRITICAL, "Arming denied: Preflight Fail: accel sensor 0 missing")
                return v.ack(link, cmd, DENIED)
            if not force and not v.ekf_ready(now):
                v.statustext(mav.MAV_SEVERITY_CRITICAL, "Arming denied: Resolve system health failures first")
                return v.ack(link, cmd, TEMP_REJECTED)
            if not force and v.mode == px4.OFFBOARD_MODE and not v.stream_ok(now):
                v.statustext(mav.MAV_SEVERITY_CRITICAL, "Arming denied: offboard signal not available")
                return v.ack(link, cmd, TEMP_REJECTED)
            v.arm(now)
            if v.mode == px4.OFFBOARD_MODE:
                v.apply_setpoint_now()
            return v.ack(link, cmd, ACCEPTED)
        if not v.armed:
            return v.ack(link, cmd, ACCEPTED)
        if v.in_air and not force:
            v.statustext(mav.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return v.ack(link, cmd, DENIED)
        v.disarm("Disarmed by external command")
        v.ack(link, cmd, ACCEPTED)


    def _set_mode_cmd(self, p: tuple[float, ...], link: Link, now: float) -> None:
        v = self.v
        cmd = mav.MAV_CMD_DO_SET_MODE
        main, sub = _int(p[1]), _int(p[2])
        v.ack(link, cmd, ACCEPTED)             # PX4's MAVLink receiver answers first ...
        if main == px4.OFFBOARD:
            if v.armed and not v.stream_ok(now):
                v.statustext(mav.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not available")
                return v.ack(link, cmd, TEMP_REJECTED)   # ... then the commander's real result
            v.set_mode(px4.OFFBOARD_MODE)
            v.apply_setpoint_now()
        elif main == px4.AUTO and sub in (px4.AUTO_LOITER, px4.AUTO_LAND, px4.AUTO_RTL, px4.AUTO_TAKEOFF):
            if sub == px4.AUTO_TAKEOFF and v.takeoff_alt_m <= 0:
                v.takeoff_alt_m = v.params["MIS_TAKEOFF_ALT"]
            v.set_mode(px4.custom_mode(main, sub))
        elif main in (px4.POSCTL, px4.ALTCTL, px4.MANUAL, px4.STABILIZED):
            v.set_mode(px4.custom_mode(main))
        else:
            return v.ack(link, cmd, UNSUPPORTED)
        v.ack(link, cmd, ACCEPTED)


    def param_request_list(self, link: Link) -> None:
        v = self.v
        for name in v.params.names:
            link.send(v.params.message(name))


    def param_request_read(self, msg: mav.MAVLink_message, link: Link) -> None:
        v = self.v
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if msg.param_index >= 0 and not name:
            if msg.param_index < len(v.params.names):
                link.send(v.params.message(v.params.names[msg.param_index]))
            return
        if name in v.params.values:
            link.send(v.params.message(name))


    def param_set(self, msg: mav.MAVLink_message) -> None:
        v = self.v
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        name = name.rstrip("\x00")
        if v.params.set(name, msg.param_value, msg.param_type):
            if v.world.params.model == "px4" and (name in MODEL_FIELDS or name.startswith("SIH_")):
                v.world.set_vehicle_params(v.i, model_values(v.params))
            msg_out = v.params.message(name)
            for lk in v.links:                   # PX4 broadcasts the new value
                lk.send(msg_out)


def _int(x: float, default: int = -1) -> int:
    """A command parameter as an integer; NaN (unused) becomes `default`."""
    return default if math.isnan(x) else int(round(x))
