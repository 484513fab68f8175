"""Formation geometry (section 2.2, eq. 13-16, docs/paper-reading.md §5-6): Serret-Frenet frame, follower
paths on the leader's path parameter, and the formation error of every vehicle.

Frames: mission NED, (north, east). The SF frame's x axis is the leader path's tangent,
its y axis the normal to the right of travel, (-t_e, t_n): an offset y > 0 is to the
right. All vehicles' paths are tabulated on one grid of the leader's arc length s, so
sample k of every table is the same path parameter (docs/paper-reading.md §5: one shared parameter).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from scipy.ndimage import gaussian_filter1d

from gcs.mission import geometry
from gcs.planning.hermite import HermitePath
from gcs.planning.shift import lateral_shift

if TYPE_CHECKING:
    from gcs.mission import Mission, Obstacle, PlannerParams
    from gcs.planning.grid import ObstacleArrays
    from gcs.planning.leader import LeaderPlan

TABLE_STEP_M = 0.5            # leader arc length between table samples
RATE_SPAN_M = 5.0             # window of PathTables.rate, leader arc length
_END_BLEND = 8                # samples over which obstacle smoothing fades out at a path's ends
FOLD_REACH_OFFSETS = 4.0      # a fold's bridge widens at most this many offset lengths past its run
_FOLD_MARGIN = 0.3            # an offset curve folds where 1 - kappa * y_off <= 0; smooth before it gets close
PIN_AHEAD_M = 2.0             # a re-plan's paths keep the shift flown up to this far past the leader
DEGREE_FLOOR = 1e-12          # a vehicle with no neighbours: its consensus term is zero, not 0 / 0


def normal_of(tangent: np.ndarray) -> np.ndarray:
    """SF y axis from the x axis (..., 2): the tangent turned 90 degrees to the right (NED)."""
    return np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)


def from_sf(vec_sf: np.ndarray, tangent: np.ndarray) -> np.ndarray:
    """SF (along, right) vectors (..., 2) into NED: R(lambda) d (eq. 13, docs/paper-reading.md §5)."""
    return vec_sf[..., :1] * tangent + vec_sf[..., 1:2] * normal_of(tangent)


@dataclass(frozen=True)
class PathTables:
    """Every vehicle's path sampled on the leader's arc-length grid: sample k of vehicle i
    corresponds to the leader's point at s_k (eq. 13). Shapes (n, N, 2) and (N,)."""
    points_m: np.ndarray          # (n, N, 2)
    tangents: np.ndarray          # (n, N, 2) unit
    s_m: np.ndarray               # (N,) leader arc length of each sample
    leader: HermitePath
    curves: tuple                 # per vehicle: a HermitePath refitted through its path (the leader's own)
    folded: np.ndarray            # (n, N) bool: samples replaced by fold smoothing

    @property
    def n_samples(self) -> int:
        return len(self.s_m)

    @cached_property
    def arc_m(self) -> np.ndarray:
        """(n, N) each path's own arc length from its first sample to each sample, m."""
        return geometry.arc_lengths(self.points_m)

    @cached_property
    def rate(self) -> np.ndarray:
        """(n, N) ds_i / ds: each path's arc length per metre of the leader's, over a
        RATE_SPAN_M window ahead (so the sampling does not read as speed changes); the
        speed at which vehicle i keeps the shared parameter moving with the leader."""
        k = max(1, int(round(RATE_SPAN_M / max(self.s_m[1] - self.s_m[0], 1e-9))))
        arc = self.arc_m
        i = np.arange(len(self.s_m))
        start, ahead = np.minimum(i, len(i) - 2), np.minimum(i + k, len(i) - 1)    # the last sample: the last step
        return (arc[:, ahead] - arc[:, start]) / (self.s_m[ahead] - self.s_m[start])


