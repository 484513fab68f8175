"""One MAVLink link of a stub vehicle: bytes in, messages out, and its stream schedule.

No sockets here (DESIGN.md lesson 1): `feed(data)` parses a datagram, `send(msg)` packs
and hands the bytes to the sink the transport gave. Telemetry streams are scheduled
per link on simulated time, as PX4 keeps rates per link.
"""

from __future__ import annotations

from typing import Callable

from pymavlink.dialects.v20 import common as mav

M = mav
# PX4 1.16's default rates on the offboard link (PX4-OFFBOARD.md), Hz
DEFAULT_RATES_HZ = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 8.0,
}


class _Sink:
    """File-like adapter so pymavlink's own send() packs, counts the sequence and signs."""

    def __init__(self, write: Callable[[bytes], None]):
        self.write = write


class Link:
    def __init__(self, sysid: int, write: Callable[[bytes], None], name: str = "offboard"):
        self.name = name
        self.mav = mav.MAVLink(_Sink(write), srcSystem=sysid, srcComponent=mav.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True            # bad bytes become BAD_DATA, never an exception
        self.gcs_heard = False                    # PX4 sends STATUSTEXT only after a GCS HEARTBEAT
        self.interval_s = {mid: 1.0 / hz for mid, hz in DEFAULT_RATES_HZ.items()}
        self.next_due: dict[int, float] = {}
        self.rx_bad = 0
        self.rx_ok = 0

    def feed(self, data: bytes) -> list:
        """Parse one datagram; returns the valid messages (bad frames are counted and dropped)."""
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:                          # pymavlink can still raise on pathological input
            self.mav.buf = bytearray()
            self.mav.buf_index = 0
            self.rx_bad += 1
            return []
        good = [m for m in msgs if m.get_type() != "BAD_DATA"]
        self.rx_bad += len(msgs) - len(good)
        self.rx_ok += len(good)
        return good

    def send(self, msg) -> None:
        try:
            self.mav.send(msg)
        except OSError:
            pass                                   # a peer that is gone: PX4 keeps flying

    def set_interval(self, msg_id: int, interval_us: float, now: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops, 0 restores the default, else the interval."""
        if interval_us < 0:
            self.interval_s.pop(msg_id, None)
            return True
        if interval_us == 0:
            if msg_id not in DEFAULT_RATES_HZ:
                self.interval_s.pop(msg_id, None)
                return True
            self.interval_s[msg_id] = 1.0 / DEFAULT_RATES_HZ[msg_id]
        else:
            self.interval_s[msg_id] = interval_us * 1e-6
        self.next_due[msg_id] = now
        return True

    def due(self, now: float) -> list[int]:
        """Message ids whose stream is due at `now`; advances their schedule."""
        out = []
        for mid, iv in self.interval_s.items():
            t = self.next_due.get(mid, now)
            if now + 1e-9 >= t:
                out.append(mid)
                # keep the average rate exact; after a long stall, restart rather than burst
                self.next_due[mid] = t + iv if now - t < iv else now + iv
        return out
