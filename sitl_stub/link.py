"""One MAVLink link of a stub vehicle: bytes in, messages out, and its stream schedule.

No sockets here (docs/architecture.md rule 3): `feed(data)` parses a datagram, `send(msg)` packs
and hands the bytes to the sink the transport gave. Telemetry streams are scheduled
per link on simulated time, as PX4 keeps rates per link.
"""

from __future__ import annotations

import contextlib
import hashlib
import struct
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mav

from px4wire.frames import parse_datagram

try:                                               # the C CRC pymavlink itself uses when present
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:                                # pragma: no cover
    _mcrf4xx = None  # type: ignore[assignment]  # pure-Python CRC then

M = mav
# PX4 1.16's default rates on the offboard link (docs/px4-behaviour.md), Hz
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


# Telemetry packed here rather than by pymavlink's generic path (the stub's hot loop);
# byte-identical to pymavlink's frames, signed or not (tests/test_stub_link.py).
_FAST_IDS = {M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
             M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE,
             M.MAVLINK_MSG_ID_GPS_RAW_INT}
_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIG = struct.Struct("<BQ")
# PX4 with signing on accepts only RADIO_STATUS unsigned (from a telemetry radio)
ACCEPT_UNSIGNED = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS})
_MTU_PAYLOAD = 1400        # PX4 fills a UDP datagram up to about the MTU before sending


class _Sink:
    """File-like adapter so pymavlink's own send() packs, counts the sequence and signs;
    frames are collected and leave as one datagram per flush, as PX4's UDP link does."""

    def __init__(self, write: Callable[[bytes], None]):
        self._write = write
        self.buf = bytearray()

    def write(self, frame: bytes) -> None:
        if len(self.buf) + len(frame) > _MTU_PAYLOAD:
            self.flush()
        self.buf += frame

    def flush(self) -> None:
        if self.buf:
            data = bytes(self.buf)
            self.buf.clear()
            self._write(data)


class Link:
    def __init__(self, sysid: int, write: Callable[[bytes], None], name: str = "offboard"):
        self.name = name
        self._sink = _Sink(write)
        self.mav = mav.MAVLink(self._sink, srcSystem=sysid, srcComponent=mav.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True            # bad bytes become BAD_DATA, never an exception
        self.gcs_heard = False                    # PX4 sends STATUSTEXT only after a GCS HEARTBEAT
        self.interval_s = {mid: 1.0 / hz for mid, hz in DEFAULT_RATES_HZ.items()}
        self.next_due: dict[int, float] = {}
        self._earliest = 0.0                      # no stream is due before this
        self.rx_bad = 0
        self.rx_ok = 0

    def enable_signing(self, key: bytes, link_id: int) -> None:
        """MAVLink 2 signing on this link: sign all, accept only signed (px4wire.signing)."""
        from px4wire import signing

        signing.enable(self.mav, key, link_id, ACCEPT_UNSIGNED)

    def feed(self, data: bytes) -> list:
        """Parse one datagram on its own; returns the valid messages (bad frames are counted
        and dropped)."""
        good, bad = parse_datagram(self.mav, data)
        self.rx_bad += bad
        self.rx_ok += len(good)
        return good

    def send(self, msg: mav.MAVLink_message) -> None:
        """Queue msg; it leaves at the next flush() (or when the datagram is full)."""
        try:
            if type(msg).id in _FAST_IDS and _mcrf4xx is not None:
                self._sink.write(self._frame(msg))
            else:
                self.mav.send(msg)
        except OSError:
            pass                                   # a peer that is gone: PX4 keeps flying

    def _frame(self, msg) -> bytes:
        """MAVLink 2 frame of msg, as pymavlink's _pack makes it (trailing zeros trimmed)."""
        cls = type(msg)
        payload = cls.unpacker.pack(*[getattr(msg, f) for f in cls.ordered_fieldnames])
        plen = len(payload)
        while plen > 1 and payload[plen - 1] == 0:
            plen -= 1
        m = self.mav
        sg = m.signing
        head = _HEADER.pack(0xFD, plen, 1 if sg.sign_outgoing else 0, 0, m.seq, m.srcSystem, m.srcComponent,
                            cls.id & 0xFFFF, cls.id >> 16)
        body = head + payload[:plen]
        crc = _mcrf4xx(body[1:] + bytes((cls.crc_extra,)), 0xFFFF)
        m.seq = (m.seq + 1) % 256
        m.total_packets_sent += 1
        frame = body + _CRC.pack(crc)
        if sg.sign_outgoing:                       # as MAVLink_message.sign_packet does
            frame += _SIG.pack(sg.link_id, sg.timestamp)[:7]
            frame += hashlib.sha256(sg.secret_key + frame).digest()[:6]
            sg.timestamp += 1
        m.total_bytes_sent += len(frame)
        return frame

    def flush(self) -> None:
        with contextlib.suppress(OSError):
            self._sink.flush()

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
        self._earliest = now
        return True

    def due(self, now: float) -> list[int]:
        """Message ids whose stream is due at `now`; advances their schedule."""
        if now + 1e-9 < self._earliest:
            return []
        out = []
        earliest = float("inf")
        nd = self.next_due
        for mid, iv in self.interval_s.items():
            t = nd.get(mid, now)
            if now + 1e-9 >= t:
                out.append(mid)
                # keep the average rate exact; after a long stall, restart rather than burst
                t = t + iv if now - t < iv else now + iv
                nd[mid] = t
            earliest = min(earliest, t)
        self._earliest = earliest
        return out
