"""The safety monitor: limits from the mission, checked on the measured state and, a
short horizon ahead, on the state the current commands lead to. Independent of the
controller (it shares no code with gcs.control), pure functions over (n, 3) arrays in
the mission's NED frame; gcs fly acts on what it returns (policy) and logs it.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gcs.mission import geometry, neighbours

if TYPE_CHECKING:
    from gcs.mission import Mission, Obstacle
    from gcs.planning.formation import PathTables

KINDS = ("separation", "obstacle", "geofence", "altitude", "speed", "accel")


@dataclass(frozen=True, kw_only=True)
class Limits:
    min_separation_m: float
    area_m: tuple[float, float]          # the mission area, north x east from the origin
    geofence_margin_m: float             # how far outside the area a vehicle may be
    altitude_band_m: tuple[float, float]  # above the origin, positive up
    v_max_m_s: float
    a_max_m_s2: float
    tolerance: float                     # speed and acceleration may exceed their limits by this fraction
    horizon_s: float
    response_s: float                    # the vehicles' velocity response time (prediction)
    static_centre_m: np.ndarray          # (V, 2) the static obstacles' cores' vertices (gcs.mission.geometry)
    static_safe_m: np.ndarray            # (k,) the safe distance from each core
    static_ids: tuple[str, ...]
    moving_start_m: np.ndarray           # (m, 2)
    moving_vel_m_s: np.ndarray           # (m, 2)
    moving_safe_m: np.ndarray            # (m,)
    moving_ids: tuple[str, ...]
    static_first: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))   # (k + 1,) cores' first vertices
    fence_vert_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))   # (F, 2) inclusion polygons, if any
    fence_first: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))

    @classmethod
    def of(cls, mission: Mission, static: Iterable[Obstacle] | None = None) -> Limits:
        """From a mission; `static`: the static obstacles known now (default: the fixed ones)."""
        s, m = mission.safety, mission
        st = list(m.obstacles if static is None else static)
        mv = list(m.moving_obstacles)
        vert, first = geometry.cores([o.core_m for o in st])
        fence_vert, fence_first = geometry.cores([np.asarray(f, float) for f in m.fence_m])
        return cls(min_separation_m=s.min_separation_m, area_m=m.area.size_m, geofence_margin_m=s.geofence_margin_m,
                   altitude_band_m=s.altitude_band_m, v_max_m_s=m.limits.v_max_m_s, a_max_m_s2=m.limits.a_max_m_s2,
                   tolerance=s.tolerance, horizon_s=s.horizon_s, response_s=m.control.response_s,
                   static_centre_m=vert, static_first=first, fence_vert_m=fence_vert, fence_first=fence_first,
                   static_safe_m=np.array([o.safe_radius_m for o in st]), static_ids=tuple(o.id for o in st),
                   moving_start_m=np.array([o.start_m for o in mv], float).reshape(-1, 2),
                   moving_vel_m_s=np.array([o.velocity_ne_m_s for o in mv], float).reshape(-1, 2),
                   moving_safe_m=np.array([o.safe_radius_m for o in mv]), moving_ids=tuple(o.id for o in mv))

    def static_distance(self, xy: np.ndarray) -> np.ndarray:
        """(a, k) distance from points (a, 2) to every static obstacle's core (a polygon's
        boundary, negative inside)."""
        return geometry.signed_distance(xy, self.static_centre_m, self.static_first)

    def outside_fence(self, xy: np.ndarray) -> np.ndarray:
        """(a,) how far outside every fence polygon each point (a, 2) is, m (<= 0 inside one;
        -inf without fence polygons)."""
        if len(self.fence_first) < 2:
            return np.full(len(xy), -np.inf)
        return np.min(geometry.signed_distance(xy, self.fence_vert_m, self.fence_first), axis=1)


@dataclass(frozen=True)
class Violation:
    kind: str                            # one of KINDS
    vehicles: tuple[int, ...]            # who: one index, or the pair for separation
    value: float                         # what was measured or predicted
    limit: float
    predicted: bool                      # True: a horizon ahead on the current commands
    what: str = ""                       # the obstacle id, or which side of the fence

    def text(self, names: Sequence[str]) -> str:
        """One line naming what, who and by how much (the caller adds when)."""
        who = "-".join(names[i] for i in self.vehicles)
        head = f"safety: {'predicted' if self.predicted else 'actual'} {self.kind} violation: {who}"
        if self.kind == "obstacle":
            return f"{head} {self.value:.2f} m from {self.what}'s core, inside its {self.limit:g} m safe distance"
        if self.kind == "geofence" and self.what == "polygon":
            return f"{head} {self.value:.2f} m beyond the fence polygons"
        if self.kind == "geofence":
            return f"{head} {self.value:.2f} m beyond the area's {self.what} fence"
        if self.kind == "altitude":
            side = "above" if self.value > self.limit else "below"
            return f"{head} at {self.value:.2f} m, {side} the band's {self.limit:g} m"
        unit = {"separation": "m", "speed": "m/s", "accel": "m/s^2"}[self.kind]
        cmp = "<" if self.kind == "separation" else ">"
        return f"{head}{' ' + self.what if self.what else ''} {self.value:.2f} {unit} {cmp} {self.limit:.2f} {unit}"


def predict(pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray, cmd_ned_m_s: np.ndarray, h_s: float,
            response_s: float) -> np.ndarray:
    """(n, 3) positions h_s ahead when each vehicle's velocity follows its command with a
    first-order lag response_s (the stub's and, roughly, PX4's velocity loop)."""
    lag = response_s * (1.0 - np.exp(-h_s / response_s)) if response_s > 0 else 0.0
    return pos_ned_m + cmd_ned_m_s * h_s + (vel_ned_m_s - cmd_ned_m_s) * lag


def check(t_s: float | None, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray, cmd_ned_m_s: np.ndarray,
          accel_m_s2: np.ndarray | None, lim: Limits, active: np.ndarray | None = None,
          at_altitude: np.ndarray | None = None) -> list[Violation]:
    """Every violation now and a horizon ahead. t_s: the moving obstacles' clock (None:
    they are not under way yet, and are not judged); pos, vel, cmd (n, 3) NED; accel_m_s2 (n,)
    horizontal acceleration measured over a short window (None: not checked); active (n,)
    bool: vehicles still flown (default all); at_altitude (n,) bool: vehicles past their
    climb, to which the altitude band's floor applies (default all)."""
    n = len(pos_ned_m)
    active = np.ones(n, bool) if active is None else np.asarray(active, bool)
    at_altitude = np.ones(n, bool) if at_altitude is None else np.asarray(at_altitude, bool)
    out: list[Violation] = []
    for predicted, h in ((False, 0.0), (True, lim.horizon_s)):
        p = pos_ned_m if not predicted else predict(pos_ned_m, vel_ned_m_s, cmd_ned_m_s, h, lim.response_s)
        out += _geometry(p, None if t_s is None else t_s + h, lim, active, at_altitude, predicted)
    speed = np.linalg.norm(vel_ned_m_s[:, :2], axis=1)
    cmd_speed = np.linalg.norm(cmd_ned_m_s[:, :2], axis=1)
    v_lim = lim.v_max_m_s * (1.0 + lim.tolerance)
    for i in np.flatnonzero(active & (speed > v_lim)):
        out.append(Violation("speed", (int(i),), float(speed[i]), v_lim, False))
    for i in np.flatnonzero(active & (cmd_speed > v_lim)):
        out.append(Violation("speed", (int(i),), float(cmd_speed[i]), v_lim, True, "commanded"))
    if accel_m_s2 is not None:
        a_lim = lim.a_max_m_s2 * (1.0 + lim.tolerance)
        for i in np.flatnonzero(active & (accel_m_s2 > a_lim)):
            out.append(Violation("accel", (int(i),), float(accel_m_s2[i]), a_lim, False))
    return out


