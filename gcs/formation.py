"""Formation geometry (section 2.2, eq. 13-16, docs/paper-reading.md §5-6): Serret-Frenet frame, follower
paths on the leader's path parameter, and the formation error of every vehicle.

Frames: mission NED, (north, east). The SF frame's x axis is the leader path's tangent,
its y axis the normal to the right of travel, (-t_e, t_n): an offset y > 0 is to the
right. All vehicles' paths are tabulated on one grid of the leader's arc length s, so
sample k of every table is the same path parameter (docs/paper-reading.md §5: one shared parameter).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from gcs.planning.hermite import HermitePath

if TYPE_CHECKING:
    from gcs.mission import Mission, Obstacle
    from gcs.planning.grid import ObstacleArrays
    from gcs.planning.leader import LeaderPlan

TABLE_STEP_M = 0.5            # leader arc length between table samples
RATE_SPAN_M = 5.0             # window of PathTables.rate, leader arc length
_END_BLEND = 8                # samples over which obstacle smoothing fades out at a path's ends
_FOLD_MARGIN = 0.3            # an offset curve folds where 1 - kappa * y_off <= 0; smooth before it gets close
DEGREE_FLOOR = 1e-12          # a vehicle with no neighbours: its consensus term is zero, not 0 / 0


def normal_of(tangent: np.ndarray) -> np.ndarray:
    """SF y axis from the x axis (..., 2): the tangent turned 90 degrees to the right (NED)."""
    return np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)


def to_sf(vec_ne: np.ndarray, tangent: np.ndarray) -> np.ndarray:
    """NED (north, east) vectors (..., 2) into the SF frame of `tangent` (along, right)."""
    n = normal_of(tangent)
    return np.stack([np.sum(vec_ne * tangent, -1), np.sum(vec_ne * n, -1)], axis=-1)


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
    def rate(self) -> np.ndarray:
        """(n, N) ds_i / ds: each path's arc length per metre of the leader's, over a
        RATE_SPAN_M window ahead (so the sampling does not read as speed changes); the
        speed at which vehicle i keeps the shared parameter moving with the leader."""
        k = max(1, int(round(RATE_SPAN_M / max(self.s_m[1] - self.s_m[0], 1e-9))))
        seg = np.linalg.norm(np.diff(self.points_m, axis=1), axis=2)               # (n, N-1)
        arc = np.concatenate([np.zeros((len(seg), 1)), np.cumsum(seg, axis=1)], axis=1)
        i = np.arange(len(self.s_m))
        start, ahead = np.minimum(i, len(i) - 2), np.minimum(i + k, len(i) - 1)    # the last sample: the last step
        return (arc[:, ahead] - arc[:, start]) / (self.s_m[ahead] - self.s_m[start])


def follower_tables(leader: HermitePath, offsets_sf_m: np.ndarray, step_m: float = TABLE_STEP_M,
                    obstacles: ObstacleArrays | None = None, margin_m: float = 2.0,
                    rigid_margin_m: float | None = None) -> PathTables:
    """Omega_i = Omega + R(lambda(s)) d_0i on the leader's s grid, for offsets (n, 2) in the
    SF frame (the leader's row is zero), with folds on tight inside turns smoothed, and,
    given obstacles (gcs.planning.grid.ObstacleArrays), the samples that fall within a safe
    radius plus margin_m moved out of it (beyond the paper: it plans and repairs only the
    leader's path, so an offset path can run through an obstacle the leader skirts).
    rigid_margin_m: first move the whole formation, every path by the same amount across the
    route (rigid_shift), so that every path keeps this far outside every safe radius where a
    sidestep can do it; what it cannot clear (a gap narrower than the formation) is then
    moved path by path as above, a local reshaping."""
    d = np.asarray(offsets_sf_m, float)[:, :2]
    s = np.append(np.arange(0.0, leader.length_m, step_m), leader.length_m)
    u = leader.u_at(s)
    p0, t0, kappa = leader.position(u), leader.tangent(u), leader.curvature(u)
    # kappa > 0 turns right; the right-hand offset (y > 0) is then on the inside
    stretch = 1.0 - kappa[None, :] * d[:, 1:2]                  # (n, N): ds_i / ds, <= 0 where it folds
    pts = p0[None] + from_sf(d[:, None, :], t0[None])            # eq. 13
    if obstacles is not None and rigid_margin_m is not None and len(obstacles.safe_radius_m):
        pts = _rigid(pts, t0, s, obstacles, rigid_margin_m, margin_m, int(np.flatnonzero(~np.any(d != 0, axis=1))[0])
                     if not np.all(np.any(d != 0, axis=1)) else 0)
    tan = np.broadcast_to(t0, pts.shape).copy()
    folded = stretch < _FOLD_MARGIN
    for i in np.flatnonzero(folded.any(axis=1)):
        pts[i], tan[i] = _smooth_folds(pts[i], tan[i], folded[i], s)
    if obstacles is not None and len(obstacles.safe_radius_m):
        for i in np.flatnonzero(np.any(d != 0, axis=1)):
            pts[i], tan[i] = _clear_obstacles(pts[i], tan[i], obstacles, margin_m)
    curves = tuple(leader if not d[i].any() else _refit(pts[i], tan[i]) for i in range(len(d)))
    return PathTables(pts, tan, s, leader, curves, folded)


def min_turn_radius(p: np.ndarray, window_m: float = 3.0) -> tuple[float, int]:
    """Smallest turn radius of a polyline (N, 2): heading change over window_m of arc,
    resampled at 1 m so sample spacing does not read as curvature; and the sample index."""
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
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


RIGID_SLOPE = 0.35        # a formation's sidestep round static obstacles: its steepest slope across the route
RIGID_EXTRA_M = 1.0       # and the extra it aims at beyond the margin (its smoothing rounds the peak off)


def _rigid(pts: np.ndarray, t0: np.ndarray, s: np.ndarray, obstacles: ObstacleArrays, rigid_margin_m: float,
           margin_m: float, leader: int) -> np.ndarray:
    """pts (n, N, 2) sidestepped by rigid_shift, unless that would take the leader's path
    (row `leader`) inside a safe radius plus margin_m where it was not, or turn it tighter
    than it turned or RIGID_TURN_M: the planner's path stays as it was then."""
    y = rigid_shift(pts, t0, s, obstacles.center_m, obstacles.safe_radius_m + rigid_margin_m, leader=leader,
                    leader_radii_m=obstacles.safe_radius_m + margin_m)
    moved = pts + y[None, :, None] * normal_of(t0)[None]
    def worst(p: np.ndarray) -> float:
        return float((np.linalg.norm(p[:, None] - obstacles.center_m[None], axis=-1) - obstacles.safe_radius_m).min())
    before, after = worst(pts[leader]), worst(moved[leader])
    turn_before, turn_after = min_turn_radius(pts[leader])[0], min_turn_radius(moved[leader])[0]
    if after < min(before, margin_m) - 1e-6 or turn_after < min(turn_before, RIGID_TURN_M):
        return pts
    return moved


RIGID_TURN_M = 8.0        # a sidestepped leader's path turns no tighter than this (or than it did)


def rigid_shift(pts: np.ndarray, tangent: np.ndarray, s_m: np.ndarray, centres_m: np.ndarray,
                radii_m: np.ndarray, limit_m: float = 60.0, leader: int = 0,
                leader_radii_m: np.ndarray | None = None) -> np.ndarray:
    """The sidestep y (N,) m across the route (> 0 to the right) of the whole formation,
    every path pts (n, N, 2) alike, that keeps each sample outside every circle (centres_m
    (k, 2), radii_m (k,)): at each sample the smallest |y| (at most limit_m) outside every
    interval of y that would put a vehicle inside a circle, then a slope-limited envelope
    (RIGID_SLOPE) of the needs on each side, smoothed, zero at both ends of the path (the
    start and the slots at the goal stay where they are: 0 within 10 m of either). Where needs on both sides meet (a
    gap narrower than the formation) they partly cancel; follower_tables moves what is left
    path by path; the leader's path (row `leader`) is never moved into a circle of
    leader_radii_m (default radii_m): the sidestep is capped, slope-limited too, where it
    would. tangent (N, 2): the route's, s_m (N,) its arc length."""
    nrm = normal_of(tangent)                                               # (N, 2)
    a = pts[:, :, None, :] - centres_m[None, None]                         # (n, N, k, 2)
    b = np.einsum("inkc,nc->ink", a, nrm)
    disc = b * b - np.sum(a * a, axis=-1) + (radii_m + RIGID_EXTRA_M)[None, None] ** 2
    root = np.sqrt(np.maximum(disc, 0.0))
    lo, hi = (-b - root).reshape(len(pts), len(s_m), -1), (-b + root).reshape(len(pts), len(s_m), -1)
    hit = (disc > 0.0).reshape(len(pts), len(s_m), -1)
    lo = np.where(hit, lo, 0.0).transpose(1, 0, 2).reshape(len(s_m), -1)   # (N, n k) forbidden (lo, hi)
    hi = np.where(hit, hi, 0.0).transpose(1, 0, 2).reshape(len(s_m), -1)
    # at each sample where y = 0 puts a vehicle inside a circle: the interval ends, the
    # smallest not inside another interval (on a tie to 1 mm the right: a choice that flipped
    # on rounding moved paths 0.35 m), within limit_m; vectorised, since the re-plan that calls
    # it runs beside the control loop
    blocked = ((lo < 0.0) & (hi > 0.0)).any(axis=1)                      # (N,)
    cands = np.concatenate([lo, hi], axis=1)                             # (N, 2 n k)
    inside = ((lo[:, None, :] < cands[:, :, None] - 1e-9) & (hi[:, None, :] > cands[:, :, None] + 1e-9)).any(axis=2)
    score = np.where(inside | (np.abs(cands) > limit_m), np.inf, np.round(np.abs(cands), 3) - 1e-7 * cands)
    best = np.argmin(score, axis=1)
    pick = cands[np.arange(len(s_m)), best]
    need = np.where(blocked & np.isfinite(score[np.arange(len(s_m)), best]), pick, 0.0)
    if not need.any():
        return need
    ds = np.abs(s_m[:, None] - s_m[None])
    up = np.max(np.maximum(need, 0.0)[None] - RIGID_SLOPE * ds, axis=1).clip(0.0)
    down = np.min(np.minimum(need, 0.0)[None] + RIGID_SLOPE * ds, axis=1).clip(None, 0.0)
    ends = RIGID_SLOPE * np.maximum(np.minimum(s_m - s_m[0], s_m[-1] - s_m) - 10.0, 0.0)   # 0 within 10 m of an end
    r_l = radii_m if leader_radii_m is None else leader_radii_m
    disc_l = b[leader] ** 2 - np.sum(a[leader] ** 2, axis=-1) + (r_l + RIGID_EXTRA_M)[None] ** 2
    root_l = np.sqrt(np.maximum(disc_l, 0.0))
    lo_l, hi_l, hit_l = -b[leader] - root_l, -b[leader] + root_l, disc_l > 0.0          # the leader's (N, k)
    lead_lo = np.where(hit_l & (lo_l > 0.0), lo_l, np.inf).min(axis=1)                   # (N,) the way out each side
    lead_hi = np.where(hit_l & (hi_l < 0.0), hi_l, -np.inf).max(axis=1)
    cap_up = np.min(lead_lo[None] - RIGID_EXTRA_M + RIGID_SLOPE * ds, axis=1)
    cap_down = np.max(lead_hi[None] + RIGID_EXTRA_M - RIGID_SLOPE * ds, axis=1)
    y = np.clip(np.clip(up + down, -ends, ends), np.minimum(cap_down, 0.0), np.maximum(cap_up, 0.0))
    width = max(3, int(round(10.0 / max(s_m[1] - s_m[0], 1e-9))))        # a 20 m moving average on the kinks
    kernel = np.ones(2 * width + 1) / (2 * width + 1)
    return np.convolve(np.pad(y, width, mode="edge"), kernel, mode="same")[width:-width]


def plan_tables(mission: Mission, offsets_sf_m: np.ndarray) -> PathTables:
    """The leader's plan for the mission and every vehicle's path table (sim and flight)."""
    from gcs.planning import plan_leader_path

    return tables_of(plan_leader_path(mission), offsets_sf_m, rigid=mission.control.formation_level != "off")


RIGID_MARGIN_M = 9.0      # the formation's sidestep keeps every path this far outside every safe radius


def tables_of(plan: LeaderPlan, offsets_sf_m: np.ndarray, rigid: bool = True) -> PathTables:
    """Every vehicle's path table on a leader's plan, its paths kept off the plan's obstacles
    (rigid: by a sidestep of the whole formation first, follower_tables)."""
    return follower_tables(plan.fitted.path, offsets_sf_m, obstacles=plan.grid.obstacles,
                           rigid_margin_m=RIGID_MARGIN_M if rigid else None)


def replan_tables(mission: Mission, current: HermitePath, leader_pos_m: np.ndarray, obstacles: Iterable[Obstacle],
                  offsets_sf_m: np.ndarray) -> PathTables:
    """Re-plan from the leader's position around `obstacles` (spliced onto the current
    path, gcs.planning.replan) and rebuild every vehicle's path table."""
    from gcs.planning.replan import replan_from

    plan, path = replan_from(mission, current, leader_pos_m, obstacles)
    return follower_tables(path, offsets_sf_m, obstacles=plan.grid.obstacles,
                           rigid_margin_m=RIGID_MARGIN_M if mission.control.formation_level != "off" else None)


def _smooth_folds(pts: np.ndarray, tan: np.ndarray, bad: np.ndarray, s: np.ndarray):
    """Replace each run of folding samples (plus a margin) by a cubic Hermite bridge between
    its clean ends, spread evenly over the run's samples, so the path parameter is kept."""
    pts, tan = pts.copy(), tan.copy()
    n = len(pts)
    margin = max(2, int(round(2.0 / max(s[1] - s[0], 1e-9))))
    runs = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]])))
    for a, b in zip(runs[::2], runs[1::2]):
        a, b = max(0, a - margin), min(n - 1, b + margin)
        # past a fold the offset path comes back behind where it folded: widen the bridge
        # both ways until its chord runs within 60 degrees of both end tangents, so that
        # it cannot loop or hook back
        while (a > 0 or b < n - 1) and not _chord_fits(pts[b] - pts[a], tan[a], tan[b]):
            a, b = max(0, a - 1), min(n - 1, b + 1)
        if b - a < 2:
            continue
        bridge = HermitePath.through(pts[[a, b]], tan[[a, b]])
        uu = np.linspace(*bridge.u_range, b - a + 1)
        pts[a:b + 1] = bridge.position(uu)
        tan[a:b + 1] = bridge.tangent(uu)
    return pts, tan


