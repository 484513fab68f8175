"""What a stub vehicle sends: HEARTBEAT with PX4's mode flags and every stream at its rate,
each message as PX4 fills it (docs/px4-behaviour.md). Telemetry reads its vehicle only through
sitl_stub.interface.Streaming."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mav

from px4wire import px4
from sitl_stub.world import TelemetryFrame

if TYPE_CHECKING:
    from sitl_stub.interface import Streaming

_SENSORS = (mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
            | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | mav.MAV_SYS_STATUS_SENSOR_GPS)
_CAPABILITIES = (mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                 | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                 | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2)


class Telemetry:
    """A vehicle's telemetry: HEARTBEAT and every stream each link has asked for."""

    def __init__(self, v: Streaming):
        self.v = v

    def send_due(self, now: float, frame: TelemetryFrame) -> None:
        """Send every stream that is due on every link; frame: this tick's TelemetryFrame."""
        v = self.v
        if v.muted:
            return
        for link in v.links:
            for mid in link.due(now):
                msg = self.message(mid, now, frame)
                if msg is not None:
                    link.send(msg)


    def heartbeat(self) -> mav.MAVLink_heartbeat_message:
        v = self.v
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        main, _ = px4.decode_mode(v.mode)
        base |= {px4.AUTO: 4 | 8 | 16, px4.OFFBOARD: 4 | 8 | 16, px4.POSCTL: 16 | 64 | 8,
                 px4.ALTCTL: 16 | 64}.get(main, 64 | 16)
        if v.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        status = (mav.MAV_STATE_CRITICAL if v.failsafe else
                  mav.MAV_STATE_ACTIVE if v.armed and v.in_air else mav.MAV_STATE_STANDBY)
        return mav.MAVLink_heartbeat_message(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, v.mode, status, 3)


    def message(self, mid: int, now: float, frame: TelemetryFrame | None = None) -> mav.MAVLink_message | None:
        """The message `mid` as this vehicle would send it now (None if it has no such message)."""
        v = self.v
        i = v.i
        w = v.world
        if frame is None:
            frame = TelemetryFrame(w, w.state)
        t_ms = int(now * 1e3) & 0xFFFFFFFF
        if mid == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat()
        if mid == mav.MAVLINK_MSG_ID_ATTITUDE:
            roll, pitch = frame.roll_pitch[i]
            return mav.MAVLink_attitude_message(t_ms, float(roll), float(pitch), float(w.yaw_rad[i]), 0.0, 0.0, 0.0)
        if mid == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            p, vel = frame.est.pos_ned_m[i], frame.est.vel_ned_m_s[i]
            return mav.MAVLink_local_position_ned_message(t_ms, float(p[0]), float(p[1]), float(p[2]),
                                                          float(vel[0]), float(vel[1]), float(vel[2]))
        if mid == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            ll, vel = frame.lat_lon_e7[i], frame.vel_cm_s[i]
            return mav.MAVLink_global_position_int_message(t_ms, int(ll[0]), int(ll[1]), int(frame.alt_mm[i]),
                                                           int(frame.rel_alt_mm[i]), int(vel[0]), int(vel[1]),
                                                           int(vel[2]), int(frame.heading_cdeg[i]))
        return self._status_message(mid, now, frame)


    def _status_message(self, mid: int, now: float, frame: TelemetryFrame) -> mav.MAVLink_message | None:
        """message()'s slower streams: GPS, system status, landed state, home, versions."""
        v = self.v
        i, w = v.i, v.world
        if mid == mav.MAVLINK_MSG_ID_GPS_RAW_INT:
            ready = v.ekf_ready(now)
            ll = frame.lat_lon_e7[i]
            return mav.MAVLink_gps_raw_int_message(int(now * 1e6), 3 if ready else 0, int(ll[0]), int(ll[1]),
                                                   int(frame.alt_mm[i]), 70, 90, int(frame.ground_speed_cm_s[i]),
                                                   65535, 12 if ready else 0)
        if mid == mav.MAVLINK_MSG_ID_SYS_STATUS:
            healthy = _SENSORS | (mav.MAV_SYS_STATUS_PREARM_CHECK if v.ekf_ready(now) else 0)
            if not v.ekf_ready(now):
                healthy &= ~mav.MAV_SYS_STATUS_SENSOR_GPS
            present = _SENSORS | mav.MAV_SYS_STATUS_PREARM_CHECK
            return mav.MAVLink_sys_status_message(present, present, healthy, 250, 16200, -1, 100, 0, 0, 0, 0, 0, 0)
        if mid == mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return mav.MAVLink_extended_sys_state_message(mav.MAV_VTOL_STATE_UNDEFINED, v.landed_state)
        if mid == mav.MAVLINK_MSG_ID_HOME_POSITION:
            h = w.homes_lla[i]
            return mav.MAVLink_home_position_message(int(round(h[0] * 1e7)), int(round(h[1] * 1e7)),
                                                     int(round(h[2] * 1e3)),
                                                     0, 0, 0, [1, 0, 0, 0], 0, 0, 0, int(now * 1e6))
        if mid == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self.autopilot_version()
        if mid == mav.MAVLINK_MSG_ID_PROTOCOL_VERSION:
            return mav.MAVLink_protocol_version_message(200, 100, 200, bytes(8), bytes(8))
        return None


    def autopilot_version(self) -> mav.MAVLink_autopilot_version_message:
        v = self.v
        # flight_sw_version 1.16.0 release (0xFF): PX4's encoding major<<24 | minor<<16 | patch<<8 | type
        return mav.MAVLink_autopilot_version_message(_CAPABILITIES, (1 << 24) | (16 << 16) | 0xFF, 0, 0, 0,
                                                     bytes(8), bytes(8), bytes(8), 0, 0, 1000 + v.sysid, bytes(18))
