"""One vehicle's MAVLink link (docs/architecture.md rules 2-3): one parser/encoder, one reader (the
datagram callback), commands awaited through futures with timeout and retries, the mode
confirmed from HEARTBEAT, parameters, and the vehicle's state in the mission's common
NED frame from GLOBAL_POSITION_INT (each vehicle's LOCAL_POSITION_NED has its own origin).
"""

from __future__ import annotations

import asyncio
import math
import struct
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pymap3d
from pymavlink.dialects.v20 import common as mav

from gcs.errors import GcsError
from gcs.link.tlog import TlogWriter
from gcs.link.urls import Endpoint
from px4wire import px4
from px4wire.frames import parse_datagram

GCS_SYSID, GCS_COMPID = 255, mav.MAV_COMP_ID_MISSIONPLANNER


@dataclass
class VehicleState:
    sysid: int | None = None
    custom_mode: int | None = None
    armed: bool = False
    system_status: int = 0
    landed_state: int = 0
    prearm_ok: bool = False
    pos_ned_m: np.ndarray | None = None       # mission NED frame
    vel_ned_m_s: np.ndarray | None = None
    pos_rx_s: float = -math.inf               # monotonic receive time of pos
    pos_time_s: float = math.nan              # the vehicle's timestamp of pos (its boot clock), s
    lla: tuple | None = None                  # the last GLOBAL_POSITION_INT, deg, deg, m
    fresh: bool = False                       # lla newer than pos_ned_m
    clock: deque = field(default_factory=lambda: deque(maxlen=100))   # (vehicle s, monotonic s) samples
    heartbeat_rx_s: float = -math.inf
    rx_s: float = -math.inf                   # monotonic time of the last frame of any kind
    latency_s: float = 0.0                    # one-way transport delay, real s (half the best TIMESYNC round trip)
    texts: list = field(default_factory=list)
    _clock_key: tuple | None = field(default=None, repr=False, compare=False)
    _clock_best: float = field(default=0.0, repr=False, compare=False)

    def age_s(self, now: float, rate: float = 1.0) -> float:
        """How old the position is, real seconds: time since it arrived plus the time it
        spent on the way, or, if more, the vehicle's clock now (vehicle_time_s) less the
        fix's own timestamp. Why the clock: a fix that waited in a queue (a starved reader,
        a radio's buffer) arrives looking new; on PX4 under load UAV1's fixes came up to
        1.9 s later than the least delayed ones, and it flew into P1's safe radius on them."""
        arrived = now - self.pos_rx_s + self.latency_s
        vt = self.vehicle_time_s(now, rate)
        if vt is None or not math.isfinite(self.pos_time_s):
            return arrived
        return max(arrived, (vt - self.pos_time_s) / rate)

    def vehicle_time_s(self, now: float, rate: float) -> float | None:
        """The vehicle's clock now, from its message timestamps: of the recent samples, the
        least delayed one (transport delay only ever makes a sample look older); `rate` is
        vehicle seconds per real second (the stub's speed factor, 1 for a real vehicle)."""
        if not self.clock:
            return None
        # max(tb + (now - rx) * rate) = now * rate + max(tb - rx * rate): the max is redone only
        # when a sample arrives (50 Hz), not on every call (the flight asks each tick, often)
        key = (len(self.clock), self.clock[-1], rate)
        if key != self._clock_key:
            self._clock_best = max(tb - rx * rate for tb, rx in self.clock)
            self._clock_key = key
        return self._clock_best + now * rate


class _StreamTransport:
    """The part of a transport the link uses, over a byte stream (TCP, serial)."""

    def __init__(self, write, close):
        self.write, self._close, self._closed = write, close, False

    def is_closing(self) -> bool:
        return self._closed

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._close()
            except Exception:
                pass


class _Demux(asyncio.DatagramProtocol):
    """One UDP socket under several VehicleLinks (one port, several vehicles): every
    datagram to each link, which keeps its own system's frames (VehicleLink._on_bytes)."""

    def __init__(self, links):
        self.links = links

    def connection_made(self, transport) -> None:
        for lk in self.links:
            lk.connection_made(transport)

    def datagram_received(self, data: bytes, addr) -> None:
        for lk in self.links:
            lk.datagram_received(data, addr)

    def error_received(self, exc) -> None:
        pass


