"""--web's [HOST:]PORT, checked before anything starts (no server library imported: the
command line checks it for every gcs fly, with or without the map)."""

from __future__ import annotations

from gcs.errors import GcsError


def parse_address(text: str, option: str = "--web") -> tuple[str, int]:
    """'[HOST:]PORT' -> (host, port); loopback when no host is given; port 0: any free one."""
    host, _, port = text.rpartition(":")
    try:
        port_n = int(port)
    except ValueError:
        raise GcsError(f"{option}: expected [HOST:]PORT, got {text!r}") from None
    if not 0 <= port_n <= 65535:
        raise GcsError(f"{option}: port {port_n} is out of range 0-65535")
    return (host.strip("[]") or "127.0.0.1"), port_n
