"""Mission files: JSON loaded once into frozen dataclasses, validated at the edge.

Frame: the mission's local NED frame, metres, origin at the south-west corner of the
area (x = north, y = east, as the paper's (x, y)); `geodetic_origin` ties it to the
Earth for real vehicles and the stub. Every error is a MissionError whose message
starts with the JSON path of the field at fault and says what is allowed.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from gcs.errors import MissionError
from gcs.mission import geometry
from gcs.mission._schema import Obj, vector

PLANNER_MODES = ("plain", "paper", "cost")
_URL = re.compile(r"^(udpin:|udpout:|udp:|tcp:|tcpin:|serial:|udp://|udpin://|udpout://|tcp://|tcpin://|serial://)\S+$")


@dataclass(frozen=True, kw_only=True)
class Area:
    size_m: tuple[float, float]        # (north, east) extent from the origin corner
    cells: tuple[int, int]             # grid cells along (north, east)

    @property
    def cell_m(self) -> float:
        return self.size_m[0] / self.cells[0]

    def contains(self, p_m: Sequence[float] | np.ndarray) -> bool:
        return 0.0 <= p_m[0] <= self.size_m[0] and 0.0 <= p_m[1] <= self.size_m[1]


@dataclass(frozen=True, kw_only=True)
class GeodeticOrigin:
    lat_deg: float
    lon_deg: float
    alt_m: float                       # ellipsoid height of the NED origin (WGS-84)


@dataclass(frozen=True, kw_only=True)
class Obstacle:
    """A static obstacle, a circle or a polygon (gcs.mission.geometry: its core is the centre or
    the polygon); a pop-up one is the same with known_at_s > 0. Every distance below is
    from the core: a circle's centre, or the nearest point of a polygon's boundary."""
    id: str
    center_m: tuple[float, float]      # NED (north, east); a polygon's vertex mean (for labels)
    radius_m: float                    # physical radius (0 for a polygon: the polygon is the body)
    safe_radius_m: float               # nothing may come closer than this to the core (a polygon's safe margin)
    influence_m: float                 # r_max of eq. 6: threat is zero beyond this from the core
    threat_weight: float               # omega_i of eq. 6
    known_at_s: float = 0.0            # when the ground station learns of it
    polygon_m: tuple[tuple[float, float], ...] = ()   # a polygon's vertices, NED; () for a circle

    @property
    def core_m(self) -> np.ndarray:
        """(v, 2) the core: the polygon's vertices, or the centre alone (gcs.mission.geometry)."""
        return np.array(self.polygon_m if self.polygon_m else [self.center_m], float)


@dataclass(frozen=True, kw_only=True)
class MovingObstacle:
    id: str
    start_m: tuple[float, float]
    speed_m_s: float
    heading_deg: float                 # NED course, clockwise from north
    influence_m: float                 # R_max of eq. 20 for this obstacle
    safe_radius_m: float               # R_min of eq. 20 for this obstacle

    @property
    def velocity_ne_m_s(self) -> np.ndarray:
        h = math.radians(self.heading_deg)
        return self.speed_m_s * np.array([math.cos(h), math.sin(h)])

    def position_ne_m(self, t_s: float | np.ndarray) -> np.ndarray:
        """Position at time(s) t_s (scalar or shape (k,)) -> (2,) or (k, 2): constant velocity."""
        t = np.asarray(t_s, dtype=float)
        return np.asarray(self.start_m) + t[..., None] * self.velocity_ne_m_s


@dataclass(frozen=True, kw_only=True)
class Vehicle:
    id: str
    role: str                          # "leader" or "follower"
    position_m: tuple[float, float]    # initial NED (north, east)
    velocity_m_s: tuple[float, float]  # initial NED (north, east)
    altitude_m: float                  # flight altitude above the origin (positive up)
    offset_m: tuple[float, float, float]  # d_0i in the leader's SF frame (along, right, down)
    connection: str                    # "stub" or a MAVLink URL
    sysid: int | None = None           # the MAVLink system id to fly (None: the first autopilot heard)


@dataclass(frozen=True, kw_only=True)
class Limits:
    desired_speed_m_s: float
    v_min_m_s: float
    v_max_m_s: float
    a_max_m_s2: float
    delta_v_m_s: float                 # coordinator authority, eq. 18-19

    @property
    def turn_radius_m(self) -> float:
        """Smallest turn radius the vehicles can fly at the desired speed: v^2 / a_max (docs/paper-reading.md §4)."""
        return self.desired_speed_m_s ** 2 / self.a_max_m_s2