_SIDES = ("south", "north", "west", "east")


def _geometry(p: np.ndarray, t_s: float | None, lim: Limits, active, at_altitude, predicted: bool) -> list[Violation]:
    out = []
    idx = np.flatnonzero(active)
    xy = p[:, :2]
    # separation: only the pairs the neighbour tree finds within it (gcs.mission.neighbours)
    pa, pb = neighbours.pairs_within(xy[idx], lim.min_separation_m)
    for a, b, d in zip(pa, pb, np.linalg.norm(xy[idx[pa]] - xy[idx[pb]], axis=1), strict=True):
        out.append(Violation("separation", (int(idx[a]), int(idx[b])), float(d), lim.min_separation_m, predicted))
    # static and moving obstacles: the safe radius
    dists = [(lim.static_distance(xy[idx]), lim.static_safe_m, lim.static_ids)]
    if t_s is not None:
        c = lim.moving_start_m + t_s * lim.moving_vel_m_s
        dists.append((np.linalg.norm(xy[idx, None, :] - c[None], axis=-1), lim.moving_safe_m, lim.moving_ids))
    for dist, r, ids in dists:                                           # (a, k) from each core
        for a, k in zip(*np.nonzero(dist < r[None]), strict=True):
            out.append(Violation("obstacle", (int(idx[a]),), float(dist[a, k]), float(r[k]), predicted, ids[k]))
    # geofence: the area plus its margin, and the altitude band
    m = lim.geofence_margin_m
    beyond = np.column_stack([-m - xy[:, 0], xy[:, 0] - lim.area_m[0] - m,
                              -m - xy[:, 1], xy[:, 1] - lim.area_m[1] - m])      # (n, 4): south, north, west, east
    alt = -p[:, 2]
    lo, hi = lim.altitude_band_m
    out_of_band = (alt > hi) | (at_altitude & (alt < lo))
    fence = lim.outside_fence(xy) - m                                    # (n,): the fence polygons plus the margin
    for i in idx[(beyond[idx].max(axis=1) > 0) | out_of_band[idx] | (fence[idx] > 0)]:   # the few at fault
        k = int(np.argmax(beyond[i]))
        if beyond[i, k] > 0:
            out.append(Violation("geofence", (int(i),), float(beyond[i, k]), 0.0, predicted, _SIDES[k]))
        elif fence[i] > 0:
            out.append(Violation("geofence", (int(i),), float(fence[i]), 0.0, predicted, "polygon"))
        if out_of_band[i]:
            out.append(Violation("altitude", (int(i),), float(alt[i]), hi if alt[i] > hi else lo, predicted))
    return out