def _chord_fits(chord: np.ndarray, tan_a: np.ndarray, tan_b: np.ndarray) -> bool:
    """Whether a cubic Hermite bridge along chord (2,) with these unit end tangents bends
    without a loop: the chord within 60 degrees of both tangents."""
    limit = 0.5 * np.linalg.norm(chord)
    return bool(limit > 0 and chord @ tan_a > limit and chord @ tan_b > limit)


def _clear_obstacles(pts: np.ndarray, tan: np.ndarray, obs, margin_m: float):
    """Move the samples inside (safe radius + margin) out to it, each run of them onto one
    side of the obstacle (_one_side), then smooth the dents so the path stays flyable, and
    push out again what the smoothing pulled back in; tangents follow the new polyline."""
    pts = pts.copy()
    # the path's two ends stay where they are (the end is the vehicle's slot at the goal: an
    # edge-padded average pulled UAV1's 2 m back from it, 14 m from P1): the smoothing is
    # blended in over the last _END_BLEND samples at each end
    k_end = np.minimum(np.arange(len(pts)), np.arange(len(pts))[::-1])
    blend = np.clip(k_end / _END_BLEND, 0.0, 1.0)[:, None]
    circles = list(zip(obs.center_m, obs.safe_radius_m + margin_m))
    for _ in range(3):                            # pushing out of one circle may enter another
        if not any(_one_side(pts, c, r) for c, r in circles):
            break
        k = np.ones(9) / 9.0                       # a 4 m moving average over the dents
        pad = np.pad(pts, ((4, 4), (0, 0)), mode="edge")
        smooth = np.stack([np.convolve(pad[:, j], k, mode="valid") for j in range(2)], axis=1)
        near = np.zeros(len(pts), bool)
        for c, r in circles:
            near |= np.linalg.norm(pts - c, axis=1) < r + 6.0
        pts[near] += (blend * (smooth - pts))[near]
    for c, r in circles:                          # what the last smoothing pulled in, out again
        _one_side(pts, c, r)
    d = np.gradient(pts, axis=0)
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    tan = np.where(norm > 1e-9, d / np.maximum(norm, 1e-12), tan)
    return pts, tan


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
    for a, b in zip(runs[::2], runs[1::2]):       # samples a .. b-1 inside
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
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.unique(np.concatenate([np.searchsorted(arc, np.arange(0.0, arc[-1], every_m)), [len(pts) - 1]]))
    keep = keep[np.concatenate([[True], np.diff(arc[keep]) > 1e-6])]
    return HermitePath.through(pts[keep], tan[keep])


def formation_error(pos_ne_m: np.ndarray, leader_pos_ne_m: np.ndarray, leader_tangent: np.ndarray,
                    offsets_sf_m: np.ndarray, adjacency: np.ndarray) -> np.ndarray:
    """zeta (n, 2) in the leader's SF frame (eq. 15-16, docs/paper-reading.md §6).

    D_i: vehicle i in the SF frame at the leader; zeta_i = D_i - (1/deg_i) sum_j a_ij
    (D_j - d_ij), d_ij = d_0j - d_0i; as one expression: E = D - d0, zeta = E - A E / deg.
    """
    D = to_sf(pos_ne_m - leader_pos_ne_m, leader_tangent)
    E = D - offsets_sf_m[:, :2]
    deg = np.maximum(adjacency.sum(axis=1, keepdims=True), DEGREE_FLOOR)
    return E - (adjacency @ E) / deg