@dataclass(frozen=True, kw_only=True)
class PlannerParams:
    mode: str                          # plain | paper | cost
    m_a: float                         # weight of eq. 6
    max_repair_iterations: int         # Fig. 5 repair loop bound
    check_turn_radius: bool
    # the formation moved across the route as one round static obstacles (gcs.planning.shift)
    formation_shift: bool = True
    # the formation's frame: the route's heading smoothed over this many half-widths; 0: eq. 13's R(lambda)
    frame_smoothing: float = 2.0


@dataclass(frozen=True, kw_only=True)
class Repulsion:
    """Eq. 20 constants for one kind of neighbour."""
    b: float
    c_m: float
    r_min_m: float
    r_max_m: float


@dataclass(frozen=True, kw_only=True)
class ControlParams:
    rate_hz: float
    l1_m: float
    vehicle_repulsion: Repulsion
    obstacle_b: float
    obstacle_c_m: float
    moving_obstacle_b: float
    moving_obstacle_c_m: float
    leak_tau_s: float
    mass_factor: float
    traditional_kp: float
    obstacle_guard: bool               # braking guard on static obstacles (docs/avoidance.md §2)
    response_s: float                  # the vehicles' velocity response time, s (for the guard)
    speed_rule: str = "shared_rate"    # |V_d|: v_des * ds_i/ds (shared_rate) or v_des (constant), gcs.control.step
    # the controller aims this far outside every safe radius (gcs.control.step.Obstacles)
    clearance_m: float = 2.0
    track_kp: float = 1.0              # velocity tracking PI around the vehicle's own loop (gcs.control.track)
    track_ki_1_s: float = 1.0
    track_max_m_s: float = 3.0         # the tracking correction's authority, m/s
    # when eq. 23's 90-degree rule acts: "front" or "printed" (docs/paper-reading.md §8)
    moving_rule: str = "front"
    moving_turn: str = "behind"        # which way it turns: "behind" or "printed" (eq. 24)
    moving_evasion: bool = True        # predicted conflicts with moving obstacles evaded early (docs/avoidance.md §1)
    separation_guard: bool = True      # braking guard between every pair of vehicles, not only neighbours
    # outward command per m inside the guard's gap, 1/s (docs/avoidance.md §2)
    guard_recover_1_s: float = 2.0
    # the formation evades as one body (gcs.control.formation_level): "sidestep", "timing" or "off"
    formation_level: str = "sidestep"
    # the coordinator's proportional term on along-track errors beyond 4 m, 1/s (0: eq. 19 as printed)
    catch_up_1_s: float = 0.5
    # a follower off its slot flies at it with this gain, 1/s (0: eq. 19 alone; gcs.control.step)
    join_kp: float = 1.0
    # gcs fly's filter on each vehicle's velocity-estimate error, s (0: off; gcs.control.velocity_bias)
    velocity_bias_tau_s: float = 1.0


@dataclass(frozen=True, kw_only=True)
class Noise:
    position_sigma_m: float
    velocity_sigma_m_s: float
    seed: int


@dataclass(frozen=True, kw_only=True)
class SimParams:
    dt_s: float
    duration_s: float
    wind_m_s: tuple[float, float] = (0.0, 0.0)   # steady wind [north, east]: gcs sim's vehicles and the bundled stub's


@dataclass(frozen=True, kw_only=True)
class Safety:
    min_separation_m: float
    altitude_band_m: tuple[float, float]
    horizon_s: float
    policy: str                        # hold_all | land_all | land_offender
    geofence_margin_m: float = 5.0     # how far outside the area a vehicle may fly
    tolerance: float = 0.1             # speed and acceleration may exceed v_max, a_max by this fraction


@dataclass(frozen=True, kw_only=True)
class FlightParams:
    connect_timeout_s: float
    on_finish: str                     # land | hold
    on_abort: str                      # land | hold
    vehicle_loss: str                  # continue | hold
    stale_state_s: float
    signing_key_file: str | None = None  # MAVLink 2 signing key file (px4wire.signing); None: unsigned
    offboard_loss: str = "land"        # COM_OBL_RC_ACT set before arming: land | hold | vehicle (leave it)
    vehicle_return: str = "rejoin"     # a lost vehicle heard again: rejoin | land