def follower_tables(leader: HermitePath, offsets_sf_m: np.ndarray, step_m: float = TABLE_STEP_M,
                    obstacles: ObstacleArrays | None = None, margin_m: float = 2.0, shift: bool = True,
                    area_m: np.ndarray | None = None, frame_smoothing: float = 0.0,
                    pinned_shift: Callable[[np.ndarray], np.ndarray] | None = None,
                    prefer_shift: Callable[[np.ndarray], np.ndarray] | None = None) -> PathTables:
    """Omega_i = Omega + R(lambda(s)) d_0i on the leader's s grid, for offsets (n, 2) in the
    SF frame (the leader's row is zero), with folds on tight inside turns smoothed, and,
    given obstacles (gcs.planning.grid.ObstacleArrays), kept clear of them (beyond the paper:
    it plans and repairs only the leader's path, so an offset path can run through an
    obstacle the leader skirts): with `shift`, first every path translated by one amount
    across the route (gcs.planning.shift, the shape kept; inside the area [0, area_m] when
    given), then the samples still within a safe radius plus margin_m moved out of it.
    frame_smoothing > 0: the formation's frame is the route's heading smoothed over that many
    times the formation's half-width (smoothed_frame) instead of the route's own tangent.
    pinned_shift, prefer_shift: s (N,) -> (N,) m, gcs.planning.shift.lateral_shift's
    pinned_m and prefer_m (a re-plan's, replan_tables)."""
    d = np.asarray(offsets_sf_m, float)[:, :2]
    s = np.append(np.arange(0.0, leader.length_m, step_m), leader.length_m)
    u = leader.u_at(s)
    p0, t0, kappa = leader.position(u), leader.tangent(u), leader.curvature(u)
    sigma_m = frame_smoothing * float(np.max(np.abs(d[:, 1]), initial=0.0))
    if sigma_m > 0.0:                              # docs/paper-reading.md §5: the formation's frame
        t0 = smoothed_frame(leader.heading_rad(u), s, sigma_m)
    pts = p0[None] + from_sf(d[:, None, :], t0[None])            # eq. 13, R(lambda) of the frame
    if sigma_m > 0.0:
        # the offset paths are no longer parallel curves: ds_i / ds and their tangents from the samples
        dp = np.gradient(pts, s, axis=1)
        stretch = np.sum(dp * t0[None], axis=2)
        tan = dp / np.maximum(np.linalg.norm(dp, axis=2, keepdims=True), 1e-12)
        tan[np.all(d == 0, axis=1)] = t0
    else:
        # kappa > 0 turns right; the right-hand offset (y > 0) is then on the inside
        stretch = 1.0 - kappa[None, :] * d[:, 1:2]              # (n, N): ds_i / ds, <= 0 where it folds
        tan = np.broadcast_to(t0, pts.shape).copy()
    folded = stretch < _FOLD_MARGIN
    for i in np.flatnonzero(folded.any(axis=1)):
        reach_m = FOLD_REACH_OFFSETS * float(np.linalg.norm(d[i]))
        pts[i], tan[i] = _smooth_folds(pts[i], tan[i], folded[i], s, reach_m)
    if obstacles is not None and obstacles.any and shift:
        across = normal_of(t0)
        delta = lateral_shift(pts, across, s, obstacles, margin_m, area_m,  # docs/avoidance.md §5
                              None if pinned_shift is None else pinned_shift(s),
                              None if prefer_shift is None else prefer_shift(s))
        pts = pts + delta[None, :, None] * across[None]
    if obstacles is not None and obstacles.any:
        for i in np.flatnonzero(np.any(d != 0, axis=1)):
            pts[i], tan[i] = _clear_obstacles(pts[i], tan[i], obstacles, margin_m)
    curves = tuple(leader if not d[i].any() else _refit(pts[i], tan[i]) for i in range(len(d)))
    return PathTables(pts, tan, s, leader, curves, folded)


def plan_tables(mission: Mission, offsets_sf_m: np.ndarray) -> PathTables:
    """The leader's plan for the mission and every vehicle's path table (sim and flight)."""
    from gcs.planning import plan_leader_path

    return tables_of(plan_leader_path(mission), offsets_sf_m, mission.planner)


def tables_of(plan: LeaderPlan, offsets_sf_m: np.ndarray, planner: PlannerParams, path: HermitePath | None = None,
              pinned_shift: Callable[[np.ndarray], np.ndarray] | None = None,
              prefer_shift: Callable[[np.ndarray], np.ndarray] | None = None) -> PathTables:
    """Every vehicle's path table on a leader's plan (its fitted path, or `path`, a re-plan's
    splice), its paths kept off the plan's obstacles inside its area, with the mission's
    planner settings (formation_shift, frame_smoothing; follower_tables)."""
    area = np.array(plan.grid.shape, float) * plan.grid.cell_m
    return follower_tables(plan.fitted.path if path is None else path, offsets_sf_m, obstacles=plan.grid.obstacles,
                           shift=planner.formation_shift, area_m=area, frame_smoothing=planner.frame_smoothing,
                           pinned_shift=pinned_shift, prefer_shift=prefer_shift)


