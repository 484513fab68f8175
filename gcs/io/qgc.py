"""QGroundControl plan files: a mission's geography out as a `.plan`, and a `.plan` as
QGroundControl, MAVSDK or ArduPilot's tools write it in, as a gcs.io.drawn.Drawn.

QGC's plan format (file version 1, `fileType: Plan`; mission version 2, geofence version
2, version 1's single polygon too). Out: the fence polygons (or, without them, the area)
as inclusion polygons, every polygon obstacle as an exclusion polygon, every circle as an
exclusion circle of its safe radius, the leader's planned route (its Hermite knots) as a
takeoff and waypoints at the leader's altitude above home, the geodetic origin as the
planned home. Moving obstacles have no place in a plan and are left out.

In (docs/zones.md): every item with a position (MAVLink NAV commands) is on the route:
the takeoff starts it, a landing ends it, a return to launch ends it at the start; a
survey or corridor scan gives its transect points in order; a structure scan's structure
is an exclusion zone. Every item not taken is one line in Drawn.skipped.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.errors import MissionError
from gcs.io.drawn import DEFAULT_TEMPLATE, Drawn, Zone, to_mission
from gcs.mission import frames
from gcs.mission._schema import number

if TYPE_CHECKING:
    from gcs.mission import Mission

__all__ = ["DEFAULT_TEMPLATE", "from_plan", "read_plan", "to_plan"]

MAV_AUTOPILOT_PX4, MAV_TYPE_QUADROTOR = 12, 2
MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF = 16, 20, 21, 22
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
# NAV commands whose params 5-6 are a place the vehicle flies to (common.xml)
ROUTE_COMMANDS = {16: "waypoint", 17: "loiter", 18: "loiter turns", 19: "loiter time", 21: "land", 22: "takeoff",
                  31: "loiter to altitude", 82: "spline waypoint", 84: "VTOL takeoff", 85: "VTOL land"}
LANDINGS, TAKEOFFS = {21, 85}, {22, 84}
# frames whose altitude is above mean sea level; above the terrain; the rest are above home
AMSL_FRAMES, TERRAIN_FRAMES = {0, 5}, {10, 11}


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
        lat, lon, _ = frames.ned_to_geodetic(o, np.column_stack([p, np.zeros(len(p))]))
        return [[round(float(a), 8), round(float(b), 8)] for a, b in zip(lat, lon, strict=True)]

    n, e = mission.area.size_m
    fences = [list(f) for f in mission.fence_m] or [[(0, 0), (n, 0), (n, e), (0, e)]]
    statics = list(mission.obstacles) + list(mission.popup_obstacles)
    polygons = [{"inclusion": True, "version": 1, "polygon": ll(f)} for f in fences]
    polygons += [{"inclusion": False, "version": 1, "polygon": ll(ob.polygon_m)} for ob in statics if ob.polygon_m]
    fence = {"version": 2, "polygons": polygons,
             "circles": [{"inclusion": False, "version": 1,
                          "circle": {"center": ll(ob.center_m)[0], "radius": ob.safe_radius_m}}
                         for ob in statics if not ob.polygon_m]}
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


def from_plan(plan: Any, template: dict | None = None, name: str = "imported") -> dict:
    """A mission document (for gcs.mission.parse) from a QGC plan and a template mission
    document (gcs.io.drawn.DEFAULT_TEMPLATE if none). MissionError naming the plan's field
    when it cannot make one."""
    return to_mission(read_plan(plan), template, name)


def read_plan(plan: Any, source: str = "a QGroundControl plan") -> Drawn:
    """The zones and the route of a QGC plan (module docstring); MissionError naming the
    field at fault."""
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan":
        raise MissionError("fileType: not a QGroundControl plan (expected \"Plan\")")
    mission = plan.get("mission")
    if not isinstance(mission, dict):
        raise MissionError("mission: expected an object (the plan's mission)")
    tool = plan.get("groundStation", "unknown")
    drawn = Drawn(f"{source} ({tool})")
    home = mission.get("plannedHomePosition")
    if home is not None:
        if not isinstance(home, list) or len(home) < 3:
            raise MissionError("mission.plannedHomePosition: expected [latitude, longitude, altitude]")
        lat, lon = _latlon(home, "mission.plannedHomePosition")
        drawn.home = (lat, lon, _num(home[2], 0.0, "mission.plannedHomePosition[2]"))
    _fence(plan.get("geoFence") or {}, drawn)
    items = mission.get("items")
    if not isinstance(items, list):
        raise MissionError("mission.items: expected a list of mission items")
    for k, it in enumerate(items):
        _take(it, f"mission.items[{k}]", drawn)
    for k, _p in enumerate((plan.get("rallyPoints") or {}).get("points") or []):
        drawn.skipped.append(f"rallyPoints.points[{k}]: a rally point, not used (the formation holds or lands "
                             f"where it is)")
    if drawn.end is None and not drawn.returns and len(drawn.waypoints) + (drawn.start is not None) < 2:
        raise MissionError("mission.items: need at least two items with a position (the route's start and goal), "
                           f"or a takeoff and a return to launch; the plan has {len(drawn.waypoints)}")
    return drawn


def _fence(fence: dict, drawn: Drawn) -> None:
    if not isinstance(fence, dict):
        raise MissionError("geoFence: expected an object")
    polys = fence.get("polygons", [])
    if fence.get("version") == 1 and fence.get("polygon"):       # version 1: one inclusion polygon
        polys = [{"inclusion": True, "polygon": fence["polygon"]}]
    for k, p in enumerate(polys if isinstance(polys, list) else []):
        where = f"geoFence.polygons[{k}]"
        if not isinstance(p, dict):
            raise MissionError(f"{where}: expected an object")
        ring = [_latlon(v, f"{where}.polygon[{j}]") for j, v in enumerate(p.get("polygon") or [])]
        if len(ring) < 3:
            raise MissionError(f"{where}.polygon: {len(ring)} vertices; a polygon needs at least 3")
        (drawn.fence if p.get("inclusion", True) else drawn.exclusions).append(Zone(where, polygon=ring))
    if fence.get("breachReturn") is not None:
        drawn.skipped.append("geoFence.breachReturn: a breach return point, not used (the safety policy acts)")
    for k, c in enumerate(fence.get("circles") or []):
        where = f"geoFence.circles[{k}]"
        circle = (c.get("circle") if isinstance(c, dict) else None) or {}
        r = number(circle.get("radius"), f"{where}.circle.radius")
        if r <= 0:
            raise MissionError(f"{where}.circle.radius: must be > 0, got {r:g}")
        zone = Zone(where, centre=_latlon(circle.get("center"), f"{where}.circle.center"), radius_m=r)
        (drawn.fence if c.get("inclusion", False) else drawn.exclusions).append(zone)


def _take(it: Any, where: str, drawn: Drawn) -> None:
    """One mission item into the drawing, or one line on why not."""
    if not isinstance(it, dict):
        raise MissionError(f"{where}: expected a mission item object")
    kind = it.get("type")
    if kind == "ComplexItem":
        _complex(it, where, drawn)
        return
    if kind != "SimpleItem":
        drawn.skipped.append(f"{where}: an item of type {kind!r}, not taken")
        return
    cmd, params = it.get("command"), it.get("params")
    if cmd == MAV_CMD_NAV_RETURN_TO_LAUNCH:
        drawn.returns = True
        return
    name = ROUTE_COMMANDS.get(cmd) if isinstance(cmd, int) else None
    if name is None:
        drawn.skipped.append(f"{where}: command {cmd} is not flown (the formation flies the route's positions only)")
        return
    if not isinstance(params, list) or len(params) < 7:
        raise MissionError(f"{where}.params: expected a list of 7 parameters")
    if _missing(params[4]) or _missing(params[5]) or (params[4] == 0 and params[5] == 0):
        _no_position(cmd, name, where, drawn)
        return
    p = _latlon(params[4:6], f"{where}.params")
    if drawn.altitude_m is None:
        drawn.altitude_m = _altitude(it, params, where, drawn)
    if cmd in TAKEOFFS and drawn.start is None and not drawn.waypoints:
        drawn.start = p
    elif cmd in LANDINGS:
        drawn.end = p
    else:
        _add_waypoint(drawn, where, p)
    if cmd in (17, 18, 19, 31):
        drawn.skipped.append(f"{where}: a {name}: flown through, not loitered at")


def _no_position(cmd: Any, name: str, where: str, drawn: Drawn) -> None:
    """A route item with no position: a takeoff or landing where the vehicle is (a landing
    noted: the formation lands at the route's end), anything else noted as not taken."""
    if cmd in LANDINGS:
        drawn.skipped.append(f"{where}: a {name} with no position: the formation lands at the route's end")
    elif cmd not in TAKEOFFS:
        drawn.skipped.append(f"{where}: a {name} with no position, not taken")


def _complex(it: dict, where: str, drawn: Drawn) -> None:
    kind = it.get("complexItemType")
    transect = it.get("TransectStyleComplexItem")
    if isinstance(transect, dict) and isinstance(transect.get("VisualTransectPoints"), list):
        pts = transect["VisualTransectPoints"]
        for j, p in enumerate(pts):
            _add_waypoint(drawn, f"{where} ({kind} point {j})", _latlon(p, f"{where}.VisualTransectPoints[{j}]"))
        drawn.skipped.append(f"{where}: {kind}: its {len(pts)} transect points are flown as waypoints; its camera "
                             f"commands are not sent")
        return
    if kind == "StructureScan" and isinstance(it.get("polygon"), list):
        ring = [_latlon(p, f"{where}.polygon[{j}]") for j, p in enumerate(it["polygon"])]
        drawn.exclusions.append(Zone(f"{where}.polygon", polygon=ring))
        drawn.skipped.append(f"{where}: structure scan: not flown (a formation does not scan a structure); its "
                             f"structure is an exclusion zone")
        return
    land = it.get("landCoordinate")
    if kind in ("fwLandingPattern", "vtolLandingPattern") and isinstance(land, list):
        drawn.end = _latlon(land, f"{where}.landCoordinate")
        drawn.skipped.append(f"{where}: {kind}: its landing point ends the route; its approach is not flown")
        return
    raise MissionError(f"{where}: a complex item of type {kind!r} cannot be taken (survey, corridor scan, "
                       f"structure scan and landing patterns can)")


def _add_waypoint(drawn: Drawn, where: str, p: tuple[float, float]) -> None:
    last = drawn.waypoints[-1][1] if drawn.waypoints else drawn.start
    if last is not None and _metres(last, p) < 1.0:
        return                                          # the same place again
    drawn.waypoints.append((where, p))


def _metres(a, b) -> float:
    k = math.cos(math.radians(a[0]))
    return 111_320.0 * math.hypot(b[0] - a[0], (b[1] - a[1]) * k)


def _altitude(it: dict, params: list, where: str, drawn: Drawn) -> float:
    """The item's altitude above home: by its frame (AMSL: less the home's; above terrain:
    taken as above home, and said so)."""
    alt = it.get("Altitude", params[6])
    alt = _num(params[6] if alt is None else alt, 10.0, f"{where}.params[6]")
    frame = it.get("frame")
    if frame in AMSL_FRAMES:
        return alt - (drawn.home[2] if drawn.home else 0.0)
    if frame in TERRAIN_FRAMES:
        drawn.skipped.append(f"{where}: an altitude above terrain ({alt:g} m), taken as above home")
    return alt


def _missing(v: Any) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


def _num(v: Any, default: float, what: str) -> float:
    return default if _missing(v) else number(v, what)


def _latlon(p: Any, what: str) -> tuple[float, float]:
    if not isinstance(p, list) or len(p) < 2:
        raise MissionError(f"{what}: expected [latitude, longitude], got {p!r}")
    return number(p[0], what, lo=-90, hi=90), number(p[1], what, lo=-180, hi=180)
