"""One vehicle's MAVLink link (docs/architecture.md rules 2-3): one parser/encoder, one reader (the
datagram callback), every message dispatched through a handler table, requests awaited
through futures with timeout and retries, the mode confirmed from HEARTBEAT, parameters,
and the vehicle's state in the mission's common NED frame from GLOBAL_POSITION_INT (each
vehicle's LOCAL_POSITION_NED has its own origin).

The requests (commands, mode switches, parameters, a generic waiter) and their contract
are gcs.link.requests'.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav

from gcs.errors import LinkTimeout
from gcs.link import wire
from gcs.link.quality import LinkQuality, ReceiveLag
from gcs.link.requests import Requests, enum_name
from gcs.link.state import VehicleState, to_ned
from gcs.link.tlog import TlogWriter
from gcs.link.transport import Address, StreamTransport, open_transport
from gcs.link.urls import Endpoint
from px4wire import px4
from px4wire.frames import parse_datagram

__all__ = ["VehicleLink", "VehicleState", "to_ned", "GCS_SYSID"]

GCS_SYSID, GCS_COMPID = 255, mav.MAV_COMP_ID_MISSIONPLANNER
_HEARTBEAT_ID = mav.MAVLINK_MSG_ID_HEARTBEAT


def _severity_name(severity: int) -> str:
    """MAV_SEVERITY as a word: 'warning', 'critical', 'info' (the number if unknown)."""
    return enum_name("MAV_SEVERITY", severity, "MAV_SEVERITY_").lower()


class VehicleLink(Requests, asyncio.DatagramProtocol):
    def __init__(self, name: str, endpoint: Endpoint, origin_lla: tuple[float, float, float], tlog: TlogWriter | None,
                 expect_sysid: int | None = None, signing_key: bytes | None = None, link_id: int = 0):
        """expect_sysid: the only system this link flies (None: the first autopilot heard);
        signing_key: sign everything sent and accept only frames signed with it."""
        self.name, self.endpoint, self.origin, self.tlog = name, endpoint, origin_lla, tlog
        self.expect_sysid = expect_sysid
        self.state = VehicleState()
        self._rx = mav.MAVLink(None)
        self._rx.robust_parsing = True
        self._tx = mav.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.signed = signing_key is not None
        if signing_key is not None:
            from px4wire import signing

            # a telemetry radio's RADIO_STATUS is the one frame PX4 also takes unsigned
            signing.enable(self._tx, signing_key, link_id)
            signing.enable(self._rx, signing_key, link_id, frozenset({mav.MAVLINK_MSG_ID_RADIO_STATUS}))
        self.ignored: dict[int, int] = {}                   # frames from other systems, per sysid
        self.forwards: list[Any] = []                            # gcs.link.forward.Forwarder: frames out as they came
        self.siblings: set[int] = set()                          # system ids of the links sharing this one's connection
        self.notices: list[str] = []                        # for the flight's event log
        self.quality = LinkQuality()                        # loss and rates, measured from what arrives
        self.lag = ReceiveLag()                             # how long fixes waited to be read
        self._transport: Any = None                      # asyncio's datagram transport, or a StreamTransport
        self._peer: tuple[str, int] | str | None = None if endpoint.kind == "udpin" else (endpoint.host, endpoint.port)
        self._chunks: dict[int, dict[int, str]] = {}
        self._init_requests()
        self._handlers = {t: getattr(self, name) for t, name in self.HANDLERS.items()}
        self._errors_seen: set[str] = set()
        self._first_heartbeat = asyncio.get_event_loop().create_future()
        self.t0 = time.monotonic()
        self.rx_bad = 0
        self.tries = 12                                     # per command or parameter: lossy links need them
        # vehicle seconds per real second (the stub's speed factor; 1 for a real vehicle):
        # every timeout below is in the vehicle's seconds
        self.time_scale = 1.0
        self._rtts: deque[float] = deque(maxlen=10)

    # ----------------------------------------------------------------- transport
    async def open(self, shared: list[VehicleLink] | None = None) -> None:
        """Open the link's transport; shared: every link on this same connection (several
        vehicles on one radio or UDP port, told apart by system id), this one first; they
        all get the one transport and each the bytes that arrive on it (gcs.link.transport)."""
        links = shared or [self]
        for lk in links:
            lk.siblings = {o.expect_sysid for o in links if o is not lk and o.expect_sysid is not None}
        self._reader_task = await open_transport(links)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport

    @property
    def local_port(self) -> int:
        port: int = self._transport.get_extra_info("sockname")[1]
        return port

    def error_received(self, exc: Exception) -> None:
        """A UDP socket error (an ICMP port unreachable while the vehicle restarts): into the
        event log once per kind; the link stays up, its age tells the flight if it goes quiet."""
        text = f"{self.name}: UDP error on {self.endpoint.kind}:{self.endpoint.host}:{self.endpoint.port}: {exc}"
        if text not in self._errors_seen:
            self._errors_seen.add(text)
            self.notices.append(text)

    def connection_lost(self, exc: Exception | None) -> None:
        if exc is not None:
            self.failed(f"socket closed: {exc}")

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
        task = getattr(self, "_reader_task", None)
        if task is not None:
            task.cancel()

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self._on_bytes(data, addr=addr)

    def _on_bytes(self, data: bytes, stream: bool = False, addr: Address | None = None) -> None:
        """Parse what arrived: a datagram on its own, stream bytes (TCP, serial) in order.
        An unsigned datagram takes the fast path (gcs.link.wire: frames split and checked
        without decoding, and only the frames this link reads decoded); a signed link and a
        stream keep pymavlink's parser, which checks signatures and reassembles."""
        if not stream and not self.signed:
            self._on_datagram(bytes(data), addr)
            return
        if stream:
            try:
                msgs = [m for m in (self._rx.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
                bad = 0
            except Exception:                      # pymavlink raises several types on garbage
                msgs, bad = [], 1
        else:
            msgs, bad = parse_datagram(self._rx, data)    # garbage never takes the link down
        self.rx_bad += bad
        for m in msgs:
            sysid, t = m.get_srcSystem(), m.get_type()
            if not self._flies(sysid, t == "HEARTBEAT" and m.type != mav.MAV_TYPE_GCS, addr):
                continue
            if self.tlog is not None or self.forwards:
                self._keep(bytes(m.get_msgbuf()))
            now = time.monotonic()
            self._seen(m.get_srcComponent(), m.get_seq(), t, now)
            self._handle(t, m, now)

    def _on_datagram(self, data: bytes, addr: Address | None) -> None:
        """The fast path: every frame counted and kept, only those with a handler or a
        request waiting decoded; GLOBAL_POSITION_INT (most of the traffic) read with struct."""
        frames, bad = wire.split(data)
        self.rx_bad += bad
        now = time.monotonic()
        for msgid, sysid, compid, seq, a, b in frames:
            m = None
            if self.state.sysid is None and msgid == _HEARTBEAT_ID:
                m = self._decode(data, a, b)
            if not self._flies(sysid, m is not None and m.type != mav.MAV_TYPE_GCS, addr):
                continue
            if self.tlog is not None or self.forwards:
                self._keep(data[a:b])
            t = wire.name(msgid)
            self._seen(compid, seq, t, now)
            if msgid == wire.GPI_ID and not self._listeners.get(t):
                self._position(wire.global_position_int(data, a, b), now)
            elif t in self._handlers or self._listeners.get(t):
                if m is None:
                    m = self._decode(data, a, b)
                if m is None:
                    self.rx_bad += 1
                    continue
                self._handle(t, m, now)

    def _decode(self, data: bytes, a: int, b: int) -> Any:
        """pymavlink's message of one checked frame (None if it will not decode)."""
        try:
            return self._rx.decode(bytearray(data[a:b]))
        except Exception:                              # pymavlink raises several types
            return None

    def _flies(self, sysid: int, vehicle_heartbeat: bool, addr: Address | None) -> bool:
        """Whether a frame from sysid is this link's vehicle's: the first heartbeat of an
        autopilot (of expect_sysid, if set) picks the vehicle; frames from other systems are
        counted and ignored. The peer is whoever sends the vehicle's frames (udpin)."""
        if self.state.sysid is None:
            if self.expect_sysid is not None and sysid != self.expect_sysid:
                self._ignore(sysid, self.expect_sysid)
                return False
            if not vehicle_heartbeat:
                return False
            self.state.sysid = sysid
        if sysid != self.state.sysid:                # traffic from systems this link does not fly
            self._ignore(sysid, self.state.sysid)
            return False
        if addr is not None and (self._peer is None or self.endpoint.kind == "udpin"):
            self._peer = addr
        return True

    def _keep(self, frame: bytes) -> None:
        """A frame of the vehicle's as it came: into the tlog, and to every forward."""
        if self.tlog is not None:
            self.tlog.write(frame)
        for f in self.forwards:               # gcs.link.forward: another ground station watching
            f.from_vehicle(frame)

    def _ignore(self, sysid: int, flies: int) -> None:
        if sysid not in self.ignored and sysid != GCS_SYSID and sysid not in self.siblings:
            self.notices.append(f"{self.name}: ignoring traffic from system {sysid} (this link flies system {flies})")
        self.ignored[sysid] = self.ignored.get(sysid, 0) + 1

    # ----------------------------------------------------------------- receiving
    HANDLERS = {"HEARTBEAT": "_on_heartbeat", "GLOBAL_POSITION_INT": "_on_position",
                "EXTENDED_SYS_STATE": "_on_extended_sys_state", "SYS_STATUS": "_on_sys_status",
                "STATUSTEXT": "_on_statustext", "TIMESYNC": "_on_timesync"}

    def _seen(self, compid: int, seq: int, t: str, now: float) -> None:
        """Any frame of this link's vehicle, decoded or not: counted (self.quality)."""
        self.state.rx_s = now
        self.quality.seen(compid, seq, t, now)

    def _handle(self, t: str, m: Any, now: float) -> None:
        """One decoded message of this link's vehicle: its handler (HANDLERS), then every
        request awaiting its type."""
        handler = self._handlers.get(t)
        if handler is not None:
            handler(m, now)
        self._deliver(t, m)

    def _on_heartbeat(self, m: Any, now: float) -> None:
        s = self.state
        s.custom_mode, s.system_status = m.custom_mode, m.system_status
        s.armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
        s.heartbeat_rx_s = now
        if not self._first_heartbeat.done():
            self._first_heartbeat.set_result(m)

    def _on_position(self, m: Any, now: float) -> None:
        self._position((m.time_boot_ms, m.lat, m.lon, m.alt, m.relative_alt, m.vx, m.vy, m.vz, m.hdg), now)

    def _position(self, fields: tuple[int, ...], now: float) -> None:
        """GLOBAL_POSITION_INT's fields in its order (ms, degE7, mm, cm/s) into the state."""
        time_boot_ms, lat, lon, alt, _, vx, vy, vz, _ = fields
        s = self.state
        s.lla = (lat * 1e-7, lon * 1e-7, alt * 1e-3)       # converted in to_ned(), once per tick
        s.clock.append((time_boot_ms * 1e-3, now))
        # how long this fix waited beyond the least delayed of the recent ones (a backlog)
        self.lag.add((s.vehicle_time_s(now, self.time_scale) - time_boot_ms * 1e-3) / self.time_scale)
        s.vel_ned_m_s = np.array((vx * 0.01, vy * 0.01, vz * 0.01))
        s.pos_rx_s = now
        s.pos_time_s = time_boot_ms * 1e-3
        s.fresh = True
        if s.pos_ned_m is None:
            to_ned([self])

    def _on_extended_sys_state(self, m: Any, now: float) -> None:
        self.state.landed_state = m.landed_state

    def _on_sys_status(self, m: Any, now: float) -> None:
        self.state.prearm_ok = bool(m.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)

    def _on_statustext(self, m: Any, now: float) -> None:
        text = self._statustext(m)
        if text is not None:
            self.state.texts.append((now, m.severity, text))
            self.notices.append(f"{self.name} says ({_severity_name(m.severity)}): {text}")

    def _on_timesync(self, m: Any, now: float) -> None:
        if m.tc1 == 0:                                  # the vehicle's own request: answer it
            self.send(mav.MAVLink_timesync_message(time.monotonic_ns(), m.ts1))
        elif 0 < now * 1e9 - m.ts1 < 10e9:              # our request answered: the round trip
            self._rtts.append(now - m.ts1 * 1e-9)
            self.state.latency_s = 0.5 * min(self._rtts)  # the least queued of recent round trips

    def _statustext(self, m: Any) -> str | None:
        """Whole texts from STATUSTEXT chunks (MAVLink 2: chunks share a nonzero id; a chunk
        shorter than 50 bytes ends the text), without the whitespace PX4 ends some with (a
        tab). None while a text is incomplete."""
        if not getattr(m, "id", 0):
            return str(m.text).strip()
        parts = self._chunks.setdefault(m.id, {})
        parts[m.chunk_seq] = m.text
        if len(m.text.encode()) < 50:
            del self._chunks[m.id]
            return "".join(parts[k] for k in sorted(parts)).strip()
        return None

    # ----------------------------------------------------------------- sending
    def send(self, msg: mav.MAVLink_message) -> None:
        if self._transport is None or self._peer is None:
            return
        frame = msg.pack(self._tx)
        self._next_seq()
        self.send_raw(frame)

    def _next_seq(self) -> int:
        """The sequence number of the frame being sent, and the next one set (MAVLink's seq)."""
        seq: int = self._tx.seq
        self._tx.seq = (seq + 1) % 256
        return seq

    def send_raw(self, frame: bytes) -> None:
        """A frame packed elsewhere (another ground station's, gcs.link.forward), as it is."""
        if self._transport is None or self._peer is None:
            return
        if self.tlog is not None:
            self.tlog.write(frame)
        if isinstance(self._transport, StreamTransport):
            self._transport.write(frame)
        else:
            self._transport.sendto(frame, self._peer)

    def heartbeat(self) -> None:
        self.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                                mav.MAV_STATE_ACTIVE, 3))

    def timesync(self) -> None:
        """A TIMESYNC request; the answer measures the round trip (VehicleState.latency_s)."""
        self.send(mav.MAVLink_timesync_message(0, time.monotonic_ns()))

    def velocity(self, vel_ned_m_s: np.ndarray) -> None:
        """An offboard velocity setpoint (docs/px4-behaviour.md: type_mask 0x0DC7, LOCAL_NED)."""
        v = vel_ned_m_s
        t_ms = int((time.monotonic() - self.t0) * 1e3) & 0xFFFFFFFF
        if self.signed:
            self.send(mav.MAVLink_set_position_target_local_ned_message(
                t_ms, self.state.sysid or 1, 1, mav.MAV_FRAME_LOCAL_NED, px4.TYPE_MASK_VELOCITY,
                0, 0, 0, float(v[0]), float(v[1]), float(v[2]), 0, 0, 0, 0, 0))
            return
        # unsigned: packed with struct (gcs.link.wire), the same bytes pymavlink packs, at a
        # tenth of the cost (50 Hz to each of 100 vehicles)
        if self._transport is None or self._peer is None:
            return
        payload = wire.velocity_setpoint(t_ms, self.state.sysid or 1, 1, mav.MAV_FRAME_LOCAL_NED,
                                         px4.TYPE_MASK_VELOCITY, float(v[0]), float(v[1]), float(v[2]))
        self.send_raw(wire.pack_v2(wire.SPTLN_ID, payload, self._next_seq(), GCS_SYSID, GCS_COMPID))

    async def wait_heartbeat(self, timeout_s: float) -> None:
        try:
            await asyncio.wait_for(asyncio.shield(self._first_heartbeat), timeout_s)
        except TimeoutError:
            sg = self._rx.signing
            why = ""
            if self.signed and sg.reject_count + sg.badsig_count:
                why = (f" ({sg.reject_count + sg.badsig_count} unsigned or wrongly signed frames rejected: "
                       f"does the vehicle have the same signing key?)")
            elif self.ignored:
                why = f" (heard only system(s) {', '.join(map(str, sorted(self.ignored)))})"
            ep = self.endpoint
            raise LinkTimeout(self.name, "HEARTBEAT", 1, timeout_s, f"no heartbeat within {timeout_s:g} s{why}",
                              f" ({ep.kind}:{ep.host}:{ep.port})") from None
