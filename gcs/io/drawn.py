"""What a user drew on a map, from any planning tool, made into a mission (docs/zones.md).

gcs.io.qgc reads QGroundControl plans, gcs.io.mapfiles KML and GeoJSON; each gives a Drawn:
zones and a route in latitude and longitude, and one line for every item it did not
take. to_mission turns one (or several merged) into a mission document:

- the fence: every inclusion polygon (an inclusion circle as its inscribed polygon);
- the obstacles: every exclusion polygon and circle, by its own shape;
- the route: the start (takeoff, else the planned home, else the first waypoint), the
  waypoints in order, the end (land; return-to-launch: the start; else the last one);
- the area: the bounds of all of them plus a margin as wide as the formation, in whole
  grid cells, its south-west corner the mission's origin;
- vehicles, limits and gains: the template's, placed in formation at the start.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pymap3d

from gcs.errors import MissionError
from gcs.mission import geometry
from gcs.planning.formation import from_sf

IMPORT_CELL_M = 2.5            # an imported area's grid cell (the paper's: 200 m in 80 cells), at most
IMPORT_MAX_CELLS = 800         # cells along the area's longer side: a larger area gets larger cells
IMPORT_MAX_SPAN_M = 10000.0    # an import that spans more than this is refused
IMPORT_INFLUENCE_M = 20.0      # an imported obstacle's threat reaches this far beyond its safe radius
MARGIN_M = 15.0                # the area reaches this far beyond everything drawn, plus the formation's width
SAME_POINT_M = 1.0             # consecutive waypoints closer than this are one

DEFAULT_TEMPLATE: dict[str, Any] = {           # what an import flies when no template mission is given
    "vehicles": [
        {"id": "UAV1", "role": "follower", "altitude_m": -2, "offset_m": [0, -20, 0], "connection": "stub"},
        {"id": "UAV2", "role": "leader", "altitude_m": 0, "offset_m": [0, 0, 0], "connection": "stub"},
        {"id": "UAV3", "role": "follower", "altitude_m": 2, "offset_m": [0, 20, 0], "connection": "stub"},
    ],
    "limits": {"desired_speed_m_s": 5, "v_min_m_s": 0, "v_max_m_s": 10, "a_max_m_s2": 5, "delta_v_m_s": 2},
}

LatLon = tuple[float, float]


@dataclass
class Zone:
    """A polygon or circle drawn on a map: what it is and where it came from."""
    where: str                                   # the source's own name for it, e.g. geoFence.polygons[2]
    polygon: list[LatLon] = field(default_factory=list)   # vertices; empty for a circle
    centre: LatLon | None = None                 # a circle's
    radius_m: float = 0.0


@dataclass
class Drawn:
    """A plan as drawn: latitude, longitude (degrees), altitudes above home (m)."""
    source: str                                  # what it came from (a tool's name, a file's)
    home: tuple[float, float, float] | None = None   # latitude, longitude, altitude AMSL
    fence: list[Zone] = field(default_factory=list)      # inclusion zones
    exclusions: list[Zone] = field(default_factory=list)
    start: LatLon | None = None                  # takeoff
    waypoints: list[tuple[str, LatLon]] = field(default_factory=list)   # (where, position), in order
    end: LatLon | None = None                    # land
    returns: bool = False                        # return to launch: the end is the start
    altitude_m: float | None = None              # the first positioned item's altitude above home
    skipped: list[str] = field(default_factory=list)   # one line per thing not taken

    def merged(self, other: Drawn) -> Drawn:
        """This and another drawing of the same place (zones from one file, the route from another)."""
        if other.waypoints and self.waypoints:
            raise MissionError(f"{other.source}: a second route ({self.source} has one already)")
        pick = self if self.waypoints or self.start else other
        return Drawn(f"{self.source} + {other.source}", self.home or other.home, self.fence + other.fence,
                     self.exclusions + other.exclusions, pick.start, self.waypoints + other.waypoints, pick.end,
                     pick.returns, pick.altitude_m, self.skipped + other.skipped)


def to_mission(drawn: Drawn, template: dict | None = None, name: str = "imported") -> dict:
    """A mission document (for gcs.mission.parse) of a drawing and a template mission
    document (DEFAULT_TEMPLATE if none); see the module docstring. MissionError naming the
    drawn item at fault when it cannot make one."""
    for z in drawn.fence + drawn.exclusions:           # what cannot be a polygon, before anything else
        vertices = z.polygon[:-1] if len(z.polygon) > 1 and z.polygon[0] == z.polygon[-1] else z.polygon
        if z.polygon and len(vertices) < 3:
            raise MissionError(f"{z.where}: a polygon with {len(vertices)} vertices (at least 3)")
    start, route, end = route_of(drawn)
    lat0, lon0 = start
    alt0 = drawn.home[2] if drawn.home else 0.0

    def ne(p: LatLon) -> np.ndarray:           # NED about the start, at the home's altitude
        n, e, _ = pymap3d.geodetic2ned(p[0], p[1], alt0, lat0, lon0, alt0)
        return np.array([float(n), float(e)])

    fence: list[np.ndarray] = [_ring(z, ne) for z in drawn.fence]
    zones: list[np.ndarray | None] = [_ring(z, ne) if z.polygon else None for z in drawn.exclusions]
    pts = [ne(start), ne(end)] + [ne(p) for _, p in route]
    every = pts + [p for r in fence for p in r] + [p for r in zones if r is not None for p in r]
    every += [ne(z.centre) + np.array(s) * z.radius_m for z in drawn.exclusions if z.centre
              for s in ((-1, -1), (1, 1))]
    doc: dict[str, Any] = copy.deepcopy(template if template is not None else DEFAULT_TEMPLATE)
    width = max((float(np.hypot(*v.get("offset_m", [0, 0])[:2])) for v in doc.get("vehicles", [])), default=0.0)
    lo, hi = np.min(every, axis=0) - MARGIN_M - width, np.max(every, axis=0) + MARGIN_M + width
    span = float(np.max(hi - lo))
    if span > IMPORT_MAX_SPAN_M:
        raise MissionError(f"{drawn.source}: what it draws spans {span / 1000:.1f} km; an import takes at most "
                           f"{IMPORT_MAX_SPAN_M / 1000:g} km (split it, or leave out the far items)")
    cell = max(IMPORT_CELL_M, float(np.ceil(span / IMPORT_MAX_CELLS * 4) / 4))
    cells = np.maximum(np.ceil((hi - lo) / cell - 1e-6).astype(int), 2)
    o_lat, o_lon, _ = pymap3d.ned2geodetic(lo[0], lo[1], 0.0, lat0, lon0, alt0)

    def local(p) -> list[float]:
        """A point in metres about the start -> metres about the area's south-west corner,
        the mission's origin (through latitude and longitude: the two planes differ by
        centimetres across a few hundred metres)."""
        lat, lon, _ = pymap3d.ned2geodetic(p[0], p[1], 0.0, lat0, lon0, alt0)
        n, e, _ = pymap3d.geodetic2ned(lat, lon, alt0, o_lat, o_lon, alt0)
        return [round(float(n), 3), round(float(e), 3)]

    _check_zones(drawn, fence, zones, ne)
    obstacles = []
    for k, (z, ring) in enumerate(zip(drawn.exclusions, zones, strict=True)):
        if ring is not None:
            obstacles.append({"id": f"Z{k + 1}", "polygon_m": [local(p) for p in ring], "safe_margin_m": 0.0,
                              "influence_m": IMPORT_INFLUENCE_M})
        else:
            assert z.centre is not None
            obstacles.append({"id": f"Z{k + 1}", "center_m": local(ne(z.centre)), "radius_m": z.radius_m,
                              "safe_radius_m": z.radius_m, "influence_m": z.radius_m + IMPORT_INFLUENCE_M})
    for key in ("geodetic_origin", "area", "route", "obstacles", "popup_obstacles", "moving_obstacles", "$schema",
                "geofence"):
        doc.pop(key, None)
    doc["name"] = name
    doc["description"] = f"imported from {drawn.source}"
    doc["geodetic_origin"] = {"lat_deg": round(float(o_lat), 9), "lon_deg": round(float(o_lon), 9), "alt_m": alt0}
    doc["area"] = {"size_m": [float(cells[0] * cell), float(cells[1] * cell)], "cells": [int(cells[0]), int(cells[1])]}
    doc["route"] = {"start_m": local(pts[0]), "goal_m": local(pts[1])}
    if route:
        doc["route"]["waypoints_m"] = [local(p) for p in pts[2:]]
    if fence:
        doc["geofence"] = {"polygons_m": [[local(p) for p in r] for r in fence]}
    doc["obstacles"] = obstacles
    if "duration_s" not in (doc.get("sim") or {}):    # time enough to fly the route at half speed, and settle
        length = float(np.sum(np.linalg.norm(np.diff(np.array([pts[0]] + pts[2:] + [pts[1]]), axis=0), axis=1)))
        speed = float((doc.get("limits") or {}).get("desired_speed_m_s", 5.0))
        doc.setdefault("sim", {})["duration_s"] = round(max(60.0, 2.0 * length / max(speed, 0.1) + 60.0))
    toward = pts[2] if route else pts[1]
    _place_vehicles(doc, local(pts[0]), local(toward if np.linalg.norm(toward - pts[0]) > 1e-6 else pts[0] + [1, 0]),
                    drawn.altitude_m if drawn.altitude_m is not None else 10.0)
    return doc


def route_of(drawn: Drawn) -> tuple[LatLon, list[tuple[str, LatLon]], LatLon]:
    """(start, waypoints between as (where, position), end) of a drawing: the mission's
    route.start_m, route.waypoints_m in this order, route.goal_m."""
    route = list(drawn.waypoints)
    start = drawn.start or (drawn.home[:2] if drawn.home else None) or (route.pop(0)[1] if route else None)
    if start is None:
        raise MissionError(f"{drawn.source}: no route: nothing with a position to start from")
    end = start if drawn.returns else drawn.end
    if end is None:
        if not route:
            raise MissionError(f"{drawn.source}: no route: no waypoint, landing or return to launch after the start")
        end = route.pop()[1]
    return start, route, end


def _ring(z: Zone, ne) -> np.ndarray:
    """A zone's polygon (v, 2) in metres: its own, or an inclusion circle's inscribed one."""
    if z.polygon:
        ring = np.array([ne(p) for p in z.polygon])
        if len(ring) > 1 and np.allclose(ring[0], ring[-1]):
            ring = ring[:-1]
        return ring
    assert z.centre is not None
    return geometry.circle_polygon(ne(z.centre), z.radius_m)


def _check_zones(drawn: Drawn, fence: list, zones: list, ne) -> None:
    """One line naming the drawn zone at fault: too few vertices, crossing itself; and the
    route's points outside the fence or inside an exclusion zone."""
    taken = [(z, r) for z, r in zip(drawn.exclusions, zones, strict=True) if r is not None]
    for z, ring in list(zip(drawn.fence, fence, strict=True)) + taken:
        if len(ring) < 3:
            raise MissionError(f"{z.where}: a polygon with {len(ring)} vertices (at least 3)")
        crossing = geometry.self_crossing(ring)
        if crossing is not None:
            raise MissionError(f"{z.where}: the polygon crosses itself (edges {crossing[0]} and {crossing[1]})")
    named = [("the start", drawn.start or (drawn.home[:2] if drawn.home else None))]
    named += list(drawn.waypoints) + [("the end", drawn.end)]
    for where, p in named:
        if p is None:
            continue
        q = ne(p)
        if fence and not any(geometry.inside(q, r) for r in fence):
            raise MissionError(f"{where}: at {p[0]:.7f}, {p[1]:.7f}, outside every inclusion zone of the fence")
        for z, r in zip(drawn.exclusions, zones, strict=True):
            inside = geometry.inside(q, r) if r is not None else np.hypot(*(q - ne(z.centre))) < z.radius_m
            if inside:
                raise MissionError(f"{where}: at {p[0]:.7f}, {p[1]:.7f}, inside the exclusion zone {z.where}")


def _place_vehicles(doc: dict, start, toward, alt_m: float) -> None:
    """The template's vehicles in formation at start, facing toward (both NED north, east):
    the leader there at alt_m above home, each follower at its offset in the leader's SF
    frame (eq. 13); altitudes keep the template's differences from the leader's."""
    vs = doc.get("vehicles")
    if not isinstance(vs, list) or not vs:
        raise MissionError("template: has no vehicles")
    lead = next((v for v in vs if isinstance(v, dict) and v.get("role") == "leader"), None)
    if lead is None:
        raise MissionError("template: has no leader")
    t = np.asarray(toward, float) - np.asarray(start, float)
    t = t / max(np.linalg.norm(t), 1e-9)
    base = float(lead.get("altitude_m", 10.0))
    for v in vs:
        p = np.asarray(start) + from_sf(np.asarray((v.get("offset_m") or [0, 0, 0])[:2], float), t)
        v["position_m"] = [round(float(p[0]), 3), round(float(p[1]), 3)]
        v["velocity_m_s"] = [0.0, 0.0]
        v["altitude_m"] = round(max(alt_m, 2.0) + float(v.get("altitude_m", base)) - base, 3)
