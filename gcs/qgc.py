"""QGroundControl plan files (#14 item 3): a mission's geography out as a `.plan`, and a
`.plan`'s geography in as a mission.

QGC's plan format (file version 1, `fileType: Plan`; mission version 2, geofence version
2): the mission's area goes out as an inclusion polygon, every static and pop-up
obstacle's safe radius as an exclusion circle, the leader's planned route (its Hermite
knots) as a takeoff and waypoints at the leader's altitude above home, the mission's
geodetic origin as the planned home. Moving obstacles have no place in a plan and are
left out. In: the area is the north-east bounding box of the first inclusion polygon
(the planner's grid is a rectangle) rounded out to whole grid cells, with the origin at
its south-west corner; every exclusion circle is an obstacle whose safe radius is the
circle's; the route runs from the first to the last waypoint; the vehicles, limits and
gains come from a template mission (by default a leader with a follower 20 m either
side), placed in formation at the route's start.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING

import numpy as np
import pymap3d

from gcs import geo
from gcs._schema import number
from gcs.errors import MissionError
from gcs.formation import from_sf

if TYPE_CHECKING:
    from gcs.mission import Mission

MAV_AUTOPILOT_PX4, MAV_TYPE_QUADROTOR = 12, 2
MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF = 16, 22
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
IMPORT_CELL_M = 2.5            # an imported area's grid cell (the paper's: 200 m in 80 cells)
IMPORT_INFLUENCE_M = 20.0      # an imported obstacle's threat reaches this far beyond its safe radius

DEFAULT_TEMPLATE = {           # what an imported plan flies when no template mission is given
    "vehicles": [
        {"id": "UAV1", "role": "follower", "altitude_m": -2, "offset_m": [0, -20, 0], "connection": "stub"},
        {"id": "UAV2", "role": "leader", "altitude_m": 0, "offset_m": [0, 0, 0], "connection": "stub"},
        {"id": "UAV3", "role": "follower", "altitude_m": 2, "offset_m": [0, 20, 0], "connection": "stub"},
    ],
    "limits": {"desired_speed_m_s": 5, "v_min_m_s": 0, "v_max_m_s": 10, "a_max_m_s2": 5, "delta_v_m_s": 2},
}


def _item(seq: int, command: int, lat: float, lon: float, alt_m: float) -> dict:
    return {"type": "SimpleItem", "autoContinue": True, "command": command, "doJumpId": seq,
            "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT, "params": [0, 0, 0, None, lat, lon, alt_m],
            "Altitude": alt_m, "AltitudeMode": 1, "AMSLAltAboveTerrain": None}


def to_plan(mission: Mission, route_ned_m: np.ndarray) -> dict:
    """The QGC plan of `mission` whose leader flies through route_ned_m (k, 2) (NED north,
    east), start first."""
    o = mission.geodetic_origin

    def ll(points_ne):
        p = np.asarray(points_ne, float).reshape(-1, 2)
        lat, lon, _ = geo.ned_to_geodetic(o, np.column_stack([p, np.zeros(len(p))]))
        return [[round(float(a), 8), round(float(b), 8)] for a, b in zip(lat, lon)]

    n, e = mission.area.size_m
    fence = {"version": 2, "polygons": [{"inclusion": True, "version": 1,
                                         "polygon": ll([[0, 0], [n, 0], [n, e], [0, e]])}],
             "circles": [{"inclusion": False, "version": 1,
                          "circle": {"center": ll(ob.center_m)[0], "radius": ob.safe_radius_m}}
                         for ob in list(mission.obstacles) + list(mission.popup_obstacles)]}
    alt = mission.vehicles[mission.leader_index].altitude_m
    pts = ll(route_ned_m)
    items = [_item(1, MAV_CMD_NAV_TAKEOFF, pts[0][0], pts[0][1], alt)]
    items += [_item(k + 2, MAV_CMD_NAV_WAYPOINT, p[0], p[1], alt) for k, p in enumerate(pts[1:])]
    return {"fileType": "Plan", "version": 1, "groundStation": "gcs (formation-gcs)",
            "mission": {"version": 2, "firmwareType": MAV_AUTOPILOT_PX4, "vehicleType": MAV_TYPE_QUADROTOR,
                        "globalPlanAltitudeMode": 1, "cruiseSpeed": mission.limits.desired_speed_m_s,
                        "hoverSpeed": mission.limits.desired_speed_m_s,
                        "plannedHomePosition": [o.lat_deg, o.lon_deg, o.alt_m], "items": items},
            "geoFence": fence, "rallyPoints": {"version": 2, "points": []}}


def _latlon(p, what: str) -> tuple[float, float]:
    if not isinstance(p, list) or len(p) < 2:
        raise MissionError(f"{what}: expected [latitude, longitude], got {p!r}")
    return number(p[0], what, lo=-90, hi=90), number(p[1], what, lo=-180, hi=180)


def _waypoints(plan: dict) -> list[tuple[float, float, float]]:
    """(lat, lon, altitude above home) of every item that has a position (simple items
    with a latitude and longitude in params 5 and 6)."""
    items = (plan.get("mission") or {}).get("items")
    if not isinstance(items, list):
        raise MissionError("mission.items: expected a list of mission items")
    out = []
    for k, it in enumerate(items):
        params = it.get("params") if isinstance(it, dict) else None
        if it.get("type") != "SimpleItem" or not isinstance(params, list) or len(params) < 7:
            continue
        if params[4] in (None, 0) and params[5] in (None, 0):
            continue                                   # a command with no place (speed, camera, ...)
        lat, lon = _latlon(params[4:6], f"mission.items[{k}].params")
        alt = it.get("Altitude", params[6])
        out.append((lat, lon, number(alt if alt is not None else 0.0, f"mission.items[{k}].Altitude")))
    return out


def from_plan(plan: dict, template: dict | None = None, name: str = "imported") -> dict:
    """A mission document (for gcs.mission.parse) from a QGC plan and a template mission
    document (DEFAULT_TEMPLATE if none): see the module docstring. MissionError, naming
    the plan's field, when the plan lacks what a mission needs."""
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan":
        raise MissionError("fileType: not a QGroundControl plan (expected \"Plan\")")
    fence = plan.get("geoFence") or {}
    polys = [p for p in fence.get("polygons", []) if isinstance(p, dict) and p.get("inclusion", True)]
    if not polys:
        raise MissionError("geoFence.polygons: no inclusion polygon to take the mission's area from")
    home = (plan.get("mission") or {}).get("plannedHomePosition")
    if not isinstance(home, list) or len(home) < 3:
        raise MissionError("mission.plannedHomePosition: expected [latitude, longitude, altitude]")
    lat0, lon0 = _latlon(home, "mission.plannedHomePosition")
    alt0 = number(home[2], "mission.plannedHomePosition[2]")
    ring = [_latlon(p, f"geoFence.polygons[0].polygon[{k}]") for k, p in enumerate(polys[0].get("polygon", []))]
    if len(ring) < 3:
        raise MissionError("geoFence.polygons[0].polygon: fewer than 3 vertices")
    ring_ne = np.array([pymap3d.geodetic2ned(a, b, alt0, lat0, lon0, alt0)[:2] for a, b in ring])
    lo, hi = ring_ne.min(axis=0), ring_ne.max(axis=0)
    cells = np.maximum(np.ceil((hi - lo) / IMPORT_CELL_M - 0.01).astype(int), 2)   # 2.5 cm of rounding slack
    o_lat, o_lon, _ = pymap3d.ned2geodetic(lo[0], lo[1], 0.0, lat0, lon0, alt0)

    def ne(lat, lon):                                  # NED about the new origin, the area's SW corner
        n, e, _ = pymap3d.geodetic2ned(lat, lon, alt0, o_lat, o_lon, alt0)
        return [round(float(n), 3), round(float(e), 3)]

    wps = _waypoints(plan)
    if len(wps) < 2:
        raise MissionError("mission.items: need at least two items with a position (the route's start and goal)")
    start, goal = ne(*wps[0][:2]), ne(*wps[-1][:2])
    circles = [c for c in fence.get("circles", []) if isinstance(c, dict) and not c.get("inclusion", False)]
    obstacles = []
    for k, c in enumerate(circles):
        circle = c.get("circle") or {}
        r = number(circle.get("radius"), f"geoFence.circles[{k}].circle.radius")
        if r <= 0:
            raise MissionError(f"geoFence.circles[{k}].circle.radius: must be > 0, got {r:g}")
        centre = ne(*_latlon(circle.get("center"), f"geoFence.circles[{k}].circle.center"))
        obstacles.append({"id": f"Q{k + 1}", "center_m": centre, "radius_m": r, "safe_radius_m": r,
                          "influence_m": r + IMPORT_INFLUENCE_M})
    doc = copy.deepcopy(template if template is not None else DEFAULT_TEMPLATE)
    for key in ("geodetic_origin", "area", "route", "obstacles", "popup_obstacles", "moving_obstacles", "$schema"):
        doc.pop(key, None)
    doc["name"] = name
    doc["description"] = f"imported from a QGroundControl plan ({plan.get('groundStation', 'unknown')})"
    doc["geodetic_origin"] = {"lat_deg": round(float(o_lat), 9), "lon_deg": round(float(o_lon), 9), "alt_m": alt0}
    doc["area"] = {"size_m": [float(cells[0] * IMPORT_CELL_M), float(cells[1] * IMPORT_CELL_M)],
                   "cells": [int(cells[0]), int(cells[1])]}
    doc["route"] = {"start_m": start, "goal_m": goal}
    doc["obstacles"] = obstacles
    _place_vehicles(doc, start, ne(*wps[1][:2]), wps[0][2])
    return doc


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
        v["altitude_m"] = round(alt_m + float(v.get("altitude_m", base)) - base, 3)
