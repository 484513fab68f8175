"""The map of a flight as it flies: its scene and frames made from the flight's snapshots
(gcs.flight.snapshot: read-only; everything here runs in the flight's event loop between
its ticks)."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import TYPE_CHECKING

from gcs.ui.web import scene
from gcs.ui.web.server import MapServer

if TYPE_CHECKING:
    from gcs.flight.snapshot import Snapshot

FRAME_PERIOD_S = 0.1           # 10 Hz to the page, real time


def live_frame(snap: Snapshot) -> dict:
    """This moment of the flight as a scene.frame."""
    return scene.frame(snap.mission, snap.t_s, snap.t_formation_s, snap.phase, snap.pos_ned_m, snap.vel_ned_m_s,
                       snap.error_m, list(snap.links), list(snap.modes), list(snap.armed), done=snap.done)


def flight_scene(snap: Snapshot) -> dict:
    """The scene with every plan made so far: the first before the formation (formation
    time 0), each re-plan at its formation time (as gcs.flight.tick records them)."""
    return scene.scene(snap.mission, scene.plan_entries(list(snap.plans)))


def current_frame(server: MapServer, snap: Snapshot) -> dict:
    """live_frame with its scene's version ("plans": how many plans it has), the server's
    scene rebuilt first when a plan was made since (the page fetches it again then)."""
    plans = len(snap.plans)
    if plans != server.scene_version:
        server.set_scene(flight_scene(snap), plans)
    return dict(live_frame(snap), plans=plans)


async def serve_flight(server: MapServer, snapshot: Callable[[], Snapshot], done: asyncio.Event,
                       event: Callable[[str], None]) -> None:
    """Publish the flight's frames (snapshot(): gcs.flight.fly.Flight.snapshot) at 10 Hz
    until done (one more, the final picture, after). A failure here is one line through
    event (the flight's event log), never an exception in the flight's TaskGroup (which
    would abort the flight)."""
    try:
        await server.publish_every(FRAME_PERIOD_S, lambda: current_frame(server, snapshot()), done)
    except Exception as e:               # the map must never end a flight: it stops, the flight goes on
        event(f"map: stopped ({type(e).__name__}: {e}); the flight goes on")
