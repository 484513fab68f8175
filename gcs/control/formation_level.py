"""Formation-level avoidance and timing (docs/avoidance.md, "The formation as one body"): the
formation evades moving obstacles as one rigid body, and waits for its slowest vehicle.

Not in the paper. The formation's reference is every vehicle's slot on its own path at the
one shared path parameter s (the leader's arc length, eq. 13). Over a horizon the slots are
predicted for candidate timing profiles of s (path-velocity decomposition: Kant and Zucker,
1986) against every moving obstacle's constant-velocity track (eq. 23's model), and the
smallest change that keeps every slot NEED_MARGIN_M outside every obstacle's safe radius plus
the controller's clearance is flown, and while it holds, the obstacle's potential field
(eq. 20) reaches only to just inside that radius, so that the per-vehicle layers below it
(field, conflict prediction, guards) act only on a vehicle that leaves its slot:

1. timing: the pace of s (Gains.pace): slower to pass behind, faster to pass ahead, stop
   and wait;
2. where no timing clears it (head-on on the route, overtaken from behind): a lateral shift
   of every vehicle's path by the same amount across the route, a rigid sidestep that keeps
   the formation's orientation (its formation error stays zero), off the static obstacles
   and inside the area.

And the leader waits for its formation: the pace is capped by the lag of the vehicle
furthest behind its slot. Pure functions over arrays: slots (candidates, time, n, 2).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.planning.formation import PathTables, from_sf, normal_of
from gcs.planning.grid import ObstacleArrays, clearance

if TYPE_CHECKING:
    from gcs.control.step import Gains, Obstacles
    from gcs.mission import Mission, Obstacle

HORIZON_S = 60.0          # how far ahead the formation's slots are predicted (head-on at 9 m/s: 540 m)
STEP_S = 1.0              # the prediction's time step (a grazing pass at 15 m/s is found to 0.9 m)
PACES = np.round(np.concatenate([np.arange(0.0, 1.0, 0.1), [1.0, 1.2, 1.4]]), 3)
# a pace held this long, then the preferred one for the rest of the horizon: every profile ends
# with 20 s of going on, so that a wait which only puts the conflict off past the horizon is seen
HOLDS_S = np.array([3.0, 6.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0])
BUFFER_M = 2.0            # a profile is chosen with this much margin to spare (the vehicles lag their slots)
RAMP_FRACTION = 0.4       # the pace changes at this fraction of a_max (the prediction and the command alike)
# slots kept this far outside every moving obstacle's safe radius plus the controller's clearance:
# the per-vehicle conflict prediction's radius grows by EVADE_LAG x response x closing (3.6 m at
# 9 m/s), so that a formation on its plan is not also evaded vehicle by vehicle
NEED_MARGIN_M = 5.0
REACH_INSIDE_M = 1.0      # while the plan clears every conflict, the APF's reach is this inside the needed radius
LAG_FREE_M = 5.0          # a vehicle this far behind its slot does not slow the formation (eq. 19 has it);
LAG_STOP_M = 15.0         # this far behind it stops it (linear between)
SHAPE_M = 3.0             # every vehicle this close to its slot: the formation is in shape, and may hurry
SWITCH_COST_S = 4.0       # a profile passing on the other side (slower / faster) than the last costs this much more
SHIFTS_M = np.arange(10.0, 80.1, 5.0)   # sidesteps tried, smallest first
SEARCH_BACKOFF_S = 1.0    # after a search for a sidestep found none, the next search waits this long
SHIFT_SLOPE = 1.0         # the sidestep's steepest slope across the route (its ramp is 1.5 |y| / slope long)
SHIFT_SLOPE_MAX = 1.4     # and at most this where the route leaves no room for the gentler one
SHIFT_PAD_M = 15.0        # the sidestep is held this far past the closest approach (or the last conflict)
STATIC_MARGIN_M = 3.0     # a sidestepped path stays this far outside every static safe radius plus clearance
AREA_MARGIN_M = 3.0       # and this far inside the area
END_KEEP_M = 15.0         # a sidestep is back on the route this far before the path's end (the goal's slots)


@dataclass(frozen=True)
class Decision:
    """One formation-level decision: the pace to fly (Gains.pace), whether the conflict is
    cleared (False: the per-vehicle layers are left to it), the smallest predicted margin
    over the horizon (m, outside the needed radii; inf with no moving obstacle), the
    pace the lag allows, each moving obstacle's APF reach to fly (m,) m, and a sidestep
    across the route per table sample (N,) m, or None (no new one)."""
    pace: float
    cleared: bool
    margin_m: float
    lag_pace: float
    reach_m: np.ndarray
    shift_m: np.ndarray | None = None


def lag_pace(pos_m: np.ndarray, tables: PathTables, idx: np.ndarray, offsets_sf_m: np.ndarray, leader: int,
             active: np.ndarray, heading_rad: float | None = None) -> tuple[float, bool]:
    """(the pace the formation can hold, in [0, 1]; whether it is in shape). The pace is 1
    while every active vehicle is within LAG_FREE_M behind its slot (relative to the
    leader, along its own path's tangent), 0 from LAG_STOP_M behind; in shape: every active
    vehicle within SHAPE_M of its slot (only then may the formation hurry past an
    obstacle). The slot is the vehicle's own path at the leader's progress (eq. 13's table
    sample, so that on a fold's bridge or round a static shape the formation waits for a
    follower to reach its path's slot, not the rigid offset it cannot fly; elsewhere the
    two are the same point). pos_m (n, 2), idx (n,), offsets_sf_m (n, 2), active (n,) bool;
    heading_rad: the slots' frame when it is not the route's (the traditional baseline's
    held leader heading: rigid slots about the leader)."""
    if heading_rad is None:
        k = idx[leader]
        slot_rel = tables.points_m[:, k] - tables.points_m[leader, k]
        along = tables.tangents[:, k]                                           # (n, 2)
    else:
        along = np.broadcast_to(np.array([np.cos(heading_rad), np.sin(heading_rad)]), pos_m.shape)
        slot_rel = from_sf(offsets_sf_m[:, :2], along[0])
    err = (pos_m - pos_m[leader]) - slot_rel                    # eq. 14's D_i - D_0 - d_0i, in NED
    behind = np.where(active, np.maximum(-np.einsum("ij,ij->i", err, along), 0.0), 0.0)
    pace = float(np.clip(1.0 - (behind.max() - LAG_FREE_M) / (LAG_STOP_M - LAG_FREE_M), 0.0, 1.0))
    return pace, bool(np.all(~active | (np.linalg.norm(err, axis=1) < SHAPE_M)))


def profiles(pace_now: float, pace_pref: float, v_des: float, a_ramp: float,
             paces: np.ndarray = PACES, holds_s: np.ndarray = HOLDS_S) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                                 np.ndarray]:
    """The candidate timing profiles: every pace of paces held from now for each of
    holds_s, then pace_pref, reached from pace_now at a_ramp (m/s2). Returns (pace (C,),
    hold (C,), distance along s (C, T) m from now at each prediction step, deviation (C,):
    the time integral of (pace - pace_pref)^2 weighted from 2 now to 1 at the horizon, s).
    (Profiles that begin their change later were tried: they did not speed the gathering up
    and tripled the cost.)"""
    p, h = (a.ravel() for a in np.meshgrid(paces, holds_s, indexing="ij"))
    tau = np.arange(0.0, HORIZON_S + 1e-9, STEP_S)
    held = tau[None] < h[:, None]
    target = np.where(held, p[:, None], pace_pref) * v_des                      # (C, T) m/s
    speed = np.empty_like(target)
    v = np.full(len(p), pace_now * v_des)
    for k in range(len(tau)):
        speed[:, k] = v
        v = v + np.clip(target[:, k] - v, -a_ramp * STEP_S, a_ramp * STEP_S)
    ds = np.concatenate([np.zeros((len(p), 1)), np.cumsum(0.5 * (speed[:, 1:] + speed[:, :-1]) * STEP_S, axis=1)],
                        axis=1)
    # squared: of two profiles that lose the same time, the gentler (a long, slight slowing
    # rather than a stop) keeps the formation under way, where its vehicles still converge;
    # weighted to the present: a change now costs more than the same change later
    weight = 2.0 - tau / HORIZON_S
    deviation = (weight[None] * (target / v_des - pace_pref) ** 2).sum(axis=1) * STEP_S
    return p, h, ds, deviation


def slots(points_m: np.ndarray, s_m: np.ndarray, s0_m: float, ds_m: np.ndarray) -> np.ndarray:
    """Every vehicle's slot (C, T, n, 2) at path parameter s0_m + ds_m (C, T), from the
    tables' points (n, N, 2) on the grid s_m (N,) (the nearest sample; held at the end)."""
    k = np.clip(np.searchsorted(s_m, s0_m + ds_m), 0, len(s_m) - 1)
    return np.moveaxis(points_m[:, k], 0, -2)


def margins(slot_m: np.ndarray, centres_m: np.ndarray, r_need_m: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(C, T): the smallest distance of an active slot to a moving obstacle, less that
    obstacle's needed radius (m; negative = a conflict). slot_m (C, T, n, 2), centres_m
    (T, m, 2) at each prediction step, r_need_m (m,)."""
    if centres_m.shape[1] == 0:
        return np.full(slot_m.shape[:2], np.inf)
    d = np.linalg.norm(slot_m[:, :, :, None, :] - centres_m[None, :, None, :, :], axis=-1) - r_need_m
    out: np.ndarray = np.where(active[None, None, :, None], d, np.inf).min(axis=(2, 3))
    return out


def choose(margin_ct: np.ndarray, deviation: np.ndarray, pace: np.ndarray, pace_pref: float,
           side: int = 0) -> tuple[int, bool]:
    """(the candidate to fly, whether it clears every conflict): the candidate clear by
    BUFFER_M of least deviation (on a tie the slower: pass behind; SWITCH_COST_S more for one
    on the other side of pace_pref than `side`, the last decision's: -1 slower, 1 faster, 0
    neither, so that the formation does not hesitate between passing behind and ahead), else
    the one least inside that over the horizon (the time integral of the shortfall), which
    clears the conflict if it stays outside the needed radii at all."""
    shortfall = np.maximum(BUFFER_M - margin_ct, 0.0).sum(axis=1)
    clear = shortfall == 0.0
    if clear.any():
        sides = np.sign(np.round(pace - pace_pref, 6))
        switch = (side != 0) & (sides != 0) & (sides != side)
        score = np.where(clear, deviation + 1e-3 * (pace > pace_pref) + SWITCH_COST_S * switch, np.inf)
        return int(np.argmin(score)), True
    c = int(np.argmin(shortfall + 1e-3 * deviation))
    return c, bool(margin_ct[c].min() >= 0.0)


def obstacle_track(t_s: float, start_m: np.ndarray, vel_m_s: np.ndarray) -> np.ndarray:
    """(T, m, 2) every moving obstacle's centre at each prediction step from t_s."""
    tau = np.arange(0.0, HORIZON_S + 1e-9, STEP_S)
    out: np.ndarray = start_m[None] + (t_s + tau)[:, None, None] * vel_m_s[None]
    return out


def timing(points_m: np.ndarray, s_m: np.ndarray, s0_m: float, track_m: np.ndarray, r_need_m: np.ndarray,
           active: np.ndarray, pace_now: float, pace_pref: float, v_des: float, a_ramp: float,
           paces: np.ndarray = PACES, hurry: bool = True, side: int = 0) -> tuple[float, bool, float]:
    """The timing resolution on paths points_m (n, N, 2): (pace to fly first, cleared,
    smallest margin of the profile chosen, m); paces: the paces tried; hurry: whether paces
    over 1 may be; side: the last decision's (choose)."""
    # the lag's pace is a cap: faster than the slowest vehicle can hold only when none lags
    paces = paces[paces <= (pace_pref + 1e-9 if pace_pref < 1.0 or not hurry else np.inf)]
    if len(paces) == 0:
        paces = np.array([pace_pref])
    # the preferred pace first: clear by the buffer, it is the choice (no deviation), and the
    # other candidates need not be predicted (most decisions: no conflict in sight)
    _, _, ds, _ = profiles(pace_now, pace_pref, v_des, a_ramp, np.array([pace_pref]), HOLDS_S[-1:])
    mar = margins(slots(points_m, s_m, s0_m, ds), track_m, r_need_m, active)
    if mar.min() >= BUFFER_M:
        return pace_pref, True, float(mar.min())
    p, _, ds, dev = profiles(pace_now, pace_pref, v_des, a_ramp, paces)
    mar = margins(slots(points_m, s_m, s0_m, ds), track_m, r_need_m, active)
    c, ok = choose(mar, dev, p, pace_pref, side)
    return float(p[c]), ok, float(mar[c].min())


def sidestep(s_m: np.ndarray, s_from_m: float, s_b_m: float, y_m: float, up_m: float | None = None,
             down_m: float | None = None) -> np.ndarray:
    """(N,) the sidestep across the route on the grid s_m: 0 before s_from_m, a smoothstep
    ramp over up_m (default ramp_m(y_m)) to y_m (m, > 0 to the right), held to s_b_m, and a
    ramp back over down_m (default the same)."""
    up_len = ramp_m(y_m) if up_m is None else up_m
    down_len = ramp_m(y_m) if down_m is None else down_m
    up = np.clip((s_m - s_from_m) / up_len, 0.0, 1.0)
    down = np.clip((s_b_m + down_len - s_m) / down_len, 0.0, 1.0)
    x = np.minimum(up, down)
    out: np.ndarray = y_m * x * x * (3.0 - 2.0 * x)
    return out


def ramp_m(y_m: float, slope: float | None = None) -> float:
    """The length along the route of a sidestep's ramp of y_m at a steepest slope of
    `slope` (default SHIFT_SLOPE): a smoothstep's steepest slope is 1.5 y / length."""
    return 1.5 * abs(y_m) / (SHIFT_SLOPE if slope is None else slope)


def shifted(points_m: np.ndarray, route_tangent: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Every vehicle's path (n, N, 2) moved y_m (N,) across the route (its tangent (N, 2))."""
    out: np.ndarray = points_m + y_m[None, :, None] * normal_of(route_tangent)[None]
    return out


def fits(points_m: np.ndarray, moved: np.ndarray, static: ObstacleArrays, area_m: np.ndarray,
         active: np.ndarray) -> bool:
    """Whether the moved samples (N,) bool of the paths (n, N, 2) stay STATIC_MARGIN_M
    outside every static zone `static` (static_of: safe radius plus the controller's
    clearance, and inside the fence) and AREA_MARGIN_M inside the area [0, area_m] (2,)."""
    pts = points_m[active][:, moved].reshape(-1, 2)
    if len(pts) == 0:
        return True
    if np.any(pts < AREA_MARGIN_M) or np.any(pts > area_m - AREA_MARGIN_M):
        return False
    if not static.any:
        return True
    return bool(clearance(pts, static).min() >= STATIC_MARGIN_M)


def conflict_span(points_m: np.ndarray, s_m: np.ndarray, s0_m: float, track_m: np.ndarray, r_need_m: np.ndarray,
                  active: np.ndarray, pace_pref: float, v_des: float, a_ramp: float,
                  pace_now: float) -> tuple[float, float] | None:
    """(closest, last) path parameter, m, of the leader at the closest predicted approach
    and at the last conflict, flying the preferred pace; None without a conflict."""
    _, _, ds, _ = profiles(pace_now, pace_pref, v_des, a_ramp, np.array([pace_pref]), HOLDS_S[-1:])
    mar = margins(slots(points_m, s_m, s0_m, ds), track_m, r_need_m, active)[0]
    bad = np.flatnonzero(mar < 0.0)
    if len(bad) == 0:
        return None
    return s0_m + float(ds[0, np.argmin(mar)]), s0_m + float(ds[0, bad[-1]])


UPDATE_S = 0.25           # a decision every this long (mission time)
MODES = ("sidestep", "timing", "off")   # control.formation_level: what the layer may change


class FormationLevel:
    """The layer's state between decisions: the pace flown, the sidestep under way.
    mode (MODES): "sidestep" (timing, then a sidestep where timing cannot clear it),
    "timing" (the pace only), "off" (pace 1: the paper's per-vehicle avoidance alone).
    moving: (start (m, 2), velocity (m, 2), safe radius plus clearance (m,), influence
    radius (m,)) of the moving obstacles; static: the static zones (static_of: safe radii
    plus clearance, and the fence)."""

    def __init__(self, mode: str, v_des: float, a_max: float, offsets_sf_m: np.ndarray, leader: int,
                 area_m: np.ndarray, moving: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                 static: ObstacleArrays):
        if mode not in MODES:
            raise ValueError(f"unknown formation level {mode!r} ({', '.join(MODES)})")
        self.mode, self.v_des, self.a_ramp = mode, v_des, RAMP_FRACTION * a_max
        self.offsets, self.leader, self.area = offsets_sf_m, leader, np.asarray(area_m, float)
        self.moving_start, self.moving_vel = moving[0], moving[1]
        self.r_need = moving[2] + NEED_MARGIN_M
        self.reach_full = moving[3]
        self.static = static
        self.pace = 1.0
        self.shift_until_m = -np.inf           # the sidestep under way ends at this path parameter
        self.search_after_s = -np.inf          # no search for a sidestep before this time
        self.side = 0                          # the last decision passed behind (-1), ahead (1) or neither
        self.last: Decision | None = None
        self.held: tuple[np.ndarray, np.ndarray] | None = None   # the sidestep under way: (s grid, shift) m

    def known(self, static: ObstacleArrays) -> None:
        """Static obstacles now known (a pop-up): sidesteps keep off them too."""
        self.static = static

    def replanned(self, s_moved_m: float | None = None) -> None:
        """New paths from the planner. s_moved_m: how far the leader's path parameter moved
        with them (new minus old at the leader), when they carry the sidestep under way on
        (gcs.planning.formation.replan_tables' prefer_shift = held_shift); None: it is gone
        with the old paths."""
        if s_moved_m is None or self.held is None:
            self.shift_until_m, self.held = -np.inf, None
            return
        self.shift_until_m += s_moved_m
        self.held = (self.held[0] + s_moved_m, self.held[1])

    def held_shift(self, s_leader_m: float) -> Callable[[np.ndarray], np.ndarray] | None:
        """The sidestep under way as the shift (m) at each distance ahead (m, an array) of the
        leader at path parameter s_leader_m, for a re-plan to carry on; None without one."""
        if self.held is None or s_leader_m > self.shift_until_m:
            return None
        s_grid, prof = self.held

        def ahead(d_m: np.ndarray) -> np.ndarray:
            out: np.ndarray = np.interp(s_leader_m + np.asarray(d_m, float), s_grid, prof, left=float(prof[0]),
                                        right=0.0)
            return out
        return ahead

    def update(self, t_s: float, pos_m: np.ndarray, tables: PathTables, idx: np.ndarray,
               active: np.ndarray, heading_rad: float | None = None) -> tuple[Decision, PathTables | None]:
        """The decision at t_s (s, the obstacles' clock) for the vehicles at pos_m (n, 2)
        on tables at progress idx (n,): (the decision, the sidestepped tables to fly from
        now or None). Sets self.pace, ramped at RAMP_FRACTION a_max towards the decision's.
        heading_rad: the slots' frame for the lag, when not the route's (lag_pace)."""
        if self.mode == "off":
            self.last = Decision(1.0, True, np.inf, 1.0, self.reach_full)
            self.pace = 1.0
            return self.last, None
        pref, in_shape = lag_pace(pos_m, tables, idx, self.offsets, self.leader, active, heading_rad)
        s0 = float(tables.s_m[idx[self.leader]])
        new_tables, shift = None, None
        if len(self.r_need):
            track = obstacle_track(t_s, self.moving_start, self.moving_vel)
            args = (track, self.r_need, active, self.pace, pref, self.v_des, self.a_ramp)
            target, ok, margin = timing(tables.points_m, tables.s_m, s0, *args, hurry=in_shape, side=self.side)
            if not ok and self.mode == "sidestep" and s0 > self.shift_until_m and t_s >= self.search_after_s:
                found = self._sidestep(tables, s0, track, active, pref, in_shape)
                if found is not None:
                    new_tables, shift, target, margin = found
                    ok = True
                else:
                    self.search_after_s = t_s + SEARCH_BACKOFF_S
        else:
            target, ok, margin = pref, True, np.inf
        step = self.a_ramp * UPDATE_S / self.v_des
        self.side = int(np.sign(round(target - pref, 6))) if len(self.r_need) else 0
        self.pace = float(np.clip(target, self.pace - step, self.pace + step))
        reach = np.minimum(self.reach_full, self.r_need - REACH_INSIDE_M) if ok else self.reach_full
        self.last = Decision(self.pace, ok, margin, pref, reach, shift)
        return self.last, new_tables

    def _sidestep(self, tables: PathTables, s0: float, track: np.ndarray, active: np.ndarray,
                  pref: float, hurry: bool) -> tuple[PathTables, np.ndarray, float, float] | None:
        """The smallest sidestep (SHIFTS_M, either side, the right first) of every path that
        timing can then clear, fits the area and keeps off the static obstacles: (its tables,
        the sidestep per sample (N,) m, the pace to fly, its margin), or None."""
        span = conflict_span(tables.points_m, tables.s_m, s0, track, self.r_need, active, pref, self.v_des,
                             self.a_ramp, self.pace)
        if span is None:
            return None
        route_t = tables.tangents[self.leader]
        length = float(tables.s_m[-1])
        for y in np.stack([SHIFTS_M, -SHIFTS_M], axis=1).ravel():
            shortest = ramp_m(float(y), SHIFT_SLOPE_MAX)
            for s_b in (span[0], span[0] + SHIFT_PAD_M, span[1] + SHIFT_PAD_M):   # back once abeam, or once clear
                up = min(ramp_m(float(y)), s_b - s0 - 2.0)
                down = min(ramp_m(float(y)), length - END_KEEP_M - s_b)
                if min(up, down) < shortest:
                    continue
                prof = sidestep(tables.s_m, s0 + 2.0, s_b, float(y), up, down)
                pts = shifted(tables.points_m, route_t, prof)
                if not fits(pts, prof != 0.0, self.static, self.area, active):
                    continue
                # flown at the preferred pace or faster (slower only delays the sidestep, which is in s)
                target, ok, margin = timing(pts, tables.s_m, s0, track, self.r_need, active, self.pace, pref,
                                            self.v_des, self.a_ramp, np.unique([pref, 1.0, 1.2, 1.4]), hurry)
                if ok:
                    self.shift_until_m = s_b + down
                    self.held = (tables.s_m.copy(), prof)
                    return (PathTables(pts, tables.tangents, tables.s_m, tables.leader, tables.curves, tables.folded),
                            prof, target, margin)
        return None


def describe(dec: Decision) -> str:
    """A decision's sidestep in words, for the event log."""
    if dec.shift_m is None:
        return "nothing"
    y = dec.shift_m[np.argmax(np.abs(dec.shift_m))]
    return f"{abs(y):.0f} m to the {'right' if y > 0 else 'left'} of its route"


def applied(dec: Decision, pace: float, gains: Gains, obs: Obstacles) -> tuple[Gains, Obstacles]:
    """A decision as the control step takes it (sim and flight alike): the pace flown into
    the gains, and while the conflict is left to the per-vehicle layers (not cleared) the
    slots carrying the leader's displacement off its path (Gains.carry); each moving
    obstacle's field reach into the obstacles."""
    return (replace(gains, pace=pace, carry=0.0 if dec.cleared else 1.0),
            obs._replace(moving_r_max_m=np.ascontiguousarray(dec.reach_m, float)))


def of_mission(mission: Mission, mode: str | None = None) -> FormationLevel:
    """The layer for a mission (its control.formation_level unless mode is given), knowing
    the obstacles known at the start."""
    c = mission.control
    mv = mission.moving_obstacles
    moving = (np.array([o.start_m for o in mv], float).reshape(-1, 2),
              np.array([o.velocity_ne_m_s for o in mv], float).reshape(-1, 2),
              np.array([o.safe_radius_m for o in mv], float) + c.clearance_m,
              np.array([o.influence_m for o in mv], float))
    return FormationLevel(c.formation_level if mode is None else mode, mission.limits.desired_speed_m_s,
                          mission.limits.a_max_m_s2, mission.offsets_sf_m, mission.leader_index,
                          np.array(mission.area.size_m, float), moving,
                          static_of(mission.obstacles, c.clearance_m, mission.fence_m))


def static_of(obstacles: Iterable[Obstacle], clearance_m: float, fence: Sequence[Any] = ()) -> ObstacleArrays:
    """Static obstacles (circles or polygons) with their safe radii grown by clearance_m,
    and the fence polygons (gcs.mission.Mission.fence_m), as fits measures them."""
    obs = ObstacleArrays.of(obstacles, fence)
    return replace(obs, safe_radius_m=obs.safe_radius_m + clearance_m)


ARRIVED_M = 2.0           # every active vehicle this close to its path's end (its slot at the goal),
ARRIVED_M_S = 0.5         # slower than this,
ARRIVED_HOLD_S = 1.0      # for this long: the formation has arrived
ARRIVED_PROGRESS_M = 10.0  # and the leader's progress along its path this near its end


def at_goal_slots(pos_m: np.ndarray, vel_m_s: np.ndarray, tables: PathTables, active: np.ndarray, leader: int,
                  offsets_sf_m: np.ndarray, heading_rad: float | None = None, leader_idx: int | None = None) -> bool:
    """Whether the formation is settled at the goal: the leader within ARRIVED_M of its
    path's end, every other active vehicle within ARRIVED_M of its slot, all slower than
    ARRIVED_M_S. A slot is the vehicle's path's end (the shared path's slot at the goal), or,
    given heading_rad (the traditional baseline's held leader heading), the leader's position
    plus the offset rotated by it (the slot that baseline flies to). pos_m, vel_m_s (n, 2).
    leader_idx: the leader's progress (table sample); given, it must be within
    ARRIVED_PROGRESS_M of the path's end too, so that a route that ends where it began (a
    return to launch) has not arrived at its start."""
    if leader_idx is not None and tables.s_m[leader_idx] < tables.s_m[-1] - ARRIVED_PROGRESS_M:
        return False
    slot = tables.points_m[:, -1]
    if heading_rad is not None:
        slot = pos_m[leader] + from_sf(offsets_sf_m[:, :2], np.array([np.cos(heading_rad), np.sin(heading_rad)]))
        slot[leader] = tables.points_m[leader, -1]
    d = np.linalg.norm(pos_m - slot, axis=1)
    v = np.linalg.norm(vel_m_s, axis=1)
    return bool(np.all(~active | ((d < ARRIVED_M) & (v < ARRIVED_M_S))))
