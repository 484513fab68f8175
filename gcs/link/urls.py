"""MAVLink connection URLs, pymavlink style (udpin:0.0.0.0:14540) and MAVSDK style
(udp://:14540, udpout://host:port, tcp://host:port, serial:///dev/ttyUSB0:57600)."""

from __future__ import annotations

import re
from dataclasses import dataclass

from gcs.errors import GcsError


@dataclass(frozen=True)
class Endpoint:
    kind: str          # "udpin" (listen, learn the peer), "udpout" (send to), "tcp", "serial"
    host: str
    port: int          # serial: baud rate
    device: str = ""   # serial device path


def parse(url: str) -> Endpoint:
    """One Endpoint from a URL; GcsError naming the URL when it is not one."""
    m = re.fullmatch(r"(udpin|udpout|udp|tcp|tcpin|serial)(://|:)(.*)", url.strip())
    if not m:
        raise GcsError(f"connection {url!r}: not a MAVLink URL (udpin:HOST:PORT, udp://:PORT, udpout://HOST:PORT, "
                       f"tcp://HOST:PORT, serial:///dev/ttyX:BAUD)")
    scheme, rest = m.group(1), m.group(3)
    if scheme == "serial":
        dev, _, baud = rest.rpartition(":")
        if not dev or not baud.isdigit():
            raise GcsError(f"connection {url!r}: expected serial:///dev/ttyX:BAUD")
        return Endpoint("serial", "", int(baud), dev if dev.startswith("/") else "/" + dev.lstrip("/"))
    host, _, port = rest.rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise GcsError(f"connection {url!r}: port must be 1..65535")
    kind = {"udp": "udpin", "tcpin": "tcp"}.get(scheme, scheme)   # MAVSDK's udp:// listens
    return Endpoint(kind, host or "0.0.0.0", int(port))