def replan_tables(mission: Mission, current: HermitePath, leader_pos_m: np.ndarray, obstacles: Iterable[Obstacle],
                  offsets_sf_m: np.ndarray, held: PathTables | None = None,
                  prefer_shift: Callable[[np.ndarray], np.ndarray] | None = None) -> PathTables:
    """Re-plan from the leader's position around `obstacles` (spliced onto the current
    path, gcs.planning.replan) and rebuild every vehicle's path table. held: the tables
    flown now (with the formation shifted as one, planner.formation_shift): the re-plan
    starts from the leader's place on their route, and the new paths keep the shift the
    formation flies up to the leader (before, a re-plan while the formation was shifted
    brought it back to the route at once: 10 m of error on real PX4, mid-sidestep);
    prefer_shift: metres ahead of the leader (N,) -> the shift to keep there (a sidestep
    under way, gcs.control.formation_level.FormationLevel.held_shift)."""
    from gcs.planning.replan import replan_from

    pin_fn: Callable[[np.ndarray], np.ndarray] | None = None
    pref_fn: Callable[[np.ndarray], np.ndarray] | None = None
    if held is None or not mission.planner.formation_shift:
        plan, path = replan_from(mission, current, leader_pos_m, obstacles)
    else:
        lead = mission.leader_index
        k = int(np.argmin(np.sum((held.points_m[lead] - np.asarray(leader_pos_m, float)[:2]) ** 2, axis=1)))
        route_s = held.leader.position(held.leader.u_at(held.s_m))
        flown = np.sum((held.points_m[lead] - route_s) * normal_of(held.tangents[lead]), axis=1)   # (N,) its shift
        on_route = route_s[k]
        plan, path = replan_from(mission, current, on_route, obstacles)
        s_lead = float(path.arc_length(path.nearest(on_route[None]))[0])
        s_held = float(held.s_m[k])

        def pinned(s: np.ndarray) -> np.ndarray:
            out = np.interp(s_held - s_lead + s, held.s_m, flown)
            return np.where(s <= s_lead + PIN_AHEAD_M, out, np.nan)

        pin_fn = pinned
        carried = prefer_shift
        if carried is not None:
            def prefer(s: np.ndarray) -> np.ndarray:
                return np.asarray(carried(s - s_lead), float)          # given as metres past the leader
            pref_fn = prefer
    return tables_of(plan, offsets_sf_m, mission.planner, path, pin_fn, pref_fn)


def smoothed_frame(heading_rad: np.ndarray, s_m: np.ndarray, sigma_m: float) -> np.ndarray:
    """The formation's frame on the leader's arc-length grid s_m (N,): the route's heading
    (N,) (NED course, rad) averaged by a Gaussian of sigma_m (m of arc length, the ends
    held): its unit x axes (N, 2). The slots then
    turn at most about 0.63 / sigma_m per metre in a right-angle corner, however sharp the
    route's, so the inside path need not fold and the outside one need not run."""
    step = max(float(s_m[1] - s_m[0]), 1e-9)
    h = gaussian_filter1d(np.unwrap(heading_rad), sigma_m / step, mode="nearest")
    return np.stack([np.cos(h), np.sin(h)], axis=1)


def _smooth_folds(pts: np.ndarray, tan: np.ndarray, bad: np.ndarray, s: np.ndarray, reach_m: float):
    """Replace each run of folding samples (plus a margin) by a cubic Hermite bridge between
    its clean ends, spread evenly over the run's samples, so the path parameter is kept.
    reach_m (leader arc length) bounds how far a bridge may widen past its run."""
    pts, tan = pts.copy(), tan.copy()
    n = len(pts)
    step = max(s[1] - s[0], 1e-9)
    margin = max(2, int(round(2.0 / step)))
    widest = int(round(reach_m / step))
    runs = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]])))
    for a, b in zip(runs[::2], runs[1::2], strict=True):
        a, b = max(0, a - margin), min(n - 1, b + margin)
        # past a fold the offset path comes back behind where it folded: widen the bridge
        # both ways until its chord runs within 60 degrees of both end tangents, so that
        # it cannot loop or hook back. A hairpin (a turn over 120 degrees) has no such
        # chord: take the widening, within reach, whose chord is closest to both tangents
        # (a U-turn's chord is square to them, and a cubic bridge along it does not loop)
        best, best_fit = (a, b), -np.inf
        for w in range(widest + 1):
            aa, bb = max(0, a - w), min(n - 1, b + w)
            fit = _chord_fit(pts[bb] - pts[aa], tan[aa], tan[bb])
            if fit > best_fit:
                best, best_fit = (aa, bb), fit
            if fit > 0.5 or (aa == 0 and bb == n - 1):
                break
        a, b = best
        if b - a < 2:
            continue
        bridge = HermitePath.through(pts[[a, b]], tan[[a, b]])
        uu = np.linspace(*bridge.u_range, b - a + 1)
        pts[a:b + 1] = bridge.position(uu)
        tan[a:b + 1] = bridge.tangent(uu)
    return pts, tan


