"""The control tick in numpy, written from the paper and docs/paper-reading.md §5-8 and
docs/avoidance.md: the oracle the compiled kernel (gcs.control._kernel, the only one the
product runs) is held to in tests/test_kernel_equivalence.py and tests/test_sim.py.

It is written for reading, one function per equation or layer, over every vehicle at once
((n, 2) arrays in the mission's NED frame, m and m/s). Its tuning constants are the
product's, read from their modules at call time (`A.EPS`, not a copy), so that the mutation
test can change one on this side only and see the comparison fail.
"""

from __future__ import annotations

import numpy as np

from gcs.control import avoid as A
from gcs.control import coordinate as C
from gcs.control import pathfollow as P
from gcs.control import step as S
from gcs.control import track as T
from gcs.control.step import CtrlState, Diag, Gains, Obstacles
from gcs.mission import geometry
from gcs.planning import formation as F
from gcs.planning.formation import PathTables


def norm(v: np.ndarray) -> np.ndarray:
    return np.linalg.norm(v, axis=-1)


def unit_or_zero(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(norm(v), A.EPS)[..., None]


def cap(v: np.ndarray, limit: float) -> np.ndarray:
    """Each row of v scaled down to a norm of at most limit."""
    return v * np.minimum(1.0, limit / np.maximum(norm(v), A.EPS))[..., None]


def cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b in (north, east); > 0 when b is clockwise from a seen from above."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def turned(v: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """v (..., 2) turned by deg about the down axis (positive clockwise from above)."""
    r = np.radians(deg)
    return np.stack([np.cos(r) * v[..., 0] - np.sin(r) * v[..., 1],
                     np.sin(r) * v[..., 0] + np.cos(r) * v[..., 1]], axis=-1)


def sf_frame(tangent: np.ndarray) -> np.ndarray:
    """(2, 2) rows: the SF frame's x (the tangent) and y (90 degrees right of it, NED) (§5)."""
    return np.array([tangent, [-tangent[1], tangent[0]]])


# --- §7: L1 path following (eq. 17-18) ---------------------------------------------------

def progress(points: np.ndarray, pos: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each vehicle's nearest sample of its own path (points (n, N, 2)), searched from
    BACK_SAMPLES behind its last progress idx (n,) to AHEAD_SAMPLES ahead (its place kept
    where a path comes back near itself); (idx (n,), distance to the path (n,) m)."""
    new, dist = np.empty_like(idx), np.empty(len(pos))
    last = points.shape[1] - 1
    for i in range(len(pos)):
        window = np.clip(np.arange(idx[i] - P.BACK_SAMPLES, idx[i] + P.AHEAD_SAMPLES), 0, last)
        d = norm(points[i, window] - pos[i])
        new[i], dist[i] = window[np.argmin(d)], d.min()
    return new, dist


def l1_point(points: np.ndarray, pos: np.ndarray, idx: np.ndarray, cross_m: np.ndarray, l1_m) -> np.ndarray:
    """Where the circle of radius L1 (l1_m: a float or one per vehicle) round each vehicle
    first leaves its path ahead (the last sample searched when it never does); the nearest
    path point when the vehicle is L1 or farther off its path (§7)."""
    ref = np.empty_like(pos)
    last = points.shape[1] - 1
    l1 = np.broadcast_to(np.asarray(l1_m, float), (len(pos),))
    for i in range(len(pos)):
        ahead = np.clip(np.arange(idx[i], idx[i] + P.AHEAD_SAMPLES), 0, last)
        out = norm(points[i, ahead] - pos[i]) >= l1[i]
        k = ahead[np.argmax(out)] if out.any() else ahead[-1]
        ref[i] = points[i, idx[i] if cross_m[i] >= l1[i] else k]
    return ref


def course_rate(course: np.ndarray, speed: np.ndarray, pos: np.ndarray, ref: np.ndarray, a_max: float) -> np.ndarray:
    """eq. 17 as a turn rate (eq. 2: a / V): a = 2 V^2 sin(eta) / L1 within a_max, eta from
    V_d's course to the L1 vector; at a_max towards the point past 90 degrees; V floored at
    TURN_SPEED_FLOOR_M_S so that the course cannot spin as a vehicle stops."""
    l1 = ref - pos
    eta = np.arctan2(np.sin(np.arctan2(l1[:, 1], l1[:, 0]) - course), np.cos(np.arctan2(l1[:, 1], l1[:, 0]) - course))
    v = np.maximum(speed, P.TURN_SPEED_FLOOR_M_S)
    a = np.clip(2.0 * v ** 2 * np.sin(eta) / np.maximum(norm(l1), P.L1_MIN_M), -a_max, a_max)
    return np.where(np.abs(eta) > np.pi / 2, np.sign(eta) * a_max, a) / v


def speed_along_path(tables: PathTables, idx: np.ndarray, g: Gains) -> tuple[np.ndarray, np.ndarray]:
    """(|V_d| (n,), path left (n,) m): v_des at the formation's speed scale, tapered to 0 over
    the last arrive_m, times ds_i/ds under the shared-rate rule (§5) within eq. 18's band."""
    left = tables.s_m[-1] - tables.s_m[idx]
    speed = g.v_des * g.speed_scale * np.clip(left / g.arrive_m, 0.0, 1.0)
    if g.speed_rule == "shared_rate":
        rate = tables.rate[np.arange(len(idx)), idx]
        speed *= np.clip(rate, (g.v_min + g.delta_v) / g.v_des, (g.v_max - g.delta_v) / g.v_des)
    return speed, left


def home_in(tables: PathTables, pos: np.ndarray, left: np.ndarray, v_d: np.ndarray,
            g: Gains) -> tuple[np.ndarray, np.ndarray]:
    """(V_d, taper): within arrive_m of its path's end a vehicle flies straight at the end at a
    speed in proportion to the distance (taper = distance / arrive_m, at most 1), not along
    the path (docs/paper-reading.md §7's arrival; not in the paper)."""
    to_end = tables.points_m[:, -1] - pos
    near_end = left < g.arrive_m
    taper = np.where(near_end, np.clip(norm(to_end) / g.arrive_m, 0.0, 1.0), 1.0)
    home = (g.v_des * g.speed_scale * taper)[:, None] * unit_or_zero(to_end)
    return np.where(near_end[:, None], home, v_d), taper


# --- §6: formation error (eq. 13-16) -----------------------------------------------------

def zeta_of(pos: np.ndarray, leader: int, tangent: np.ndarray, d0_sf_m: np.ndarray,
            adjacency: np.ndarray) -> np.ndarray:
    """eq. 15 in the leader's SF frame on offsets d0_sf_m (n, 2): zeta_i = E_i - sum_j a_ij
    E_j / deg_i with E = D - d_0, deg floored so that a vehicle with no neighbours has no
    consensus term."""
    e = (pos - pos[leader]) @ sf_frame(tangent).T - d0_sf_m[:, :2]
    deg = np.maximum(adjacency.sum(axis=1), F.DEGREE_FLOOR)
    return e - (adjacency @ e) / deg[:, None]


def zeta(pos: np.ndarray, leader: int, tangent: np.ndarray, slots_m: np.ndarray, adjacency: np.ndarray) -> np.ndarray:
    """eq. 15 with d_0i the shape the paths draw at the shared parameter (slots_m (n, 2),
    every path's point there; docs/paper-reading.md §6)."""
    return zeta_of(pos, leader, tangent, (slots_m - slots_m[leader]) @ sf_frame(tangent).T, adjacency)


# --- §7: coordination (eq. 19), with the pace, catch-up and joining ---------------------

def sigmoid(x: np.ndarray) -> np.ndarray:
    return 2.0 / (1.0 + np.exp(-x)) - 1.0                                   # eq. 19's f, in (-1, 1)


def coordinated(v_d: np.ndarray, e: np.ndarray, dv, gain_1_m: float = 1.0, pace: float = 1.0, leader: int = -1,
                cross_m: np.ndarray | None = None, catch_up=0.0, v_max: float = np.inf,
                own_m: np.ndarray | None = None) -> np.ndarray:
    """V_r along V_d (n, 2) for along-track errors e (n,): pace |V_d| - dv f(e) (eq. 19), plus
    catch_up (|e| - CATCH_FREE_M) beyond that error; below pace 1 a follower behind keeps the
    (1 - pace) |V_d| it would lose and the leader's (row `leader`) speed-up is scaled by the
    pace; never below (1 - pace) min(CROSS_FLOOR cross, |V_d|) nor above v_max, never
    reversed (§7). A follower's catch-up and kept speed act on e only as far as its own
    along-track error against its slot own_m (n,) (> 0 ahead) agrees in sign, and no
    further than it. dv and catch_up: a float or one per vehicle."""
    speed = norm(v_d)
    fe = sigmoid(gain_1_m * e)
    dv, catch_up = np.broadcast_to(dv, speed.shape), np.broadcast_to(catch_up, speed.shape)
    agreed = e.copy() if own_m is None else np.sign(e) * np.minimum(np.abs(e), np.maximum(np.sign(e) * own_m, 0.0))
    if leader >= 0:
        agreed[leader] = e[leader]                                         # the leader has no slot of its own
    extra = catch_up * np.maximum(np.abs(agreed) - C.CATCH_FREE_M, 0.0)
    slack = max(1.0 - pace, 0.0)
    up = -dv * fe - slack * speed * sigmoid(gain_1_m * agreed) + extra      # behind its slot: faster
    if leader >= 0:
        up[leader] = (-dv[leader] * fe[leader] + extra[leader]) * min(pace, 1.0)
    change = np.where(fe > 0.0, -(dv * fe + extra), up)                    # ahead: slower
    lowest = 0.0 if cross_m is None else slack * np.minimum(C.CROSS_FLOOR_1_S * cross_m, speed)
    return np.clip(pace * speed + change, lowest, v_max)[:, None] * v_d / np.maximum(speed, A.EPS)[:, None]


def slot_velocity(tables: PathTables, k_leader: int, v_leader: np.ndarray, leader: int) -> np.ndarray:
    """(n, 2) every slot's velocity (§7's joining): over the SLOT_SPAN_M window of samples
    from the leader's, ending at the path's last, the leader's velocity's projection on its
    chord is the shared parameter's rate (chords per second, never negative), and each
    path's chord over the same samples times that rate is its slot's velocity."""
    spacing = tables.s_m[1] - tables.s_m[0]
    span = max(1, int(round(S.SLOT_SPAN_M / max(spacing, A.EPS))))
    hi = min(k_leader + span, tables.n_samples - 1)
    chords = tables.points_m[:, hi] - tables.points_m[:, max(hi - span, 0)]             # (n, 2)
    rate = max(float(v_leader @ chords[leader]), 0.0) / max(float(chords[leader] @ chords[leader]), A.EPS)
    return rate * chords


def improved_reference(v_d, zeta_sf, pos, taper, g: Gains, leader, cross_m, left, slots_m,
                       slot_tangents, slot_vel) -> np.ndarray:
    """eq. 19 on the along-track error, blended to joining for a follower off the slot it
    flies, in proportion to its distance d and wholly from JOIN_SPAN_M: there it flies
    V_slot + min(join_kp d, sqrt(2 JOIN_BRAKE_FRACTION a_max d)) towards the slot (§7). The slot flown is the
    planned one, moved by the leader's displacement off its path when g.carry is 1.
    slot_tangents (n, 2): each path's direction at its slot, along which a follower's own
    error against its planned slot is read; slot_vel (n, 2): slot_velocity's."""
    catch_up = g.catch_up_1_s * (left >= g.arrive_m)                        # off near the end
    to_slot = slots_m - pos
    own = -np.einsum("ij,ij->i", to_slot, slot_tangents)
    v_r = coordinated(v_d, zeta_sf[:, 0], g.delta_v * g.speed_scale * taper, g.coord_gain_1_m, g.pace, leader, cross_m,
                      catch_up, g.v_max, own)
    if g.join_kp <= 0.0:
        return v_r
    to_flown = to_slot + g.carry * (pos[leader] - slots_m[leader])
    d = norm(to_flown)
    w = np.minimum(d / S.JOIN_SPAN_M, 1.0)
    w[leader] = 0.0
    closing = np.minimum(g.join_kp * d, np.sqrt(2.0 * S.JOIN_BRAKE_FRACTION * g.a_max * d))
    joining = slot_vel + (closing / np.maximum(d, A.EPS))[:, None] * to_flown
    return v_r + w[:, None] * (joining - v_r)


def held_heading(vel_leader: np.ndarray, held: float) -> float:
    """The leader's heading as the baseline reads it: its velocity's angle above
    TRADITIONAL_HEADING_MIN_M_S, else the last one held (docs/paper-reading.md §10)."""
    if np.hypot(*vel_leader) > S.TRADITIONAL_HEADING_MIN_M_S:
        return float(np.arctan2(vel_leader[1], vel_leader[0]))
    return held


def traditional_reference(v_d, pos, vel, offsets_sf_m, leader, heading, g: Gains) -> np.ndarray:
    """The baseline (docs/paper-reading.md §10): each follower chases the leader's position plus
    its offset turned to the held heading, V = v_leader + kp (slot - p); the leader flies
    pace V_d."""
    tangent = np.array([np.cos(heading), np.sin(heading)])
    slots = pos[leader] + offsets_sf_m[:, :2] @ sf_frame(tangent)
    v_r = vel[leader] + g.kp_traditional * (slots - pos)
    v_r[leader] = g.pace * v_d[leader]
    return v_r


# --- §8: avoidance (eq. 20-25) ----------------------------------------------------------

def field(delta: np.ndarray, r_min, r_max, b: float, c: float) -> np.ndarray:
    """eq. 21: the force (..., 2) of a source at offset delta = p_vehicle - p_source, of size
    (b / c)(1 - tanh^2 x) / tanh^2 x with x = (d - R_min) / c, zero from R_max out; at or
    inside R_min that of x = REPULSION_X_FLOOR."""
    d = norm(delta)
    x = np.maximum((d - r_min) / c, A.REPULSION_X_FLOOR)
    size = np.where(d < r_max, (b / c) * (1.0 - np.tanh(x) ** 2) / np.tanh(x) ** 2, 0.0)
    return size[..., None] * delta / np.maximum(d, A.EPS)[..., None]


def potential(delta: np.ndarray, r_min, r_max, b: float, c: float) -> np.ndarray:
    """eq. 20's J, of which field is the negative gradient."""
    d = norm(delta)
    return np.where((d > r_min) & (d < r_max), b / np.tanh(np.maximum(d - r_min, 1e-12) / c), 0.0)


def virtual_centres(points_m: np.ndarray, vert_m: np.ndarray, first: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """docs/zones.md: each core seen from each point (n, 2) as a circle, a centre (n, k, 2)
    and a radius shift (n, k) such that |p - centre| - shift is the signed distance to the
    core and the direction from the centre is the way out. A point core is its own centre
    (shift 0); a polygon's is its nearest boundary point while the point is at least
    VIRTUAL_MIN_M outside, and slides inwards with the shift otherwise."""
    p = np.asarray(points_m, float).reshape(-1, 2)
    q, sd = geometry.nearest(p, vert_m, first)
    away = np.where(sd[..., None] >= 0, 1.0, -1.0) * (p[:, None, :] - q)   # outside: from q; inside: towards it
    u = away / np.maximum(norm(p[:, None, :] - q), geometry.DIRECTION_FLOOR_M)[..., None]
    d_virtual = np.maximum(sd, geometry.VIRTUAL_MIN_M)
    centre, shift = p[:, None, :] - d_virtual[..., None] * u, d_virtual - sd
    point = np.diff(first) == 1
    centre[:, point] = vert_m[first[:-1][point]][None]
    shift[:, point] = 0.0
    return centre, shift


def static_views(obs: Obstacles, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each static obstacle as a circle seen from each vehicle: centres (n, k, 2) and radius
    shifts (n, k) (virtual_centres for polygons)."""
    k = len(obs.static_r_min_m)
    if len(obs.static_first) == 0:
        return np.broadcast_to(obs.static_centre_m, (len(pos), k, 2)), np.zeros((len(pos), k))
    return virtual_centres(pos, obs.static_centre_m, obs.static_first)


def rule_of_90_degrees(u: np.ndarray, v_r: np.ndarray, v_b: np.ndarray, to_target: np.ndarray,
                       rule: str = "front", turn: str = "behind") -> np.ndarray:
    """eq. 23-24 (§8) on a moving obstacle's repulsion u (n, 2). When: "printed", c1 c2 <= 0
    (c1 = V_r x U, c2 = U x V_b); "front", U has a component along V_b. Which way: "behind",
    the 90 degrees that leave no component along V_b; "printed", eq. 24's test on the angle
    from the obstacle-to-target direction to V_b, read as a direction cosine matrix."""
    c2 = cross2(u, v_b)
    acts = (cross2(v_r, u) * c2 <= 0.0) if rule == "printed" else (u @ v_b > 0.0)
    acts &= norm(u) > 0.0
    deg = np.where(c2 < 0.0, 90.0, -90.0) if turn == "behind" else np.where(cross2(to_target, v_b) > 0.0, -90.0, 90.0)
    return np.where(acts[:, None], turned(u, deg), u)


def avoidance(t_s: float, pos, v_r, ref, taper, obs: Obstacles, g: Gains, adjacency) -> np.ndarray:
    """F / f_m of eq. 25, within a_max: eq. 22 over graph neighbours, every static obstacle
    (faded with the arrival taper) and every moving one (at its closest approach within
    predict_s, then the 90-degree rule), each source capped at a_max f_m before the sum."""
    most = g.a_max * g.mass_factor
    pair = cap(field(pos[:, None] - pos[None], g.rep_r_min_m, g.rep_r_max_m, g.rep_b, g.rep_c_m), most)
    total = np.einsum("ij,ijk->ik", adjacency, pair)                                   # eq. 22
    centres, shift = static_views(obs, pos)
    if centres.shape[1]:
        each = field(pos[:, None] - centres, obs.static_r_min_m + shift, obs.static_r_max_m + shift,
                     g.obs_b, g.obs_c_m)
        total += taper[:, None] * cap(each, most).sum(axis=1)
    for j in range(len(obs.moving_r_min_m)):
        centre, v_b = obs.moving_start_m[j] + t_s * obs.moving_vel_m_s[j], obs.moving_vel_m_s[j]
        rel, w = pos - centre, v_r - v_b
        if g.predict_s > 0:                                   # section 3.2's path prediction
            t_cpa = np.clip(-np.sum(rel * w, axis=1) / np.maximum(np.sum(w * w, axis=1), A.EPS), 0.0, g.predict_s)
            rel = rel + t_cpa[:, None] * w
        u = field(rel, obs.moving_r_min_m[j], obs.moving_r_max_m[j], g.mov_b, g.mov_c_m)
        turned_u = rule_of_90_degrees(u, v_r, v_b, unit_or_zero(ref - centre), g.moving_rule, g.moving_turn)  # eq. 23
        total += cap(turned_u, most)
    return cap(total / g.mass_factor, g.a_max)


def evade(v: np.ndarray, pos: np.ndarray, centre: np.ndarray, v_b: np.ndarray, r_m: float, a_max: float,
          response_s: float) -> np.ndarray:
    """docs/avoidance.md §1: a predicted conflict with one moving obstacle moves the relative
    velocity w = v - v_b onto the collision cone's edge that passes behind it (to the right
    when neither does); inside the circle, w's approach is removed."""
    d, w = pos - centre, v - v_b
    ww = np.sum(w * w, axis=1)
    r = r_m + A.EVADE_LAG * response_s * np.sqrt(ww)
    t_cpa = np.maximum(-np.sum(d * w, axis=1) / np.maximum(ww, A.EPS), 0.0)
    closing = np.maximum(np.sqrt(ww), A.EVADE_MIN_CLOSING_M_S)
    horizon = response_s + 2.0 * closing / a_max + r / closing
    conflict = (norm(d + t_cpa[:, None] * w) < r) & (t_cpa <= horizon) & (ww > A.EVADE_STILL_M2_S2)
    dist = norm(d)
    axis = -d / np.maximum(dist, A.EPS)[:, None]
    half = np.degrees(np.arcsin(np.clip(r / np.maximum(dist, A.EPS), 0.0, 1.0)))
    b_hat = v_b / max(float(np.hypot(*v_b)), A.EPS)
    edges = [turned(axis, s * half) for s in (1.0, -1.0)]
    behind = []
    for e in edges:
        miss = d - np.sum(d * e, axis=1)[:, None] * e                  # the edge's passing offset
        behind.append(miss @ b_hat / np.maximum(norm(miss), A.EPS))
    right_first = cross2(w, edges[0]) > 0.0
    pick_first = np.where(np.abs(behind[0] - behind[1]) < A.EVADE_TIE, right_first, behind[0] <= behind[1])
    e = np.where(pick_first[:, None], edges[0], edges[1])
    on_edge = np.maximum(np.sum(w * e, axis=1), 0.0)[:, None] * e
    out = -axis
    no_approach = w - np.minimum(np.sum(w * out, axis=1), 0.0)[:, None] * out
    new_w = np.where((dist <= r)[:, None], no_approach, on_edge)
    return np.where(conflict[:, None], new_w + v_b, v)


def brake(v: np.ndarray, pos: np.ndarray, vel: np.ndarray, centres: np.ndarray, r_safe, a_brake: float, response_s,
          obs_vel: np.ndarray | None = None, recover_1_s: float = 0.0) -> np.ndarray:
    """docs/avoidance.md §2: against each source in turn (centres (k, 2), or (n, k, 2) one view
    per vehicle; safe radii r_safe (k,) or (n, k); velocities obs_vel (k, 2), default at rest),
    each vehicle's approach speed relative to it at most sqrt(2 a_brake gap), the gap from
    the nearer of now and one response time ahead (response_s: a float or (n,)) to r_safe +
    GUARD_MARGIN_M; inside the gap, an outward recover_1_s |gap|, at most RECOVER_MAX_M_S."""
    n, k = len(pos), centres.shape[-2]
    centres = np.broadcast_to(centres, (n, k, 2))
    r_safe = np.broadcast_to(r_safe, (n, k))
    obs_vel = np.zeros((k, 2)) if obs_vel is None else obs_vel
    lag = np.broadcast_to(response_s, (n,))
    for j in range(k):
        delta = pos - centres[:, j]
        ahead = delta + lag[:, None] * (vel - obs_vel[j])
        gap = np.minimum(norm(ahead), norm(delta)) - r_safe[:, j] - A.GUARD_MARGIN_M
        allowed = np.where(gap > 0.0, np.sqrt(2.0 * a_brake * np.maximum(gap, 0.0)),
                           np.maximum(recover_1_s * gap, -A.RECOVER_MAX_M_S))
        n_hat = unit_or_zero(delta)
        approach = -np.sum((v - obs_vel[j]) * n_hat, axis=1)
        v = v + np.maximum(approach - allowed, 0.0)[:, None] * n_hat
    return v


def guard(t_s: float, v: np.ndarray, pos: np.ndarray, vel: np.ndarray, obs: Obstacles, g: Gains,
          response_s: np.ndarray | None = None) -> np.ndarray:
    """docs/avoidance.md §2-3: the braking guard on every static obstacle, every moving one and
    (separation_m > 0) every other vehicle, each braking at its share of a_max."""
    if not g.guard:
        return v
    n = len(v)
    resp = np.full(n, g.response_s) if response_s is None else np.asarray(response_s, float)
    a_obs, a_sep = S.OBSTACLE_BRAKE_FRACTION * g.a_max, S.SEPARATION_BRAKE_FRACTION * g.a_max
    k = g.guard_recover_1_s
    centres, shift = static_views(obs, pos)
    v = brake(v, pos, vel, centres, obs.static_r_min_m + shift, a_obs, resp, recover_1_s=k)
    v = brake(v, pos, vel, obs.moving_start_m + t_s * obs.moving_vel_m_s, obs.moving_r_min_m, a_obs, resp,
              obs.moving_vel_m_s, recover_1_s=k)
    if g.separation_m > 0:                      # every pair, neighbours or not (itself: no direction)
        v = brake(v, pos, vel, pos, np.full(n, g.separation_m), a_sep, resp, vel, recover_1_s=k)
    return v


def rate_limit(v: np.ndarray, v_prev: np.ndarray, dv_max: float) -> np.ndarray:
    """v moved from v_prev by at most dv_max: |dV_out/dt| <= a_max (§8)."""
    return v_prev + cap(v - v_prev, dv_max)


def band(v: np.ndarray, v_min: float, v_max: float) -> np.ndarray:
    """eq. 25's v_min <= |V_out| <= v_max; a zero vector stays zero."""
    s = norm(v)
    scale = np.where(s > v_max, v_max / np.maximum(s, A.EPS), 1.0)
    return v * np.where((s < v_min) & (s > A.EPS), v_min / np.maximum(s, A.EPS), scale)[:, None]


# --- the tick -----------------------------------------------------------------------------

def step(t_s: float, pos: np.ndarray, vel: np.ndarray, st: CtrlState, tables: PathTables, obs: Obstacles, g: Gains,
         adjacency: np.ndarray, offsets_sf_m: np.ndarray, leader: int, dt_s: float,
         method: str = "improved") -> tuple[np.ndarray, CtrlState, Diag]:
    """gcs.control.step.control_step's result: (V_out (n, 2), next state, diagnostics)."""
    idx, cross_m = progress(tables.points_m, pos, st.idx)
    speed, left = speed_along_path(tables, idx, g)
    l1 = np.full(len(pos), g.l1_m * max(g.pace, P.L1_PACE_FLOOR))        # a follower's, shorter while waiting
    l1[leader] = g.l1_m
    ref = l1_point(tables.points_m, pos, idx, cross_m, l1)
    course = st.course_rad + course_rate(st.course_rad, speed, pos, ref, g.a_max) * dt_s       # eq. 17-18
    v_d, taper = home_in(tables, pos, left, speed[:, None] * np.column_stack([np.cos(course), np.sin(course)]), g)
    slots = tables.points_m[np.arange(len(pos)), idx[leader]]           # every path at the leader's parameter
    z = zeta(pos, leader, tables.tangents[leader, idx[leader]], slots, adjacency)           # eq. 15-16
    heading = np.full(len(pos), held_heading(vel[leader], float(st.lead_heading_rad[leader])))
    if method == "traditional":
        v_r = traditional_reference(v_d, pos, vel, offsets_sf_m, leader, heading[0], g)
    else:
        v_r = improved_reference(v_d, z, pos, taper, g, leader, cross_m, left, slots,
                                 tables.tangents[np.arange(len(pos)), idx[leader]],
                                 slot_velocity(tables, int(idx[leader]), vel[leader], leader))  # eq. 19
    acc = avoidance(t_s, pos, v_r, ref, taper, obs, g, adjacency)                          # eq. 20-24
    w = st.w_avoid_m_s + (acc - st.w_avoid_m_s / g.leak_tau_s) * dt_s                      # eq. 25, leaky
    v = v_r + w
    if g.evade:
        for j in range(len(obs.moving_r_min_m)):
            v = evade(v, pos, obs.moving_start_m[j] + t_s * obs.moving_vel_m_s[j], obs.moving_vel_m_s[j],
                      obs.moving_r_min_m[j], g.a_max, g.response_s)
    v = guard(t_s, band(v, g.v_min, g.v_max), pos, vel, obs, g)
    v = rate_limit(v, st.v_out_m_s, g.a_max * dt_s)
    return v, CtrlState(idx, course, w, v, heading), Diag(z, cross_m, ref)


def track(v_out: np.ndarray, vel: np.ndarray, integ: np.ndarray, sp_prev: np.ndarray, g: Gains, dt_s: float,
          fresh: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The setpoint and next integral of gcs.control.track's PI loop on the speed along V_out
    (its docstring is the spec): correction within track_max_m_s, none for a stale sample,
    the whole velocity tracked (P only) when V_out has no direction, then within v_max and
    slewed at track_slew_m_s2; the integral held while any limit binds."""
    fresh = np.ones(len(v_out), bool) if fresh is None else np.asarray(fresh, bool)
    speed = norm(v_out)
    moving = speed > T.MIN_SPEED_M_S
    u = np.where(moving[:, None], v_out / np.where(moving, speed, 1.0)[:, None], 0.0)
    err = np.where(moving, speed - np.sum(vel * u, axis=1), 0.0)
    raw = g.track_kp * err + integ
    corr = np.where(fresh, np.clip(raw, -g.track_max_m_s, g.track_max_m_s), 0.0)
    hold = (raw != np.clip(raw, -g.track_max_m_s, g.track_max_m_s)) | ~moving | ~fresh
    sp = v_out + corr[:, None] * u
    stop = ~moving & fresh
    sp = np.where(stop[:, None], v_out + cap(g.track_kp * (v_out - vel), g.track_max_m_s), sp)
    over = norm(sp) > g.v_max
    sp = np.where(over[:, None], cap(sp, g.v_max), sp)
    jump = sp - sp_prev
    slewed = norm(jump) > g.track_slew_m_s2 * dt_s
    sp = sp_prev + cap(jump, g.track_slew_m_s2 * dt_s)
    return sp, np.where(hold | over | slewed, integ, integ + g.track_ki_1_s * err * dt_s)
