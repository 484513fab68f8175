"""The receive path's framing: a UDP datagram split into its MAVLink frames by reading
the headers with struct and checking each CRC with fastcrc (compiled), without decoding
the payloads. The link decodes only the frames it reads (gcs.link.vehicle); the rest are
counted for the link's quality and written to the tlog as the raw bytes they came as.

Why not pymavlink's parser for every frame: at 100 vehicles its pure-Python
parse_char/decode was a third of the ground station's time, most of it on messages no
one reads (docs/performance.md). Signed links keep pymavlink's parser, which checks
signatures.

A frame is (msgid, sysid, compid, seq, start, end): data[start:end] is the whole frame,
header to CRC (and signature). Frame layouts: MAVLink 1 (0xFE, 6-byte header) and
MAVLink 2 (0xFD, 10-byte header, a 13-byte signature when incompat flag 1 is set).
"""

from __future__ import annotations

import struct

from fastcrc import crc16
from pymavlink.dialects.v20 import common as mav

V1, V2 = 0xFE, 0xFD
_CRC_EXTRA = {msgid: cls.crc_extra for msgid, cls in mav.mavlink_map.items()}
NAMES = {msgid: cls.msgname for msgid, cls in mav.mavlink_map.items()}
_mcrf4xx = crc16.mcrf4xx                       # MAVLink's X.25 CRC (CRC-16/MCRF4XX)

Frame = tuple[int, int, int, int, int, int]


def name(msgid: int) -> str:
    """The message's type name, as pymavlink names it (UNKNOWN_n for one the dialect lacks)."""
    return NAMES.get(msgid) or f"UNKNOWN_{msgid}"


def split(data: bytes) -> tuple[list[Frame], int]:
    """(frames whose CRC checks, count of bad ones): framed as pymavlink's robust parser
    frames a datagram on its own (px4wire.frames), so both find the same frames. A run of
    bytes that starts no frame is one bad; a frame with a failed CRC or unknown incompat
    flags is one bad and is skipped whole; a frame that runs past the datagram's end ends
    it (a datagram never carries the tail of an earlier one). A frame of a type the
    dialect lacks is taken unchecked, as pymavlink takes it (counted, never read)."""
    frames: list[Frame] = []
    bad, i, n = 0, 0, len(data)
    while i < n:
        magic = data[i]
        if magic != V2 and magic != V1:
            bad, i = bad + 1, _next_magic(data, i + 1)
            continue
        if n - i < 3:
            break
        v2 = magic == V2
        plen, inc = data[i + 1], data[i + 2]
        body = i + (10 if v2 else 6) + plen
        end = body + 2 + (13 if v2 and inc & 1 else 0)
        if end > n:                               # (so the whole header is there too)
            break
        if v2:
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            seq, sysid, compid = data[i + 4], data[i + 5], data[i + 6]
        else:
            seq, sysid, compid, msgid = data[i + 2], data[i + 3], data[i + 4], data[i + 5]
        extra = _CRC_EXTRA.get(msgid)             # None: a type the dialect lacks, whose CRC cannot be checked
        if (v2 and inc & 0xFE) or (extra is not None and _mcrf4xx(bytes((extra,)), _mcrf4xx(data[i + 1:body])) != (
                data[body] | data[body + 1] << 8)):
            bad += 1
        else:
            frames.append((msgid, sysid, compid, seq, i, end))
        i = end
    return frames, bad


def _next_magic(data: bytes, start: int) -> int:
    """The index of the next byte that may start a frame (len(data) if none)."""
    a, b = data.find(V2, start), data.find(V1, start)
    found = [k for k in (a, b) if k >= 0]
    return min(found) if found else len(data)


_GPI = struct.Struct("<IiiiihhhH")           # GLOBAL_POSITION_INT's wire order (MAVLink field reordering)
GPI_ID = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT


def global_position_int(data: bytes, start: int, end: int) -> tuple[int, ...]:
    """(time_boot_ms, lat, lon, alt, relative_alt, vx, vy, vz, hdg) of a GLOBAL_POSITION_INT
    frame, its payload zero-filled to full length (MAVLink 2 trims trailing zeros)."""
    head = 10 if data[start] == V2 else 6
    payload = data[start + head:start + head + min(data[start + 1], _GPI.size)]
    return _GPI.unpack(payload.ljust(_GPI.size, b"\0"))


_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_SPTLN = struct.Struct("<I11fHBBB")          # SET_POSITION_TARGET_LOCAL_NED's wire order
SPTLN_ID = mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED


def pack_v2(msgid: int, payload: bytes, seq: int, sysid: int, compid: int) -> bytes:
    """An unsigned MAVLink 2 frame, its payload's trailing zeros trimmed (to one byte at
    least), as pymavlink packs it."""
    plen = len(payload)
    while plen > 1 and payload[plen - 1] == 0:
        plen -= 1
    head = _HEADER_V2.pack(V2, plen, 0, 0, seq, sysid, compid, msgid & 0xFFFF, msgid >> 16)
    crc = _mcrf4xx(bytes((_CRC_EXTRA[msgid],)), _mcrf4xx(head[1:] + payload[:plen]))
    return head + payload[:plen] + struct.pack("<H", crc)


def velocity_setpoint(time_boot_ms: int, target_system: int, target_component: int, coordinate_frame: int,
                      type_mask: int, vn: float, ve: float, vd: float) -> bytes:
    """SET_POSITION_TARGET_LOCAL_NED's payload with only the velocity set (m/s, NED)."""
    return _SPTLN.pack(time_boot_ms, 0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, 0.0, 0.0, type_mask,
                       target_system, target_component, coordinate_frame)