@dataclass(frozen=True)
class PlanReport:
    errors: list[str]                    # any one refuses the mission
    warnings: list[str]


def check_plan(mission: Mission, tables: PathTables, static: Iterable[Obstacle] | None = None) -> PlanReport:
    """The pre-arm check of the whole plan: the leader's path and every follower's
    (tables.points_m, (n, N, 2)) against the geofence, the known static obstacles' safe
    radii and the turn-radius limit v_des^2 / a_max (docs/paper-reading.md §4); the mission's altitudes
    against the band, and its formation slots and spawn points against the minimum
    separation. A follower path that turns tighter than the limit only warns: a
    multicopter slows there and the coordinator (eq. 19) lets it catch up after."""
    m, s = mission, mission.safety
    names = [v.id for v in m.vehicles]
    errors: list[str] = []
    warnings: list[str] = []
    static = list(m.obstacles if static is None else static)
    lim = Limits.of(m, static)
    pts = tables.points_m
    size_n, size_e = m.area.size_m
    g = s.geofence_margin_m                             # the same fence as the monitor's
    for i, name in enumerate(names):
        p = pts[i]
        out = (p[:, 0] < -g) | (p[:, 0] > size_n + g) | (p[:, 1] < -g) | (p[:, 1] > size_e + g)
        out |= lim.outside_fence(p) > g
        if out.any():
            k = int(np.flatnonzero(out)[0])
            fence = "the fence polygons" if m.fence_m else "the area"
            errors.append(f"{name}'s path leaves the geofence ({fence} plus {g:g} m) at "
                          f"({p[k, 0]:.1f}, {p[k, 1]:.1f}) m")
        dist = lim.static_distance(p)                                   # (N, k) from every core
        for j, o in enumerate(static):
            if dist[:, j].min() < o.safe_radius_m:
                k = int(dist[:, j].argmin())
                where = "centre" if not o.polygon_m else "boundary"
                errors.append(f"{name}'s path passes {dist[k, j]:.1f} m from {o.id}'s {where}, inside its "
                              f"{o.safe_radius_m:g} m safe distance, at ({p[k, 0]:.1f}, {p[k, 1]:.1f}) m")
        r, k = _min_turn_radius(p)
        limit = m.limits.turn_radius_m
        if r < limit:
            text = (f"{name}'s path turns at a {r:.1f} m radius at ({p[k, 0]:.1f}, {p[k, 1]:.1f}) m, tighter than "
                    f"v_des^2 / a_max = {limit:.1f} m")
            (errors if i == m.leader_index else warnings).append(text + ("" if i == m.leader_index else
                                                                        ": it will slow there"))
        alt = m.vehicles[i].altitude_m
        lo, hi = s.altitude_band_m
        if not lo <= alt <= hi:
            errors.append(f"{name}'s altitude {alt:g} m is outside the safety band {lo:g}-{hi:g} m")
    for what, xy in (("formation slots", m.offsets_sf_m),
                     ("spawn points", np.array([v.position_m for v in m.vehicles]))):
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.diag(np.full(len(xy), np.inf))
        a, b = np.unravel_index(np.argmin(d), d.shape)
        if d[a, b] < s.min_separation_m:
            errors.append(f"{what} of {names[a]} and {names[b]} are {d[a, b]:.1f} m apart, under the "
                          f"{s.min_separation_m:g} m minimum separation")
    return PlanReport(errors, warnings)


def _min_turn_radius(p: np.ndarray, window_m: float = 3.0) -> tuple[float, int]:
    """Smallest turn radius of a polyline (N, 2): heading change over window_m of arc,
    resampled at 1 m so sample spacing does not read as curvature; and the sample index."""
    arc = geometry.arc_lengths(p)
    if arc[-1] < 2 * window_m:
        return np.inf, 0
    u = np.arange(0.0, arc[-1], 1.0)
    q = np.column_stack([np.interp(u, arc, p[:, 0]), np.interp(u, arc, p[:, 1])])
    d = np.diff(q, axis=0)
    th = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    w = int(window_m)
    turn = np.abs(th[w:] - th[:-w]) / w
    j = int(np.argmax(turn))
    radius = 1.0 / turn[j] if turn[j] > 0 else np.inf
    return float(radius), int(np.searchsorted(arc, u[j]))
