"""The leader's route end to end: grid, A*, Hermite fit and repair (sections 2.1-2.2).

plan_leader_path is the ordinary call for the first plan and for every re-plan: give it
the position to plan from (the leader's current one in flight) and the obstacles known
now (gcs.mission.Mission.obstacles_known_at(t)); nothing else changes.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from gcs.errors import PlanningError
from gcs.mission import geometry
from gcs.planning.astar import Route, plan
from gcs.planning.grid import Grid, build_grid, clearance, densify
from gcs.planning.repair import FittedPath, fit_route

if TYPE_CHECKING:
    from gcs.mission import Mission, Obstacle


@dataclass(frozen=True)
class LeaderPlan:
    grid: Grid
    route: Route           # the grid route and its scores (Table 1)
    fitted: FittedPath     # the Hermite curve the formation flies

    @property
    def collision_free(self) -> bool:
        return self.route.collision_free and self.fitted.collision_free


def plan_leader_path(mission: Mission, start_m: Sequence[float] | np.ndarray | None = None,
                     obstacles: Iterable[Obstacle] | None = None, mode: str | None = None,
                     waypoints_m: Sequence | None = None) -> LeaderPlan:
    """Plan the leader's path for `mission` from start_m (default: the mission's start)
    around `obstacles` (default: the static ones), in `mode` (default: the mission's),
    through waypoints_m (k, 2) in order (default: the mission's route.waypoints_m): A*
    leg by leg, then one Hermite curve through every leg with the waypoints as knots."""
    obstacles = mission.obstacles if obstacles is None else obstacles
    grid = build_grid(mission.area, obstacles, mission.fence_m)
    mode = mode or mission.planner.mode
    via = mission.waypoints_m if waypoints_m is None else waypoints_m
    stops = [tuple(mission.start_m if start_m is None else start_m)] + [tuple(w) for w in via] + [mission.goal_m]
    legs = [plan(grid, a, b, mode, mission.planner.m_a) for a, b in zip(stops[:-1], stops[1:], strict=True)]
    route = legs[0] if len(legs) == 1 else _joined(legs)
    turn = mission.limits.turn_radius_m if mission.planner.check_turn_radius else None
    if len(legs) == 1:
        path, pinned, tangents = route.path_m, np.zeros(0, int), None
    else:
        # each leg string-pulled: straight where its line is clear, A*'s staircase cut to the
        # corners round what blocks it (the staircase bent the legs' directions at the waypoints)
        flown = [_pulled(leg.path_m, grid) for leg in legs]
        joints = np.cumsum([len(f) - 1 for f in flown])[:-1]            # the waypoints' indices in the polyline
        joined = np.vstack([flown[0]] + [f[1:] for f in flown[1:]])
        try:
            path, pinned, tangents = fly_by(joined, joints, turn if turn is not None else 0.0)
        except WaypointTurnError as e:
            w = via[e.index]
            raise WaypointTurnError(e.index, f"{_fmt(w)} {e.why}") from None
    try:
        fitted = fit_route(path, grid.obstacles, turn, mission.planner.max_repair_iterations, fixed=pinned,
                           fixed_tangents=tangents)
    except PlanningError as e:
        if len(legs) == 1:
            raise
        raise PlanningError(f"{e} (on the route through {len(via)} waypoints)") from None
    return LeaderPlan(grid, route, fitted)


FLY_BY_RADIUS_FACTOR = 2.0    # a waypoint's turn is rounded at this many turn radii (a Hermite curve is no arc)
FLY_BY_MAX_LEG = 0.45         # and starts at most this fraction of either leg away from it
FLY_BY_NEED_FACTOR = 1.5      # a turn whose legs leave less room than for this many turn radii is refused


class WaypointTurnError(PlanningError):
    """A waypoint whose turn cannot be rounded at the turn radius within its legs."""

    def __init__(self, index: int, why: str):
        super().__init__(f"waypoint {index} {why}")
        self.index, self.why = index, why


def fly_by(path_m: np.ndarray, joints: np.ndarray, min_radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The polyline (k, 2) with each waypoint (the vertices at joints) that turns replaced
    by two vertices on its legs, FLY_BY_RADIUS_FACTOR min_radius_m tan(turn / 2) from it,
    at most FLY_BY_MAX_LEG of either leg (a fly-by waypoint, as
    PX4 flies one: the path rounds the corner within the turn limit instead of passing
    through it); the indices of the vertices the curve must pass through (the new ones,
    or the waypoint itself where it does not turn), and the curve's dP/du at each (along
    the leg, a unit vector or longer for a wide turn; NaN: eq. 7's). The legs are A*'s, so the new vertices lie on a
    collision-free polyline. WaypointTurnError for a waypoint whose legs leave no room
    to round it even at min_radius_m (the turn limit v_des^2 / a_max)."""
    path_m = np.asarray(path_m, float)
    arc = geometry.arc_lengths(path_m)
    bounds = np.concatenate([[0], joints, [len(path_m) - 1]])
    out: list[np.ndarray] = []
    pinned: list[int] = []
    tangents: list[np.ndarray] = []
    last = 0
    for k, j in enumerate(joints):
        w = path_m[j]
        before, after = arc[j] - arc[bounds[k]], arc[bounds[k + 2]] - arc[j]
        a = _at(path_m, arc, arc[j] - min(FLY_BY_LOOK_M, FLY_BY_MAX_LEG * before))
        b = _at(path_m, arc, arc[j] + min(FLY_BY_LOOK_M, FLY_BY_MAX_LEG * after))
        u_in, u_out = _unit(w - a), _unit(b - w)
        turn = float(np.arccos(np.clip(u_in @ u_out, -1.0, 1.0))) if before > 0 and after > 0 else 0.0
        room = FLY_BY_MAX_LEG * min(before, after)
        half = np.tan(min(turn, np.pi - 1e-3) / 2.0)
        need = FLY_BY_NEED_FACTOR * min_radius_m * half     # a Hermite bend is tighter than the arc it stands for
        if need > room and turn > np.radians(FLY_BY_MIN_TURN_DEG):
            raise WaypointTurnError(k, f"turns {np.degrees(turn):.0f} degrees between legs of {before:.1f} m and "
                                       f"{after:.1f} m: rounding it at the turn radius {min_radius_m:g} m "
                                       f"(v_des^2 / a_max) needs legs of at least "
                                       f"{need / FLY_BY_MAX_LEG:.1f} m")
        d = min(FLY_BY_RADIUS_FACTOR * min_radius_m * half, room)
        rounded = turn > np.radians(FLY_BY_MIN_TURN_DEG) and d > 0.5
        # a staircase vertex just before the entry (or after the leave) would bend the curve there
        crowd = max(FLY_BY_CROWD * d, FLY_BY_CROWD_MIN_M) if rounded else 0.0
        out += [path_m[i] for i in range(last, len(path_m)) if arc[i] < arc[j] - d - crowd - 1e-9 and i < j]
        if rounded:
            entry, leave = _at(path_m, arc, arc[j] - d), _at(path_m, arc, arc[j] + d)
            pinned += [len(out), len(out) + 1]
            out += [entry, leave]
            # dP/du of the arc of radius d / tan(turn / 2) that the bend stands for, u the chord
            # (a cubic's end slope for an arc: 4 r tan(angle / 4)): unit slopes bent a 160-degree
            # turn at a third of its radius
            chord = max(float(np.linalg.norm(leave - entry)), 1e-9)
            slope = max(1.0, 4.0 * d / half * np.tan(turn / 4.0) / chord)
            tangents += [slope * u_in, slope * u_out]          # the legs' directions, A*'s steps averaged
            last = int(np.searchsorted(arc, arc[j] + d + crowd + 1e-9))
        else:
            pinned.append(len(out))
            out.append(w)
            tangents.append(np.full(2, np.nan))
            last = j + 1
    out += [path_m[i] for i in range(last, len(path_m))]
    return np.array(out), np.array(pinned, int), np.array(tangents, float).reshape(-1, 2)


FLY_BY_LOOK_M = 20.0          # a leg's direction at a waypoint: over this much of it (A*'s staircase averaged)
FLY_BY_MIN_TURN_DEG = 10.0    # a waypoint that turns less is flown through
FLY_BY_CROWD, FLY_BY_CROWD_MIN_M = 0.5, 3.0   # no leg vertex this near (x d, or m) before the entry or after the leave


def _pulled(path_m: np.ndarray, grid: Grid) -> np.ndarray:
    """A leg's polyline (k, 2) with every vertex dropped that a clear chord can skip:
    from each kept vertex, on to the farthest one in clear sight."""
    out, i = [0], 0
    while i < len(path_m) - 1:
        j = next(j for j in range(len(path_m) - 1, i, -1) if j == i + 1 or not _blocked(path_m[[i, j]], grid))
        out.append(j)
        i = j
    return path_m[out]


def _blocked(segment_m: np.ndarray, grid: Grid) -> bool:
    """Whether the straight segment (2, 2) comes within a safe radius, or leaves the fence."""
    return grid.obstacles.any and bool(clearance(densify(segment_m, grid.cell_m / 4), grid.obstacles).min() < 0.0)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _at(path_m: np.ndarray, arc: np.ndarray, s: float) -> np.ndarray:
    return np.array([np.interp(s, arc, path_m[:, 0]), np.interp(s, arc, path_m[:, 1])])


def _fmt(p) -> str:
    return f"({p[0]:.1f}, {p[1]:.1f}) m"


def _joined(legs: list[Route]) -> Route:
    """One route of consecutive legs (each starts where the last ended), scores summed."""
    path = np.vstack([legs[0].path_m] + [leg.path_m[1:] for leg in legs[1:]])
    cells = np.vstack([legs[0].cells] + [leg.cells[1:] for leg in legs[1:]])
    return replace(legs[0], cells=cells, path_m=path, expanded=sum(leg.expanded for leg in legs),
                   length_m=sum(leg.length_m for leg in legs), threat_cost=sum(leg.threat_cost for leg in legs),
                   min_clearance_m=min(leg.min_clearance_m for leg in legs), time_ms=sum(leg.time_ms for leg in legs))
