"""The map of a flight as it flies: its scene and frames read off a running gcs.flight.fly.Flight
(reads only; everything here runs in the flight's event loop between its ticks)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gcs.ui.web import scene
from gcs.ui.web.server import MapServer
from px4wire import px4

if TYPE_CHECKING:
    from gcs.flight.fly import Flight

FRAME_PERIOD_S = 0.1           # 10 Hz to the page, real time


def live_frame(flight: Flight) -> dict:
    """This moment of the flight as a scene.frame."""
    tick, sup, now = flight.tick, flight.sup, flight.now()
    states = [lk.state for lk in flight.links]      # none before the links are open
    stale_s = flight.m.flight.stale_state_s
    link = ["lost" if i in sup.lost else "stale" if tick.ages_s[i] > stale_s else "ok" for i in range(len(states))]
    err = None
    if tick.control is not None and flight.record.zeta:
        err = np.linalg.norm(np.asarray(flight.record.zeta[-1], float), axis=1)
    tf = now - tick.t_formation if tick.control is not None else None
    n = len(flight.m.vehicles)
    pos, vel = np.full((n, 3), np.nan), np.full((n, 2), np.nan)
    for i, s in enumerate(states):
        if s.pos_ned_m is not None and s.vel_ned_m_s is not None:
            pos[i], vel[i] = s.pos_ned_m[:3], s.vel_ned_m_s[:2]
    return scene.frame(flight.m, now, tf, sup.phase.value, pos, vel, err, link or ["lost"] * n,
                       ["-" if s.custom_mode is None else px4.mode_name(s.custom_mode) for s in states] or ["-"] * n,
                       [s.armed for s in states] or [False] * n, done=sup.phase.value == "done" or flight.done.is_set())


def flight_scene(flight: Flight) -> dict:
    """The scene with every plan made so far: the first before the formation (formation
    time 0), each re-plan at its formation time (as gcs.flight.tick records them)."""
    return scene.scene(flight.m, scene.plan_entries(flight.record.tables))


def current_frame(server: MapServer, flight: Flight) -> dict:
    """live_frame with its scene's version ("plans": how many plans it has), the server's
    scene rebuilt first when a plan was made since (the page fetches it again then)."""
    plans = len(flight.record.tables)
    if plans != server.scene_version:
        server.set_scene(flight_scene(flight), plans)
    return dict(live_frame(flight), plans=plans)


async def serve_flight(server: MapServer, flight: Flight) -> None:
    """Publish the flight's frames at 10 Hz until it is done (one more, the final
    picture, after). A failure here is one line in the flight's event log, never an
    exception in the flight's TaskGroup (which would abort the flight)."""
    try:
        await server.publish_every(FRAME_PERIOD_S, lambda: current_frame(server, flight), flight.done)
    except Exception as e:               # the map must never end a flight: it stops, the flight goes on
        flight.event(f"map: stopped ({type(e).__name__}: {e}); the flight goes on")