@dataclass(frozen=True, kw_only=True)
class Mission:
    name: str
    geodetic_origin: GeodeticOrigin
    area: Area
    start_m: tuple[float, float]
    goal_m: tuple[float, float]
    obstacles: tuple[Obstacle, ...]
    popup_obstacles: tuple[Obstacle, ...]
    moving_obstacles: tuple[MovingObstacle, ...]
    vehicles: tuple[Vehicle, ...]
    adjacency: np.ndarray              # (n, n) a_ij of eq. 3: i receives from j
    limits: Limits
    planner: PlannerParams
    control: ControlParams
    noise: Noise
    sim: SimParams
    safety: Safety
    flight: FlightParams
    waypoints_m: tuple[tuple[float, float], ...] = ()   # route.waypoints_m: visited in order between start and goal
    fence_m: tuple[tuple[tuple[float, float], ...], ...] = ()   # inclusion polygons; () : the area is the fence

    @property
    def offsets_sf_m(self) -> np.ndarray:
        """(n, 2) every vehicle's formation offset d_0i (along, right) in the leader's SF frame (eq. 13)."""
        return np.array([v.offset_m[:2] for v in self.vehicles])

    @property
    def leader_index(self) -> int:
        return next(i for i, v in enumerate(self.vehicles) if v.role == "leader")

    def obstacles_known_at(self, t_s: float) -> tuple[Obstacle, ...]:
        """Static obstacles plus the pop-up ones known by time t_s (for re-planning)."""
        return self.obstacles + tuple(o for o in self.popup_obstacles if o.known_at_s <= t_s)


BUNDLED = Path(__file__).with_name("bundled")       # the paper mission and the scenario suite, in the package


def bundled() -> list[str]:
    """The bundled missions' names: "paper", "scenarios/head_on", ..."""
    return sorted(str(p.relative_to(BUNDLED).with_suffix("")) for p in BUNDLED.glob("**/*.json"))


def resolve(source: str | Path) -> Path:
    """A mission file's (or folder's) path: `source` itself when it exists, else the bundled
    mission of that name ("paper", "head_on" or "scenarios/head_on", with or without
    ".json") or the bundled folder ("scenarios"), so `gcs fly paper` and `gcs sweep
    scenarios` work from any folder after `pipx install`. MissionError otherwise."""
    p = Path(source)
    if p.exists():
        return p
    name, names = str(source).removesuffix(".json"), bundled()
    for known in (name, f"scenarios/{name}"):
        if known in names:
            return BUNDLED / f"{known}.json"
    if name in {n.rpartition("/")[0] for n in names} - {""}:
        return BUNDLED / name
    if "/" in str(source) or str(source).endswith(".json"):
        return p                                  # a path: load() says it cannot be read
    raise MissionError(f"{source}: no such mission file, and no bundled mission of that name "
                       f"(bundled: {', '.join(names)})")