def _chord_fit(chord: np.ndarray, tan_a: np.ndarray, tan_b: np.ndarray) -> float:
    """The smaller cosine between chord (2,) and the bridge's unit end tangents: over 0.5,
    the chord lies within 60 degrees of both and a cubic Hermite bridge along it bends
    without a loop; at or under 0, the bridge would run backwards."""
    norm = float(np.linalg.norm(chord))
    return -np.inf if norm == 0.0 else float(min(chord @ tan_a, chord @ tan_b)) / norm


def _clear_obstacles(pts: np.ndarray, tan: np.ndarray, obs: ObstacleArrays, margin_m: float):
    """Move the samples inside (safe radius + margin) out to it, each run of them onto one
    side of the obstacle (_one_side; a polygon's or the fence's by _one_side_zone), then
    smooth the dents so the path stays flyable, and push out again what the smoothing
    pulled back in; tangents follow the new polyline."""
    pts = pts.copy()
    # the path's two ends stay where they are (the end is the vehicle's slot at the goal: an
    # edge-padded average pulled UAV1's 2 m back from it, 14 m from P1): the smoothing is
    # blended in over the last _END_BLEND samples at each end
    k_end = np.minimum(np.arange(len(pts)), np.arange(len(pts))[::-1])
    blend = np.clip(k_end / _END_BLEND, 0.0, 1.0)[:, None]
    zones = _zones(obs, margin_m)
    for _ in range(3):                            # pushing out of one zone may enter another
        if not any(push(pts) for push, _ in zones):
            break
        k = np.ones(9) / 9.0                       # a 4 m moving average over the dents
        pad = np.pad(pts, ((4, 4), (0, 0)), mode="edge")
        smooth = np.stack([np.convolve(pad[:, j], k, mode="valid") for j in range(2)], axis=1)
        near = np.zeros(len(pts), bool)
        for _, clear in zones:
            near |= clear(pts) < 6.0
        pts[near] += (blend * (smooth - pts))[near]
    for push, _ in zones:                         # what the last smoothing pulled in, out again
        push(pts)
    d = np.gradient(pts, axis=0)
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    tan = np.where(norm > 1e-9, d / np.maximum(norm, 1e-12), tan)
    return pts, tan


def _zones(obs: ObstacleArrays, margin_m: float) -> list[tuple[Callable, Callable]]:
    """(push, clearance) per obstacle and for the fence: push(pts) moves, in place, the
    samples inside the zone out (whether any moved); clearance(pts) (N,) how far outside."""
    out: list[tuple[Callable, Callable]] = []
    for j in range(len(obs.safe_radius_m)):
        core = obs.vert_m[obs.first[j]:obs.first[j + 1]]
        r = float(obs.safe_radius_m[j] + margin_m)
        if len(core) == 1:
            c = core[0]
            out.append((lambda p, c=c, r=r: _one_side(p, c, r), lambda p, c=c, r=r: np.linalg.norm(p - c, axis=1) - r))
        else:
            # the polygon's convex hull: a follower's path moved out of a U-shaped building into
            # its courtyard would have to find its way out again (city_block's U1)
            vert, first = geometry.cores([geometry.convex_hull(core)])

            def clear(p, vert=vert, first=first, r=r):
                return geometry.signed_distance(p, vert, first)[:, 0] - r
            out.append((lambda p, f=clear: _one_side_zone(p, f), clear))
    if len(obs.fence_first) > 1:
        def inside(p):
            return obs.inside_fence(p) - margin_m
        out.append((lambda p: _one_side_zone(p, inside), inside))
    return out


