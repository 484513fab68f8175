"""`gcs fly --forward URL`: another ground station (QGroundControl, a logger)
sees every vehicle while gcs flies them, as through mavlink-router or MAVProxy's --out.

Every frame a vehicle sends the ground station goes out to each forward endpoint
unchanged (its own system id, sequence and signature). What the endpoint sends is parsed
frame by frame and each frame goes, unchanged, to the vehicle it is addressed to
(MAVLink routing: its target_system, or every vehicle when it has none, e.g. a
HEARTBEAT). gcs's own commands are not forwarded, and nothing from the endpoint changes
what gcs does: a vehicle switched out of OFFBOARD from there is noticed like any other
mode switch and ends the flight under flight.on_abort (gcs.flight.fly). A signed link is not
re-signed for the endpoint's frames: a vehicle that requires signing refuses them.
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mav

from gcs.errors import GcsError
from gcs.link.urls import Endpoint, parse
from px4wire.frames import parse_datagram

if TYPE_CHECKING:
    from gcs.link.vehicle import VehicleLink


def endpoint(url: str) -> Endpoint:
    """The forward URL's endpoint; GcsError naming it unless it is UDP."""
    ep = parse(url)
    if ep.kind not in ("udpin", "udpout"):
        raise GcsError(f"--forward {url}: only UDP (udpout://HOST:PORT or udpin:HOST:PORT)")
    return ep


class Forwarder(asyncio.DatagramProtocol):
    def __init__(self, url: str, links: Sequence[VehicleLink]):
        """url: udpout (send to host:port; replies come back to our port) or udpin
        (listen; forward to whoever sent last). links: the flight's VehicleLinks."""
        self.url, self.endpoint, self.links = url, endpoint(url), links
        self._rx = mav.MAVLink(None)
        self._rx.robust_parsing = True
        self._transport: Any = None                # asyncio's datagram transport
        ep = self.endpoint
        self._peer = (ep.host, ep.port) if ep.kind == "udpout" else None
        self.sent = self.received = self.routed = 0

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        ep = self.endpoint
        try:
            if ep.kind == "udpout":
                await loop.create_datagram_endpoint(lambda: self, remote_addr=(ep.host, ep.port))
            else:
                await loop.create_datagram_endpoint(lambda: self, local_addr=(ep.host, ep.port))
        except OSError as e:
            raise GcsError(f"--forward {self.url}: cannot open ({e.strerror or e})") from None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport

    def error_received(self, exc: Exception) -> None:
        pass                                   # nobody listening there yet: frames are dropped, as on a radio

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()

    def from_vehicle(self, frame: bytes) -> None:
        """A frame a vehicle sent, out to the endpoint as it came."""
        if self._transport is None or self._peer is None or self._transport.is_closing():
            return
        self._transport.sendto(frame, self._peer)
        self.sent += 1

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.endpoint.kind == "udpin":
            self._peer = addr
        msgs, _ = parse_datagram(self._rx, data)
        for m in msgs:
            self.received += 1
            target = getattr(m, "target_system", 0)
            frame = bytes(m.get_msgbuf())
            for lk in self.links:
                if target == 0 or target == lk.state.sysid:
                    lk.send_raw(frame)
                    self.routed += 1
