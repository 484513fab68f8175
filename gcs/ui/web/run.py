"""`gcs fly --web` and `gcs view`: the map server around a flight, or over a run folder."""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING

from gcs.ui.web.address import parse_address
from gcs.ui.web.live import current_frame
from gcs.ui.web.server import MapServer

if TYPE_CHECKING:
    from pathlib import Path

    from gcs.flight.fly import Flight

__all__ = ["MapServer", "fly_with_map", "parse_address", "view"]


async def linger(server: MapServer, seconds: float | None) -> None:
    """Serve on for `seconds` (None: until Ctrl-C, which ends this quietly)."""
    until = "Ctrl-C" if seconds is None else f"{seconds:g} s"
    if seconds is None or seconds > 0:
        print(f"map: still at {server.url} (until {until})", flush=True)
    try:
        if seconds is None:
            await asyncio.Event().wait()
        else:
            await asyncio.sleep(seconds)
    except asyncio.CancelledError:
        asyncio.current_task().uncancel()       # type: ignore[union-attr]   # Ctrl-C ends the lingering, not the run


async def fly_with_map(flight: Flight, addr: tuple[str, int], linger_s: float | None) -> dict:
    """Start the map, fly, keep the final picture served for linger_s; a flight that is
    interrupted (Ctrl-C) stops the map at once."""
    server = flight.web
    assert server is not None
    print(f"map: {await server.start(*addr)}", flush=True)
    try:
        summary = await flight.run()
    except asyncio.CancelledError:
        await server.stop()
        raise
    except BaseException:
        await _final(server, flight, linger_s)
        raise
    await _final(server, flight, linger_s)
    return summary


async def _final(server: MapServer, flight: Flight, linger_s: float | None) -> None:
    await server.publish(dict(current_frame(server, flight.snapshot()), done=True))
    await linger(server, linger_s)
    await server.stop()


async def view(run_dir: Path, addr: tuple[str, int], linger_s: float | None) -> None:
    """`gcs view RUN`: the run folder's scene and frames on the same page, with a time slider."""
    from gcs.ui.web import replay

    server = MapServer("replay")
    scene, frames = replay.load(run_dir)
    server.set_scene(scene)
    server.set_frames(frames)
    print(f"map: {await server.start(*addr)} (replay of {run_dir}, {len(frames)} frames)", flush=True)
    await linger(server, linger_s)
    await server.stop()