_ZONE_STEP_M = 0.5        # how finely _one_side_zone looks for the way out
_ZONE_REACH_M = 400.0     # and how far


def _one_side_zone(pts: np.ndarray, clear) -> bool:
    """_one_side for any zone given by its clearance (N, 2) -> (N,) (negative inside):
    each run of samples inside moves across its chord to the zone's edge, all of the run
    to the side where it moves least in sum. Whether any sample moved."""
    inside = clear(pts) < -1e-6
    if not inside.any():
        return False
    runs = np.flatnonzero(np.diff(np.concatenate([[0], inside.astype(int), [0]])))
    steps = np.arange(0.0, _ZONE_REACH_M, _ZONE_STEP_M)
    for a, b in zip(runs[::2], runs[1::2], strict=True):
        lo, hi = max(a - 1, 0), min(b, len(pts) - 1)
        chord = pts[hi] - pts[lo]
        if np.linalg.norm(chord) < 1e-9:
            chord = pts[min(hi + 1, len(pts) - 1)] - pts[max(lo - 1, 0)]
        t = chord / max(np.linalg.norm(chord), 1e-9)
        best = None
        for nrm in (np.array([-t[1], t[0]]), np.array([t[1], -t[0]])):
            trial = pts[a:b, None, :] + steps[None, :, None] * nrm           # (m, S, 2)
            ok = clear(trial.reshape(-1, 2)).reshape(b - a, len(steps)) >= 0.0
            if not ok.any(axis=1).all():
                continue                          # no way out on this side within reach
            first = np.argmax(ok, axis=1)
            hi_t, lo_t = steps[first], steps[np.maximum(first - 1, 0)]
            for _ in range(20):                   # bisect each sample's exit to well under a millimetre
                mid = 0.5 * (lo_t + hi_t)
                good = clear(pts[a:b] + mid[:, None] * nrm) >= 0.0
                hi_t, lo_t = np.where(good, mid, hi_t), np.where(good, lo_t, mid)
            if best is None or hi_t.sum() < best[0].sum():
                best = (hi_t, nrm)
        if best is not None:
            pts[a:b] = pts[a:b] + best[0][:, None] * best[1]
    return True


def _one_side(pts: np.ndarray, c: np.ndarray, r: float) -> bool:
    """Move each run of samples of pts (N, 2) inside the circle (c, r) onto its edge, in
    place, all on one side of the run's chord, the side most of the run is on. Pushed
    straight out from the centre instead, a path through the middle had its samples sent
    to both sides, a jump of 2 r across the obstacle in a few samples that the vehicle
    could not fly. Whether any sample moved."""
    inside = np.linalg.norm(pts - c, axis=1) < r - 1e-6     # a sample put on the edge stays outside on rounding
    if not inside.any():
        return False
    runs = np.flatnonzero(np.diff(np.concatenate([[0], inside.astype(int), [0]])))
    for a, b in zip(runs[::2], runs[1::2], strict=True):       # samples a .. b-1 inside
        lo, hi = max(a - 1, 0), min(b, len(pts) - 1)
        chord = pts[hi] - pts[lo]
        if np.linalg.norm(chord) < 1e-9:
            chord = pts[min(hi + 1, len(pts) - 1)] - pts[max(lo - 1, 0)]
        t = chord / max(np.linalg.norm(chord), 1e-9)
        nrm = np.array([-t[1], t[0]])
        off = pts[a:b] - c
        along, across = off @ t, off @ nrm
        side = 1.0 if across.sum() >= 0.0 else -1.0
        # on the circle: the same place along the chord, the edge's distance across it
        pts[a:b] = c + along[:, None] * t + (side * np.sqrt(np.maximum(r * r - along * along, 0.0)))[:, None] * nrm
    return True


def _refit(pts: np.ndarray, tan: np.ndarray, every_m: float = 5.0) -> HermitePath:
    """The follower's path as a Hermite curve again (docs/paper-reading.md §5), knots about every_m apart."""
    arc = geometry.arc_lengths(pts)
    keep = np.unique(np.concatenate([np.searchsorted(arc, np.arange(0.0, arc[-1], every_m)), [len(pts) - 1]]))
    keep = keep[np.concatenate([[True], np.diff(arc[keep]) > 1e-6])]
    return HermitePath.through(pts[keep], tan[keep])
