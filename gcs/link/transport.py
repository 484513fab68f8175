"""The transports under the vehicle links: UDP (in or out), TCP and serial, one per
connection, shared by every link on it (several vehicles on one radio or UDP port, told
apart by system id). Whatever fails below a link is reported to it with its cause
(VehicleLink.failed), never swallowed: a vehicle that later shows as lost says why.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from gcs.errors import GcsError

if TYPE_CHECKING:
    from gcs.link.vehicle import VehicleLink

Address = tuple[str, int]


class StreamTransport:
    """The part of a transport the link uses, over a byte stream (TCP, serial)."""

    def __init__(self, write: Callable[[bytes], Any], close: Callable[[], Any]):
        self.write, self._close, self._closed = write, close, False

    def is_closing(self) -> bool:
        return self._closed

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            with contextlib.suppress(OSError):   # closing a port already gone: nothing left to do
                self._close()


class UdpTransport:
    """A UDP socket on the event loop that reads every datagram waiting when it becomes
    readable, up to DRAIN_MAX, not one per wake-up as asyncio's datagram transport does:
    at 100 vehicles (6000 datagrams a second) the loop's iterations were a tenth of the
    ground station's time (docs/performance.md). The protocol is asyncio's
    (datagram_received, error_received, connection_made); a send that would block is
    dropped, as the network drops a datagram."""

    DRAIN_MAX = 64

    def __init__(self, loop: asyncio.AbstractEventLoop, sock: socket.socket, protocol: asyncio.DatagramProtocol,
                 connected: bool):
        self._loop, self._sock, self._protocol, self._connected = loop, sock, protocol, connected
        self._closed = False
        loop.add_reader(sock.fileno(), self._read_ready)
        protocol.connection_made(self)   # type: ignore[arg-type]  # asyncio's protocol, on our transport

    def _read_ready(self) -> None:
        recv, proto = self._sock.recvfrom, self._protocol
        for _ in range(self.DRAIN_MAX):
            try:
                data, addr = recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as e:                        # an ICMP port unreachable on a connected socket
                proto.error_received(e)
                return
            proto.datagram_received(data, addr)

    def sendto(self, data: bytes, addr: Address | None = None) -> None:
        if self._closed:
            return
        try:
            if self._connected or addr is None:
                self._sock.send(data)
            else:
                self._sock.sendto(data, addr)
        except (BlockingIOError, InterruptedError):
            pass                                       # the socket buffer is full: the datagram is lost
        except OSError as e:
            self._protocol.error_received(e)

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        if name == "sockname":
            return self._sock.getsockname()
        if name == "socket":
            return self._sock
        return default

    def is_closing(self) -> bool:
        return self._closed

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._loop.remove_reader(self._sock.fileno())
            self._sock.close()


def _udp(loop: asyncio.AbstractEventLoop, proto: asyncio.DatagramProtocol, local: Address | None = None,
         remote: Address | None = None) -> UdpTransport:
    """A UdpTransport bound to local (host, port) or connected to remote (host, port)."""
    where = local or remote
    assert where is not None
    family = socket.AF_INET6 if ":" in where[0] else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setblocking(False)
        if local is not None:
            sock.bind(local)
        else:
            sock.connect(where)
    except OSError:
        sock.close()
        raise
    return UdpTransport(loop, sock, proto, connected=remote is not None)


class Demux(asyncio.DatagramProtocol):
    """One UDP socket under several VehicleLinks: every datagram to each link, which keeps
    its own system's frames (VehicleLink._on_bytes)."""

    def __init__(self, links: Sequence[VehicleLink]):
        self.links = links

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        for lk in self.links:
            lk.connection_made(transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        for lk in self.links:
            lk.datagram_received(data, addr)

    def error_received(self, exc: Exception) -> None:
        for lk in self.links:
            lk.error_received(exc)


async def open_transport(links: Sequence[VehicleLink]) -> asyncio.Task[None] | None:
    """Open the connection of links[0].endpoint for every link in `links` (they share
    it); the stream reader's task for TCP, else None. GcsError naming the first vehicle
    when it cannot be opened."""
    loop = asyncio.get_running_loop()
    lead, ep = links[0], links[0].endpoint
    proto: asyncio.DatagramProtocol = lead if len(links) == 1 else Demux(links)
    if ep.kind == "udpin":
        _udp(loop, proto, local=(ep.host, ep.port))
        return None
    if ep.kind == "udpout":
        _udp(loop, proto, remote=(ep.host, ep.port))
        return None
    if ep.kind == "tcp":
        try:
            reader, writer = await asyncio.open_connection(ep.host, ep.port)
        except OSError as e:
            raise GcsError(f"vehicle {lead.name}: cannot connect to tcp:{ep.host}:{ep.port} "
                           f"({e.strerror or e})") from None
        _attach(links, StreamTransport(writer.write, writer.close))
        return asyncio.create_task(_read_stream(reader, links))
    if ep.kind == "serial":
        import serial  # pyserial; only needed for serial links

        try:
            port = serial.Serial(ep.device, ep.port, timeout=0.05)
        except (serial.SerialException, OSError) as e:
            raise GcsError(f"vehicle {lead.name}: cannot open serial port {ep.device} ({e})") from None
        tr = StreamTransport(port.write, port.close)
        _attach(links, tr)
        _serial_thread(port, tr, loop, links, f"serial-{lead.name}")
        return None
    raise GcsError(f"vehicle {lead.name}: unsupported link {ep.kind}")


def _attach(links: Sequence[VehicleLink], transport: StreamTransport) -> None:
    for lk in links:
        lk._transport, lk._peer = transport, "stream"


def _failed(links: Sequence[VehicleLink], cause: str) -> None:
    for lk in links:
        lk.failed(cause)


async def _read_stream(reader: asyncio.StreamReader, links: Sequence[VehicleLink]) -> None:
    ep = links[0].endpoint
    while True:
        try:
            data = await reader.read(4096)
        except OSError as e:
            _failed(links, f"tcp:{ep.host}:{ep.port} read failed: {e.strerror or e}")
            return
        if not data:
            _failed(links, f"tcp:{ep.host}:{ep.port} closed by the other side")
            return
        for lk in links:                       # each parses the stream, keeps its own system's frames
            lk._on_bytes(data, stream=True)


def _serial_thread(port: Any, transport: StreamTransport, loop: asyncio.AbstractEventLoop,
                   links: Sequence[VehicleLink], name: str) -> None:
    """Read the port (a serial.Serial) in a thread (pyserial blocks) and hand the bytes to
    the event loop; a failed read (a radio unplugged) is reported to every link with its cause."""
    def feed(data: bytes) -> None:
        for lk in links:
            lk._on_bytes(data, True)

    def run() -> None:
        while not transport.is_closing():
            try:
                data = port.read(4096)
            except Exception as e:             # pyserial raises SerialException, OSError, TypeError on close
                if not transport.is_closing():
                    loop.call_soon_threadsafe(_failed, links, f"serial {port.port} read failed: {e}")
                return
            if data:
                loop.call_soon_threadsafe(feed, data)
    threading.Thread(target=run, name=name, daemon=True).start()