def load(path: str | Path) -> Mission:
    """Read and validate a mission file (or a bundled mission by name: resolve()); raises
    MissionError naming the file and field."""
    p = resolve(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise MissionError(f"{p}: cannot read mission file ({e.strerror or e})") from None
    except UnicodeDecodeError:
        raise MissionError(f"{p}: not a UTF-8 text file") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise MissionError(f"{p}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    try:
        m = parse(data)
    except MissionError as e:
        raise MissionError(f"{p}: {e}") from None
    key = m.flight.signing_key_file
    if key is not None and not Path(key).is_absolute():       # relative to the mission file
        m = replace(m, flight=replace(m.flight, signing_key_file=str(p.parent / key)))
    return m


SCHEMA_FILE = Path(__file__).with_name("mission.schema.json")     # `gcs schema`; tests keep it current


def json_schema(documents: list | None = None) -> dict:
    """The mission format's JSON Schema: the published one (SCHEMA_FILE), or, given mission
    documents, the one their parse records (gcs.mission._schema.record)."""
    if documents is None:
        return json.loads(SCHEMA_FILE.read_text())
    from gcs.mission._schema import record

    schema = record(parse, documents)
    schema["title"] = "formation-gcs mission"
    return schema


def parse(data: object) -> Mission:
    """Validate a decoded JSON document into a Mission."""
    root = Obj(data, "")
    name = root.str("name", "mission")
    root.raw("description", "", spec={"type": "string"})
    schema = root.raw("$schema", None, spec={"type": "string"})   # an editor's pointer to the format's JSON Schema
    if schema is not None and not isinstance(schema, str):
        raise MissionError(f"$schema: expected a string (a URI), got {schema!r}")
    geo = _geodetic(root.obj("geodetic_origin"))
    area = _area(root.obj("area"))
    limits = _limits(root.obj("limits"))
    vehicles = _vehicles(root.list("vehicles"), area)
    leader = next(v for v in vehicles if v.role == "leader")
    fence = _fence(root.obj("geofence", required=False), area, geo)
    route = root.obj("route")
    start = route.vec("start_m", 2, list(leader.position_m))
    goal = route.vec("goal_m", 2)
    waypoints = tuple((p[0], p[1]) for p in (vector(w, f"route.waypoints_m[{k}]", 2)
                                             for k, w in enumerate(route.list("waypoints_m", []))))
    route.done()
    points = [("route.start_m", start), ("route.goal_m", goal)]
    points += [(f"route.waypoints_m[{k}]", w) for k, w in enumerate(waypoints)]
    for where, p in points:
        if not area.contains(p):
            raise MissionError(f"{where}: {list(p)} is outside the area "
                               f"(0..{area.size_m[0]:g}, 0..{area.size_m[1]:g})")
        if fence and not any(geometry.inside(np.array(p), np.array(f)) for f in fence):
            raise MissionError(f"{where}: {list(p)} is outside every geofence polygon")
    obstacles = _obstacles(root.list("obstacles", []), "obstacles", popup=False, area=area, geo=geo)
    popups = _obstacles(root.list("popup_obstacles", []), "popup_obstacles", popup=True, area=area, geo=geo)
    moving = _moving(root.list("moving_obstacles", []))
    _unique([o.id for o in obstacles + popups] + [m.id for m in moving], "obstacle id",
            ["obstacles", "popup_obstacles", "moving_obstacles"])
    adjacency = _adjacency(root.raw("communication", "complete", spec=_COMMUNICATION), vehicles)
    planner = _planner(root.obj("planner", required=False))
    control = _control(root.obj("control", required=False))
    noise = _noise(root.obj("noise", required=False))
    sim = _sim(root.obj("sim", required=False), control)
    safety = _safety(root.obj("safety", required=False), control)
    flight = _flight(root.obj("flight", required=False))
    root.done()
    return Mission(name=name, geodetic_origin=geo, area=area, start_m=start, goal_m=goal, obstacles=obstacles,
                   popup_obstacles=popups, moving_obstacles=moving, vehicles=vehicles, adjacency=adjacency,
                   limits=limits, planner=planner, control=control, noise=noise, sim=sim, safety=safety, flight=flight,
                   waypoints_m=waypoints, fence_m=fence)


def _geodetic(o: Obj) -> GeodeticOrigin:
    g = GeodeticOrigin(lat_deg=o.num("lat_deg", lo=-90, hi=90), lon_deg=o.num("lon_deg", lo=-180, hi=180),
                       alt_m=o.num("alt_m", 0.0, lo=-500, hi=9000))
    o.done()
    return g


def _area(o: Obj) -> Area:
    size = o.vec("size_m", 2)
    cells = o.raw("cells", required=True, spec={"type": "array", "items": {"type": "integer", "minimum": 2},
                                                "minItems": 2, "maxItems": 2})
    whole = isinstance(cells, list) and all(isinstance(c, int) and not isinstance(c, bool) for c in cells)
    if not (whole and len(cells) == 2):
        raise MissionError(f"area.cells: expected a list of 2 whole numbers, got {cells!r}")
    for i, s in enumerate(size):
        if s <= 0:
            raise MissionError(f"area.size_m[{i}]: must be > 0, got {s:g}")
    for i, c in enumerate(cells):
        if c < 2:
            raise MissionError(f"area.cells[{i}]: must be at least 2, got {c}")
    if not math.isclose(size[0] / cells[0], size[1] / cells[1], rel_tol=1e-9):
        raise MissionError(f"area.cells: cells must be square, got {size[0] / cells[0]:g} m x {size[1] / cells[1]:g} m")
    o.done()
    return Area(size_m=(size[0], size[1]), cells=(cells[0], cells[1]))


def _limits(o: Obj) -> Limits:
    lim = Limits(desired_speed_m_s=o.pos("desired_speed_m_s"), v_min_m_s=o.nonneg("v_min_m_s", 0.0),
                 v_max_m_s=o.pos("v_max_m_s"), a_max_m_s2=o.pos("a_max_m_s2"), delta_v_m_s=o.pos("delta_v_m_s", 2.0))
    o.done()
    if lim.v_min_m_s > lim.v_max_m_s:
        raise MissionError(f"limits.v_min_m_s: {lim.v_min_m_s:g} is above limits.v_max_m_s {lim.v_max_m_s:g}")
    lo, hi = lim.v_min_m_s + lim.delta_v_m_s, lim.v_max_m_s - lim.delta_v_m_s
    if not lo < lim.desired_speed_m_s < hi:  # eq. 18: |V_d| in (v_min + dv, v_max - dv)
        raise MissionError(f"limits.desired_speed_m_s: must lie in (v_min + delta_v, v_max - delta_v) = "
                           f"({lo:g}, {hi:g}), got {lim.desired_speed_m_s:g}")
    return lim


def _vehicles(items: list, area: Area) -> tuple[Vehicle, ...]:
    if not items:
        raise MissionError("vehicles: must list at least one vehicle")
    out = [_vehicle(i, item, area) for i, item in enumerate(items)]
    _unique([v.id for v in out], "vehicle id", ["vehicles"])
    _shared_links(out)
    leaders = [i for i, v in enumerate(out) if v.role == "leader"]
    if not leaders:
        raise MissionError("vehicles: no vehicle has role \"leader\" (exactly one must)")
    if len(leaders) > 1:
        raise MissionError(f"vehicles[{leaders[1]}].role: a second leader "
                           f"(vehicles[{leaders[0]}] is already the leader)")
    slots: dict[tuple, int] = {}
    for i, v in enumerate(out):
        key = tuple(round(x, 6) for x in v.offset_m)
        if key in slots:
            raise MissionError(f"vehicles[{i}].offset_m: {list(v.offset_m)} is the same formation slot as "
                               f"vehicles[{slots[key]}] ({out[slots[key]].id})")
        slots[key] = i
    return tuple(out)


def _vehicle(i: int, item, area: Area) -> Vehicle:
    """vehicles[i], checked on its own."""
    o = Obj(item, f"vehicles[{i}]")
    role = o.str("role", "follower", choices=("leader", "follower"))
    v = Vehicle(id=o.str("id"), role=role, position_m=o.vec("position_m", 2),
                velocity_m_s=o.vec("velocity_m_s", 2, [0.0, 0.0]),
                altitude_m=o.pos("altitude_m", 10.0), offset_m=o.vec("offset_m", 3, [0.0, 0.0, 0.0]),
                connection=o.str("connection", "stub"))
    if o.raw("sysid", None, spec={"type": "integer", "minimum": 1, "maximum": 255}) is not None:
        v = replace(v, sysid=o.int("sysid", lo=1, hi=255))
    o.done()
    if not area.contains(v.position_m):
        raise MissionError(f"vehicles[{i}].position_m: {list(v.position_m)} is outside the area "
                           f"(0..{area.size_m[0]:g}, 0..{area.size_m[1]:g})")
    if v.connection != "stub" and not _URL.match(v.connection):
        raise MissionError(f"vehicles[{i}].connection: expected \"stub\" or a MAVLink URL such as "
                           f"udpin:0.0.0.0:14540, udp://:14540, tcp:host:5760 or serial:///dev/ttyUSB0:57600, "
                           f"got {v.connection!r}")
    if role == "leader" and any(v.offset_m):
        raise MissionError(f"vehicles[{i}].offset_m: the leader's offset must be [0, 0, 0], got {list(v.offset_m)}")
    return v


def _shared_links(out: list[Vehicle]) -> None:
    """One radio or port, several vehicles: told apart by system id, so each needs its own."""
    by_link: dict[str, list[int]] = {}
    for i, v in enumerate(out):
        if v.connection != "stub":
            by_link.setdefault(v.connection, []).append(i)
    for url, idx in by_link.items():
        ids = [out[i].sysid for i in idx]
        if len(idx) > 1 and (None in ids or len(set(ids)) < len(ids)):
            k = next(i for i in idx if out[i].sysid is None or ids.count(out[i].sysid) > 1)
            raise MissionError(f"vehicles[{k}].sysid: vehicles {', '.join(out[i].id for i in idx)} share connection "
                               f"{url!r}, so each needs its own sysid")


def _obstacles(items: list, where: str, popup: bool, area: Area, geo: GeodeticOrigin) -> tuple[Obstacle, ...]:
    """Circles (center_m, radius_m, safe_radius_m) or polygons (polygon_m or polygon_deg,
    safe_margin_m): docs/zones.md."""
    out = []
    for i, item in enumerate(items):
        o = Obj(item, f"{where}[{i}]")
        oid = o.str("id")
        poly = _polygon(o, area, geo, f"obstacle {oid!r}")
        if poly is not None:
            c, r = tuple(float(x) for x in np.mean(poly, axis=0)), 0.0
            safe = o.nonneg("safe_margin_m", 0.0)
        elif not o.has("center_m"):
            raise MissionError(f"{where}[{i}]: obstacle {oid!r} needs center_m and radius_m (a circle), "
                               f"or polygon_m or polygon_deg (a polygon)")
        else:
            c, r = o.vec("center_m", 2, None), o.pos("radius_m", None)
            safe = o.num("safe_radius_m", r, lo=r)
        infl = o.num("influence_m", lo=safe)
        w = o.nonneg("threat_weight", 1.0)
        known = o.num("known_at_s", lo=0.0, lo_open=True) if popup else 0.0
        o.done()
        out.append(Obstacle(id=oid, center_m=(c[0], c[1]), radius_m=r, safe_radius_m=safe, influence_m=infl,
                            threat_weight=w, known_at_s=known,
                            polygon_m=() if poly is None else tuple((float(a), float(b)) for a, b in poly)))
    return tuple(out)


_POLYGON = {"type": "array", "items": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
            "minItems": 3}


def _polygon(o: Obj, area: Area, geo: GeodeticOrigin, what: str, key: str = "polygon") -> np.ndarray | None:
    """o's `{key}_m` (NED north, east) or `{key}_deg` ([latitude, longitude] about the
    geodetic origin) as (v, 2) metres; None when it has neither. One line naming it when
    it has fewer than 3 vertices, crosses itself or leaves the area."""
    metres = o.raw(f"{key}_m", None, spec=_POLYGON)
    degrees = o.raw(f"{key}_deg", None, spec=_POLYGON)
    if metres is not None and degrees is not None:
        raise MissionError(f"{o.at(key + '_m')}: {what} gives both {key}_m and {key}_deg (one of them)")
    if metres is None and degrees is None:
        return None
    return _ring(metres if metres is not None else degrees, o.at(f"{key}_m" if metres is not None else f"{key}_deg"),
                 degrees is not None, area, geo, what)


def _ring(value: object, where: str, degrees: bool, area: Area, geo: GeodeticOrigin, what: str) -> np.ndarray:
    if not isinstance(value, list):
        raise MissionError(f"{where}: {what}: expected a list of vertices, got {value!r}")
    pts = np.array([vector(p, f"{where}[{k}]", 2) for k, p in enumerate(value)], float).reshape(-1, 2)
    if len(pts) > 1 and np.allclose(pts[0], pts[-1]):
        pts = pts[:-1]                                   # a closed ring (GeoJSON, KML) repeats its first vertex
    if degrees:
        from gcs.mission.frames import geodetic_to_ned
        for k, (lat, lon) in enumerate(pts):
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                raise MissionError(f"{where}[{k}]: {what}: [{lat:g}, {lon:g}] is not a [latitude, longitude]")
        pts = geodetic_to_ned(geo, pts)
    if len(pts) < 3:
        raise MissionError(f"{where}: {what} has {len(pts)} vertices; a polygon needs at least 3")
    crossing = geometry.self_crossing(pts)
    if crossing is not None:
        a, b = crossing
        raise MissionError(f"{where}: {what} crosses itself (edges {a}-{(a + 1) % len(pts)} and "
                           f"{b}-{(b + 1) % len(pts)})")
    if geometry.area_m2(pts) < 1e-6:
        raise MissionError(f"{where}: {what} has no area (its vertices are in a line)")
    for k, p in enumerate(pts):
        if not area.contains(p):
            raise MissionError(f"{where}[{k}]: {what}'s vertex ({p[0]:.1f}, {p[1]:.1f}) m is outside the area "
                               f"(0..{area.size_m[0]:g}, 0..{area.size_m[1]:g})")
    return pts


def _fence(o: Obj, area: Area, geo: GeodeticOrigin) -> tuple[tuple[tuple[float, float], ...], ...]:
    """geofence.polygons_m or .polygons_deg: inclusion polygons (a vehicle must be inside
    one); none: the area plus safety.geofence_margin_m is the fence."""
    metres = o.raw("polygons_m", None, spec={"type": "array", "items": _POLYGON})
    degrees = o.raw("polygons_deg", None, spec={"type": "array", "items": _POLYGON})
    o.done()
    out = []
    for key, rings in (("polygons_m", metres), ("polygons_deg", degrees)):
        if rings is None:
            continue
        if not isinstance(rings, list):
            raise MissionError(f"geofence.{key}: expected a list of polygons, got {rings!r}")
        for k, ring in enumerate(rings):
            pts = _ring(ring, f"geofence.{key}[{k}]", key == "polygons_deg", area, geo, f"geofence polygon {k}")
            out.append(tuple((float(a), float(b)) for a, b in pts))
    return tuple(out)


def _moving(items: list) -> tuple[MovingObstacle, ...]:
    out = []
    for i, item in enumerate(items):
        o = Obj(item, f"moving_obstacles[{i}]")
        oid, start, speed = o.str("id"), o.vec("start_m", 2), o.nonneg("speed_m_s")
        heading = o.num("heading_deg", lo=-360, hi=360)
        safe = o.pos("safe_radius_m")
        infl = o.num("influence_m", lo=safe, lo_open=True)
        o.done()
        out.append(MovingObstacle(id=oid, start_m=start, speed_m_s=speed, heading_deg=heading, influence_m=infl,
                                  safe_radius_m=safe))
    return tuple(out)


_COMMUNICATION = {"oneOf": [{"const": "complete"},
                            {"type": "array", "items": {"type": "array", "items": {"type": "string"},
                                                        "minItems": 2, "maxItems": 2}}]}


def _adjacency(spec, vehicles: tuple[Vehicle, ...]) -> np.ndarray:
    """Eq. 3: a_ij = 1 when i receives from j. "complete" (the paper's graph) or a list of
    directed edges [receiver_id, sender_id]."""
    n = len(vehicles)
    if spec == "complete":
        return np.ones((n, n)) - np.eye(n)
    if not isinstance(spec, list):
        raise MissionError("communication: expected \"complete\" or a list of [receiver_id, sender_id] edges")
    index = {v.id: i for i, v in enumerate(vehicles)}
    a = np.zeros((n, n))
    for k, edge in enumerate(spec):
        if not (isinstance(edge, list) and len(edge) == 2 and all(isinstance(e, str) for e in edge)):
            raise MissionError(f"communication[{k}]: expected [receiver_id, sender_id], got {edge!r}")
        for e in edge:
            if e not in index:
                raise MissionError(f"communication[{k}]: unknown vehicle id {e!r} (known: {', '.join(index)})")
        if edge[0] == edge[1]:
            raise MissionError(f"communication[{k}]: a vehicle cannot be its own neighbour ({edge[0]!r})")
        a[index[edge[0]], index[edge[1]]] = 1.0
    for i, v in enumerate(vehicles):
        if n > 1 and a[i].sum() == 0:
            raise MissionError(f"communication: vehicle {v.id!r} receives from nobody "
                               f"(every vehicle needs a neighbour)")
    return a


def _planner(o: Obj) -> PlannerParams:
    p = PlannerParams(mode=o.str("mode", "paper", choices=PLANNER_MODES), m_a=o.num("m_a", 0.5, lo=0.0, hi=1.0),
                      max_repair_iterations=o.int("max_repair_iterations", 200),
                      check_turn_radius=o.bool("check_turn_radius", True),
                      formation_shift=o.bool("formation_shift", True),
                      frame_smoothing=o.num("frame_smoothing", 2.0, lo=0.0, hi=10.0))
    o.done()
    return p


def _control(o: Obj) -> ControlParams:
    rep = o.obj("vehicle_repulsion", required=False)
    r_min = rep.pos("r_min_m", 5.0)
    repulsion = Repulsion(b=rep.pos("b", 1.0), c_m=rep.pos("c_m", 5.0), r_min_m=r_min,
                          r_max_m=rep.num("r_max_m", 15.0, lo=r_min, lo_open=True))
    rep.done()
    ob, oc = o.pos("obstacle_b", 1.0), o.pos("obstacle_c_m", 10.0)
    c = ControlParams(rate_hz=o.pos("rate_hz", 50.0), l1_m=o.pos("l1_m", 15.0), vehicle_repulsion=repulsion,
                      obstacle_b=ob, obstacle_c_m=oc,
                      moving_obstacle_b=o.pos("moving_obstacle_b", ob),
                      moving_obstacle_c_m=o.pos("moving_obstacle_c_m", oc),
                      leak_tau_s=o.pos("leak_tau_s", 1.0), mass_factor=o.pos("mass_factor", 1.0),
                      traditional_kp=o.pos("traditional_kp", 0.5),
                      obstacle_guard=o.bool("obstacle_guard", True), response_s=o.pos("response_s", 0.8),
                      speed_rule=o.str("speed_rule", "shared_rate", choices=("shared_rate", "constant")),
                      clearance_m=o.nonneg("clearance_m", 2.0), track_kp=o.nonneg("track_kp", 1.0),
                      track_ki_1_s=o.nonneg("track_ki_1_s", 1.0),
                      track_max_m_s=o.nonneg("track_max_m_s", 3.0),
                      moving_rule=o.str("moving_rule", "front", choices=("front", "printed")),
                      moving_turn=o.str("moving_turn", "behind", choices=("behind", "printed")),
                      moving_evasion=o.bool("moving_evasion", True), separation_guard=o.bool("separation_guard", True),
                      guard_recover_1_s=o.nonneg("guard_recover_1_s", 2.0),
                      formation_level=o.str("formation_level", "sidestep", choices=("sidestep", "timing", "off")),
                      catch_up_1_s=o.nonneg("catch_up_1_s", 0.5), join_kp=o.nonneg("join_kp", 1.0),
                      velocity_bias_tau_s=o.nonneg("velocity_bias_tau_s", 1.0))
    o.done()
    return c


def _noise(o: Obj) -> Noise:
    n = Noise(position_sigma_m=o.nonneg("position_sigma_m", 0.0),
              velocity_sigma_m_s=o.nonneg("velocity_sigma_m_s", 0.0), seed=o.int("seed", 0, lo=0))
    o.done()
    return n


def _sim(o: Obj, control: ControlParams) -> SimParams:
    s = SimParams(dt_s=o.pos("dt_s", 0.001), duration_s=o.pos("duration_s", 50.0),
                  wind_m_s=o.vec("wind_m_s", 2, [0.0, 0.0]))
    o.done()
    if s.dt_s > 1.0 / control.rate_hz:
        raise MissionError(f"sim.dt_s: the physics step {s.dt_s:g} s must not exceed the control period "
                           f"1/control.rate_hz = {1.0 / control.rate_hz:g} s")
    if s.duration_s < s.dt_s:
        raise MissionError(f"sim.duration_s: must be at least one step ({s.dt_s:g} s), got {s.duration_s:g}")
    return s


def _safety(o: Obj, control: ControlParams) -> Safety:
    band = o.vec("altitude_band_m", 2, [1.0, 120.0])
    s = Safety(min_separation_m=o.pos("min_separation_m", control.vehicle_repulsion.r_min_m), altitude_band_m=band,
               horizon_s=o.pos("horizon_s", 1.0),
               policy=o.str("policy", "hold_all", choices=("hold_all", "land_all", "land_offender")),
               geofence_margin_m=o.nonneg("geofence_margin_m", 5.0), tolerance=o.nonneg("tolerance", 0.1))
    o.done()
    if not 0 <= band[0] < band[1]:
        raise MissionError(f"safety.altitude_band_m: expected [low, high] with 0 <= low < high, got {list(band)}")
    return s


def _flight(o: Obj) -> FlightParams:
    f = FlightParams(connect_timeout_s=o.pos("connect_timeout_s", 10.0),
                     on_finish=o.str("on_finish", "land", choices=("land", "hold")),
                     on_abort=o.str("on_abort", "hold", choices=("land", "hold")),
                     vehicle_loss=o.str("vehicle_loss", "continue", choices=("continue", "hold")),
                     stale_state_s=o.pos("stale_state_s", 0.5),
                     signing_key_file=o.str("signing_key_file") if o.raw("signing_key_file", None,
                                                        spec={"type": "string"}) is not None else None,
                     offboard_loss=o.str("offboard_loss", "land", choices=("land", "hold", "vehicle")),
                     vehicle_return=o.str("vehicle_return", "rejoin", choices=("rejoin", "land")))
    o.done()
    return f


def _unique(ids: list[str], what: str, where: list[str]) -> None:
    seen = set()
    for x in ids:
        if x in seen:
            raise MissionError(f"{' / '.join(where)}: duplicate {what} {x!r}")
        seen.add(x)