def to_ned(links) -> None:
    """Convert every link's newest geodetic fix to the mission's NED frame, in one
    vectorised call for all vehicles (a real geodetic conversion, not flat earth)."""
    todo = [lk for lk in links if lk.state.fresh and lk.state.lla is not None]
    if not todo:
        return
    lla = np.array([lk.state.lla for lk in todo])
    o = todo[0].origin
    n, e, d = pymap3d.geodetic2ned(lla[:, 0], lla[:, 1], lla[:, 2], *o)
    for k, lk in enumerate(todo):
        lk.state.pos_ned_m = np.array([n[k], e[k], d[k]])
        lk.state.fresh = False


def _severity_name(severity: int) -> str:
    """MAV_SEVERITY as a word: 'warning', 'critical', 'info' (the number if unknown)."""
    entry = mav.enums["MAV_SEVERITY"].get(severity)
    return entry.name.removeprefix("MAV_SEVERITY_").lower() if entry is not None else str(severity)


class VehicleLink(asyncio.DatagramProtocol):
    def __init__(self, name: str, endpoint: Endpoint, origin_lla: tuple, tlog: TlogWriter | None,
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
        self.forwards: list = []                            # gcs.link.forward.Forwarder: frames out as they came
        self.siblings: set = set()                          # system ids of the links sharing this one's connection
        self.notices: list[str] = []                        # for the flight's event log
        self._transport: Any = None                      # asyncio's datagram transport, or _StreamTransport
        self._peer: tuple[str, int] | str | None = None if endpoint.kind == "udpin" else (endpoint.host, endpoint.port)
        self._acks: dict[int, list] = {}
        self._params: dict[str, list] = {}
        self._chunks: dict[int, dict] = {}
        self._waiters: dict[tuple, asyncio.Future] = {}     # replies awaited, set by the reader
        self._first_heartbeat = asyncio.get_event_loop().create_future()
        self.t0 = time.monotonic()
        self.rx_bad = 0
        self.retries = 12                                   # per command or parameter: lossy links need them
        # vehicle seconds per real second (the stub's speed factor; 1 for a real vehicle):
        # every timeout below is in the vehicle's seconds
        self.time_scale = 1.0
        self._rtts: deque = deque(maxlen=10)

    # ----------------------------------------------------------------- transport
    async def open(self, shared: list["VehicleLink"] | None = None) -> None:
        """Open the link's transport; shared: every link on this same connection (several
        vehicles on one radio or UDP port, told apart by system id), this one first; they
        all get the one transport and each the bytes that arrive on it."""
        loop = asyncio.get_running_loop()
        ep = self.endpoint
        links = shared or [self]
        for lk in links:
            lk.siblings = {o.expect_sysid for o in links if o is not lk}
        proto = self if len(links) == 1 else _Demux(links)
        if ep.kind == "udpin":
            await loop.create_datagram_endpoint(lambda: proto, local_addr=(ep.host, ep.port))
        elif ep.kind == "udpout":
            await loop.create_datagram_endpoint(lambda: proto, remote_addr=(ep.host, ep.port))
        elif ep.kind == "tcp":
            try:
                reader, writer = await asyncio.open_connection(ep.host, ep.port)
            except OSError as e:
                raise GcsError(f"vehicle {self.name}: cannot connect to tcp:{ep.host}:{ep.port} "
                               f"({e.strerror or e})") from None
            tr = _StreamTransport(writer.write, writer.close)
            for lk in links:
                lk._transport, lk._peer = tr, "stream"
            self._reader_task = asyncio.create_task(self._read_stream(reader, links))
        elif ep.kind == "serial":
            import serial  # pyserial; only needed for serial links

            try:
                port = serial.Serial(ep.device, ep.port, timeout=0.05)
            except (serial.SerialException, OSError) as e:
                raise GcsError(f"vehicle {self.name}: cannot open serial port {ep.device} ({e})") from None
            tr = _StreamTransport(port.write, port.close)
            for lk in links:
                lk._transport, lk._peer = tr, "stream"
            self._serial_thread(port, loop, links)
        else:
            raise GcsError(f"vehicle {self.name}: unsupported link {ep.kind}")

    async def _read_stream(self, reader, links) -> None:
        while True:
            data = await reader.read(4096)
            if not data:
                return
            for lk in links:                       # each parses the stream, keeps its own system's frames
                lk._on_bytes(data, stream=True)

    def _serial_thread(self, port, loop, links) -> None:
        import threading

        def feed(data):
            for lk in links:
                lk._on_bytes(data, True)

        def run():
            while self._transport is not None and not self._transport.is_closing():
                try:
                    data = port.read(4096)
                except Exception:
                    return
                if data:
                    loop.call_soon_threadsafe(feed, data)
        threading.Thread(target=run, name=f"serial-{self.name}", daemon=True).start()

    def connection_made(self, transport) -> None:
        self._transport = transport

    @property
    def local_port(self) -> int:
        return self._transport.get_extra_info("sockname")[1]

    def error_received(self, exc) -> None:
        pass

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
        task = getattr(self, "_reader_task", None)
        if task is not None:
            task.cancel()

    def datagram_received(self, data: bytes, addr) -> None:
        self._on_bytes(data, addr=addr)

    def _on_bytes(self, data: bytes, stream: bool = False, addr=None) -> None:
        """Parse what arrived: a datagram on its own, stream bytes (TCP, serial) in order."""
        if stream:
            try:
                msgs = [m for m in (self._rx.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
                bad = 0
            except Exception:
                msgs, bad = [], 1
        else:
            msgs, bad = parse_datagram(self._rx, data)    # garbage never takes the link down
        self.rx_bad += bad
        for m in msgs:
            sysid = m.get_srcSystem()
            if self.state.sysid is None:
                if self.expect_sysid is not None and sysid != self.expect_sysid:
                    self._ignore(sysid, self.expect_sysid)
                    continue
                if m.get_type() != "HEARTBEAT" or m.type == mav.MAV_TYPE_GCS:
                    continue
                self.state.sysid = sysid
            if sysid != self.state.sysid:                # traffic from systems this link does not fly
                self._ignore(sysid, self.state.sysid)
                continue
            if addr is not None and (self._peer is None or self.endpoint.kind == "udpin"):
                self._peer = addr
            if self.tlog is not None or self.forwards:
                frame = bytes(m.get_msgbuf())
                if self.tlog is not None:
                    self.tlog.write(frame)
                for f in self.forwards:               # gcs.link.forward: another ground station watching
                    f.from_vehicle(frame)
            self._handle(m)

    def _ignore(self, sysid: int, flies: int) -> None:
        if sysid not in self.ignored and sysid != GCS_SYSID and sysid not in self.siblings:
            self.notices.append(f"{self.name}: ignoring traffic from system {sysid} (this link flies system {flies})")
        self.ignored[sysid] = self.ignored.get(sysid, 0) + 1

    def _handle(self, m) -> None:
        t = m.get_type()
        now = time.monotonic()
        s = self.state
        s.rx_s = now
        if t == "HEARTBEAT":
            s.custom_mode, s.system_status = m.custom_mode, m.system_status
            s.armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            s.heartbeat_rx_s = now
            if not self._first_heartbeat.done():
                self._first_heartbeat.set_result(m)
        elif t == "GLOBAL_POSITION_INT":
            s.lla = (m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)       # converted in to_ned(), once per tick
            s.clock.append((m.time_boot_ms * 1e-3, now))
            s.vel_ned_m_s = np.array([m.vx, m.vy, m.vz]) * 0.01
            s.pos_rx_s = now
            s.pos_time_s = m.time_boot_ms * 1e-3
            s.fresh = True
            if s.pos_ned_m is None:
                to_ned([self])
        elif t == "EXTENDED_SYS_STATE":
            s.landed_state = m.landed_state
        elif t == "SYS_STATUS":
            s.prearm_ok = bool(m.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK)
        elif t == "STATUSTEXT":
            text = self._statustext(m)
            if text is not None:
                s.texts.append((now, m.severity, text))
                self.notices.append(f"{self.name} says ({_severity_name(m.severity)}): {text}")
        elif t == "COMMAND_ACK":
            self._acks.setdefault(m.command, []).append(m.result)
            self._wake(("ack", m.command))
        elif t == "PARAM_VALUE":
            self._params.setdefault(m.param_id, []).append(m)
            self._wake(("param", m.param_id))
        elif t == "TIMESYNC":
            if m.tc1 == 0:                                  # the vehicle's own request: answer it
                self.send(mav.MAVLink_timesync_message(time.monotonic_ns(), m.ts1))
            elif 0 < now * 1e9 - m.ts1 < 10e9:              # our request answered: the round trip
                self._rtts.append(now - m.ts1 * 1e-9)
                s.latency_s = 0.5 * min(self._rtts)         # the least queued of recent round trips

    def _wake(self, key) -> None:
        fut = self._waiters.pop(key, None)
        if fut is not None and not fut.done():
            fut.set_result(None)

    async def _ask(self, msg, key, timeout_s: float) -> bool:
        """Send msg and wait up to timeout_s (vehicle seconds) for its reply `key`, which the
        reader wakes: ("ack", command) or ("param", name). False at timeout. The caller has
        emptied the reply list, so only an answer to this try counts."""
        fut = self._waiters[key] = asyncio.get_running_loop().create_future()   # a fresh one each try
        self.send(msg)
        try:
            await asyncio.wait_for(asyncio.shield(fut), timeout_s / self.time_scale)
            return True
        except asyncio.TimeoutError:
            return False

    def _statustext(self, m) -> str | None:
        """Whole texts from STATUSTEXT chunks (MAVLink 2: chunks share a nonzero id; a chunk
        shorter than 50 bytes ends the text), without the whitespace PX4 ends some with (a
        tab). None while a text is incomplete."""
        if not getattr(m, "id", 0):
            return m.text.strip()
        parts = self._chunks.setdefault(m.id, {})
        parts[m.chunk_seq] = m.text
        if len(m.text.encode()) < 50:
            del self._chunks[m.id]
            return "".join(parts[k] for k in sorted(parts)).strip()
        return None

    # ----------------------------------------------------------------- sending
    def send(self, msg) -> None:
        if self._transport is None or self._peer is None:
            return
        frame = msg.pack(self._tx)
        self._tx.seq = (self._tx.seq + 1) % 256
        self.send_raw(frame)

    def send_raw(self, frame: bytes) -> None:
        """A frame packed elsewhere (another ground station's, gcs.link.forward), as it is."""
        if self._transport is None or self._peer is None:
            return
        if self.tlog is not None:
            self.tlog.write(frame)
        if isinstance(self._transport, _StreamTransport):
            self._transport.write(frame)
        else:
            self._transport.sendto(frame, self._peer)

    def heartbeat(self) -> None:
        self.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0,
                                                mav.MAV_STATE_ACTIVE, 3))

    def timesync(self) -> None:
        """A TIMESYNC request; the answer measures the round trip (VehicleState.latency_s)."""
        self.send(mav.MAVLink_timesync_message(0, time.monotonic_ns()))

    def velocity(self, vel_ned_m_s) -> None:
        """An offboard velocity setpoint (docs/px4-behaviour.md: type_mask 0x0DC7, LOCAL_NED)."""
        v = vel_ned_m_s
        t_ms = int((time.monotonic() - self.t0) * 1e3) & 0xFFFFFFFF
        self.send(mav.MAVLink_set_position_target_local_ned_message(
            t_ms, self.state.sysid or 1, 1, mav.MAV_FRAME_LOCAL_NED, px4.TYPE_MASK_VELOCITY,
            0, 0, 0, float(v[0]), float(v[1]), float(v[2]), 0, 0, 0, 0, 0))

    async def wait_heartbeat(self, timeout_s: float) -> None:
        try:
            await asyncio.wait_for(asyncio.shield(self._first_heartbeat), timeout_s)
        except asyncio.TimeoutError:
            sg = self._rx.signing
            why = ""
            if self.signed and sg.reject_count + sg.badsig_count:
                why = (f" ({sg.reject_count + sg.badsig_count} unsigned or wrongly signed frames rejected: "
                       f"does the vehicle have the same signing key?)")
            elif self.ignored:
                why = f" (heard only system(s) {', '.join(map(str, sorted(self.ignored)))})"
            raise GcsError(f"vehicle {self.name} ({self.endpoint.kind}:{self.endpoint.host}:{self.endpoint.port}): "
                           f"no heartbeat within {timeout_s:g} s{why}") from None

    async def command(self, command: int, *params: float, timeout_s: float = 0.5, retries: int | None = None,
                      settle_s: float = 0.25) -> int:
        """COMMAND_LONG until acknowledged; the last ACK within settle_s of the first (PX4
        may answer twice). Raises GcsError naming the vehicle when nothing answers."""
        p = list(params) + [0.0] * (7 - len(params))
        retries = retries or self.retries
        for attempt in range(retries):
            self._acks[command] = []
            msg = mav.MAVLink_command_long_message(self.state.sysid or 1, 1, command, attempt, *p)
            if await self._ask(msg, ("ack", command), timeout_s):
                await asyncio.sleep(settle_s / self.time_scale)
                return self._acks[command][-1]
        raise GcsError(f"vehicle {self.name}: no COMMAND_ACK for command {command} after {retries} tries")

    async def set_mode(self, custom: int, timeout_s: float) -> None:
        """DO_SET_MODE, then trust the HEARTBEAT (docs/px4-behaviour.md), not the ACK alone."""
        main, sub = px4.decode_mode(custom)
        result = await self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        end = time.monotonic() + timeout_s / self.time_scale
        while time.monotonic() < end:
            if self.state.custom_mode == custom:
                return
            await asyncio.sleep(0.01)
        why = self.last_text() or f"COMMAND_ACK result {result}"
        raise GcsError(f"vehicle {self.name}: did not switch to {px4.mode_name(custom)} ({why})")

    async def param(self, name: str, timeout_s: float = 0.5, retries: int | None = None) -> float | None:
        """A parameter's value (int32 ones reinterpreted bytewise), None if it never answers."""
        for _ in range(retries or self.retries):
            self._params[name] = []
            msg = mav.MAVLink_param_request_read_message(self.state.sysid or 1, 1, name.encode(), -1)
            if await self._ask(msg, ("param", name), timeout_s):
                m = self._params[name][-1]
                if m.param_type == mav.MAV_PARAM_TYPE_INT32:
                    return float(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
                return float(m.param_value)
        return None

    async def param_set(self, name: str, value: float, timeout_s: float = 0.5, retries: int | None = None) -> float:
        """Set a parameter and return the value the vehicle confirms; int32 parameters are
        carried bytewise (docs/px4-behaviour.md). Raises GcsError naming the vehicle and parameter."""
        current = await self.param(name, timeout_s, retries)
        if current is None:
            raise GcsError(f"vehicle {self.name}: parameter {name} does not answer")
        ptype = self._params[name][-1].param_type
        carried = (struct.unpack("<f", struct.pack("<i", int(value)))[0] if ptype == mav.MAV_PARAM_TYPE_INT32
                   else float(value))
        for _ in range(retries or self.retries):
            self._params[name] = []
            msg = mav.MAVLink_param_set_message(self.state.sysid or 1, 1, name.encode(), carried, ptype)
            if await self._ask(msg, ("param", name), timeout_s):
                got = await self.param(name, timeout_s, retries)
                if got is not None and abs(got - float(value)) < 1e-6 * max(1.0, abs(value)):
                    return got
        raise GcsError(f"vehicle {self.name}: parameter {name} was not set to {value:g}")

    async def request_streams(self, rates_hz: dict[int, float]) -> None:
        """SET_MESSAGE_INTERVAL for each message id (rate <= 0 stops it): the ground station
        asks for what it uses, so a hundred vehicles do not flood it."""
        for msg_id, hz in rates_hz.items():
            await self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz if hz > 0 else -1, settle_s=0.0)

    def last_text(self) -> str | None:
        """The newest warning or worse from the vehicle (why a command failed): PX4 also sends
        info texts such as "Armed by external command", which explain nothing."""
        bad = [text for _, severity, text in self.state.texts if severity <= mav.MAV_SEVERITY_WARNING]
        return bad[-1] if bad else None
