"""Artificial potential field avoidance (eq. 20-24, docs/paper-reading.md §8), vectorised.

Repulsion is the force -grad J of J = b / tanh((d - R_min) / c) on R_min < d < R_max
(eq. 20): magnitude (b / c)(1 - tanh^2) / tanh^2 (eq. 21), pointing from the source to
the vehicle; summed over neighbours with a_ij (eq. 22) and over every obstacle.
"""

from __future__ import annotations

import numpy as np

EPS = 1e-9                 # the floor under every norm the laws divide by
REPULSION_X_FLOOR = 1e-3   # (d - R_min) / c floored: at or inside R_min the force of a point just outside
GUARD_MARGIN_M = 0.5       # the braking guard stops this far outside the safe radius


def repulsion(delta: np.ndarray, r_min: float | np.ndarray, r_max: float | np.ndarray, b: float,
              c: float) -> np.ndarray:
    """Force on a vehicle from sources at offsets delta = p_vehicle - p_source (..., 2);
    r_min, r_max, b, c broadcast against delta[..., 0]. Zero outside (R_min, R_max); at or
    inside R_min the force is that of a point just outside it (the cap comes later)."""
    d = np.linalg.norm(delta, axis=-1)
    x = np.maximum((d - r_min) / c, REPULSION_X_FLOOR)
    th = np.tanh(x)
    mag = (b / c) * (1.0 - th * th) / (th * th)                      # eq. 21
    mag = np.where(d < r_max, mag, 0.0)
    return (mag / np.maximum(d, EPS))[..., None] * delta


def potential(delta: np.ndarray, r_min: float | np.ndarray, r_max: float | np.ndarray, b: float,
              c: float) -> np.ndarray:
    """J of eq. 20 (for tests: repulsion is its negative gradient)."""
    d = np.linalg.norm(delta, axis=-1)
    return np.where((d > r_min) & (d < r_max), b / np.tanh(np.maximum(d - r_min, 1e-12) / c), 0.0)


def vehicle_repulsion(pos: np.ndarray, adjacency: np.ndarray, r_min: float, r_max: float, b: float, c: float,
                      cap: float = np.inf) -> np.ndarray:
    """F_i = sum_j a_ij F_ij (eq. 22), pos (n, 2) -> (n, 2), by broadcasting; each pair's
    force capped at `cap`."""
    delta = pos[:, None, :] - pos[None, :, :]                        # (n, n, 2): p_i - p_j
    f = cap_norm(repulsion(delta, r_min, r_max, b, c), cap)
    return np.einsum("ij,ijk->ik", adjacency, f)


def obstacle_repulsion(pos: np.ndarray, centres: np.ndarray, r_min: np.ndarray, r_max: np.ndarray,
                       b: float, c: float, cap: float = np.inf) -> np.ndarray:
    """Sum of eq. 21 over obstacles (k, 2) for vehicles (n, 2) -> (n, 2), each obstacle's
    force first capped at `cap` (so one strong source cannot drown a near one). Centres
    may be (n, k, 2) and radii (n, k): each vehicle's own view (a polygon's, Obstacles.static_seen_from)."""
    if centres.shape[-2] == 0:
        return np.zeros_like(pos)
    delta = pos[:, None, :] - (centres if centres.ndim == 3 else centres[None])
    return cap_norm(repulsion(delta, np.atleast_2d(r_min), np.atleast_2d(r_max), b, c), cap).sum(axis=1)


def predicted_offset(delta: np.ndarray, v_rel: np.ndarray, horizon_s: float) -> np.ndarray:
    """Vehicle-minus-obstacle offsets (n, 2) at their closest approach within horizon_s,
    both moving at constant velocity (relative velocity v_rel (n, 2)): the path prediction
    that section 3.2 pairs with the potential field, so a fast encounter is felt earlier.
    horizon_s = 0 gives the present offset (eq. 20 as printed)."""
    if horizon_s <= 0:
        return delta
    vv = np.sum(v_rel * v_rel, axis=1)
    t_cpa = np.clip(-np.sum(delta * v_rel, axis=1) / np.maximum(vv, EPS), 0.0, horizon_s)
    return delta + t_cpa[:, None] * v_rel


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """2-D cross product a x b in (north, east): > 0 when b is clockwise from a seen from above."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def rotate(v: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """Rotate (..., 2) NED vectors by deg about the down axis (positive: clockwise from above)."""
    r = np.radians(deg)
    c, s = np.cos(r), np.sin(r)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def moving_obstacle_rule(u: np.ndarray, v_r: np.ndarray, v_b: np.ndarray, to_target: np.ndarray,
                         rule: str = "front", turn: str = "behind") -> np.ndarray:
    """The 90-degree rule (eq. 23-24, docs/paper-reading.md §8) on the repulsion u (n, 2) from a moving
    obstacle with velocity v_b (2,), for vehicles commanding v_r (n, 2); to_target (n, 2)
    is the unit vector from the obstacle centre to each vehicle's target.

    When it applies (`rule`):
    - "printed": eq. 23 as docs/paper-reading.md §8 reads it, c1 = v_r x u, c2 = u x v_b, c1 c2 <= 0.
    - "front" (default): u has a component along v_b, i.e. the vehicle is in front of the
      obstacle and plain repulsion would push it along the obstacle's track. Why: under
      "printed" a pure head-on encounter (v_b = -v_r) gives c1 c2 = (v_r x u)^2 >= 0, so
      the rule never acts in the most dangerous case.
    Which way u turns (`turn`):
    - "behind" (default): the 90 degrees that leave no component along v_b, so the vehicle
      slides round and passes behind the obstacle, docs/paper-reading.md §8's stated intent: turning u by
      +90 leaves the component u x v_b = c2 along v_b, so +90 when c2 < 0, else -90.
    - "printed": eq. 24, R(90) u when the angle from to_target to v_b is in (0, 180), read
      as a direction cosine matrix (as docs/paper-reading.md §5 reads eq. 13's), i.e. the vector turned -90.
      In some crossings this pushes the vehicle along the track (tests/test_control.py).
    """
    c2 = cross(u, v_b[None])
    if rule == "printed":
        apply = cross(v_r, u) * c2 <= 0.0
    elif rule == "front":
        apply = u @ v_b > 0.0
    else:
        raise ValueError(f"unknown moving-obstacle rule {rule!r} (front or printed)")
    apply &= np.linalg.norm(u, axis=1) > 0.0
    if turn == "behind":
        deg = np.where(c2 < 0.0, 90.0, -90.0)
    elif turn == "printed":
        deg = np.where(cross(to_target, v_b[None]) > 0.0, -90.0, 90.0)
    else:
        raise ValueError(f"unknown moving-obstacle turn {turn!r} (behind or printed)")
    return np.where(apply[:, None], rotate(u, deg), u)


RECOVER_MAX_M_S = 2.0   # the recovery's outward speed at most (braking_guard)


def braking_guard(v: np.ndarray, pos: np.ndarray, vel: np.ndarray, centres: np.ndarray, r_safe: np.ndarray,
                  a_brake: float, response_s: float | np.ndarray, margin_m: float | None = None,
                  obs_vel: np.ndarray | None = None, recover_1_s: float = 0.0) -> np.ndarray:
    """Commands v (n, 2) with each static obstacle's approach speed limited so the vehicle
    can still stop before its safe radius: from where it will be once the command takes
    hold (pos + vel * response_s, the velocity loop's lag), braking at a_brake, the
    approach speed is at most sqrt(2 a_brake gap), gap = distance - safe radius - margin_m
    (default GUARD_MARGIN_M).

    Not in the paper: eq. 21's field reaches a_max only within about 1.5 m of R_min (b = 1,
    c = 10), so a vehicle at v_max overshoots into the obstacle before it bites (UAV1 cut
    O1 to 3.7 m from its centre on missions/paper.json). Only the component towards the
    obstacle is removed, so the vehicle slides round it. pos, vel (n, 2); obstacles (k, 2),
    r_safe (k,); response_s a float or one per vehicle (n,); zero obstacles leave v
    unchanged. obs_vel (k, 2): moving obstacles'
    velocities; the guard then acts on the velocity relative to each (also not in the
    paper: eq. 21's field alone let a vehicle close on M1 at 9 m/s from 43 m on PX4)."""
    if centres.shape[-2] == 0:
        return v
    ov = np.zeros((centres.shape[-2], 2)) if obs_vel is None else obs_vel
    # (n, k, 2): obstacle to vehicle; centres (n, k, 2) and r_safe (n, k): each vehicle's own view
    delta = pos[:, None, :] - (centres if centres.ndim == 3 else centres[None])
    r_safe = np.atleast_2d(r_safe)
    n_hat = delta / np.maximum(np.linalg.norm(delta, axis=-1), EPS)[..., None]
    lag = np.reshape(response_s, (-1, 1, 1)) if np.ndim(response_s) else response_s   # (n,): one per vehicle
    ahead = np.linalg.norm(delta + lag * (vel[:, None, :] - ov[None]), axis=-1)
    margin = GUARD_MARGIN_M if margin_m is None else margin_m
    gap = np.minimum(ahead, np.linalg.norm(delta, axis=-1)) - r_safe - margin
    allowed = np.where(gap > 0.0, np.sqrt(2.0 * a_brake * np.maximum(gap, 0.0)),
                       np.maximum(recover_1_s * gap, -RECOVER_MAX_M_S))
    for k in range(centres.shape[-2]):               # in turn: each fix sees the previous ones
        approach = -np.sum((v - ov[k]) * n_hat[:, k], axis=1)
        v = v + np.maximum(approach - allowed[:, k], 0.0)[:, None] * n_hat[:, k]
    return v


EVADE_MIN_CLOSING_M_S = 1.0   # the horizon's closing speed at least (a slow approach is still seen)


def evasion_horizon_s(closing_m_s: np.ndarray, r_m: np.ndarray, a_max: float, response_s: float) -> np.ndarray:
    """How far ahead a conflict must be seen to be cleared (s): the velocity loop's lag,
    the time to turn the relative velocity round at half a_max (2 |w| / a_max), and the
    time the relative track spends inside the safe circle (r / |w|). Not in the paper."""
    w = np.maximum(closing_m_s, EVADE_MIN_CLOSING_M_S)
    return response_s + 2.0 * w / a_max + r_m / w


EVADE_LAG = 0.5      # the cone's radius grows by this x response_s x |w|: a lagging vehicle cuts inside its edge
EVADE_STILL_M2_S2 = 1e-6   # |w|^2 under this: no relative motion, no conflict


def predicted_conflict(v: np.ndarray, pos: np.ndarray, centre: np.ndarray, v_b: np.ndarray, r_m: float,
                       a_max: float, response_s: float) -> tuple[np.ndarray, np.ndarray]:
    """evade_moving's test, (conflict (N,) bool, r (N,) m): flying v (N, 2) from pos (N, 2),
    the relative track against an obstacle at centre ((2,) or (N, 2)) moving at v_b (2,)
    passes inside r = r_m + EVADE_LAG response_s |w| within evasion_horizon_s."""
    d = pos - centre
    w = v - v_b
    ww = np.sum(w * w, axis=1)
    r = r_m + EVADE_LAG * response_s * np.sqrt(ww)
    t_cpa = np.maximum(-np.sum(d * w, axis=1) / np.maximum(ww, EPS), 0.0)
    miss = np.linalg.norm(d + t_cpa[:, None] * w, axis=1)
    horizon = evasion_horizon_s(np.sqrt(ww), r, a_max, response_s)
    return (miss < r) & (t_cpa <= horizon) & (ww > EVADE_STILL_M2_S2), r


def evade_moving(v: np.ndarray, pos: np.ndarray, centre: np.ndarray, v_b: np.ndarray, r_m: float,
                 a_max: float, response_s: float) -> np.ndarray:
    """Commands v (n, 2) turned out of one moving obstacle's collision cone when a
    conflict is predicted (not in the paper; docs/avoidance.md).

    The obstacle's track is known (constant velocity v_b (2,), centre (2,) now): with the
    relative velocity w = v - v_b, the closest approach of the relative track comes at
    t_cpa = -d.w / |w|^2 (d = pos - centre). If it passes inside the radius r = r_m +
    EVADE_LAG response_s |w| within evasion_horizon_s, w is replaced by its projection on
    an edge of the cone of relative velocities that hit that circle (apex the vehicle,
    axis -d, half-angle asin(r / |d|)): the edge that passes behind the obstacle (its
    miss offset against v_b: the 90-degree rule's intent, so the vehicle is never chased
    along the obstacle's track), or, when neither is behind (head-on), the one to the
    right (the rules of the air). The paper's APF and 90-degree rule stay as the
    near-field law. Already inside r: the approach is removed."""
    conflict, r = predicted_conflict(v, pos, centre, v_b, r_m, a_max, response_s)
    if not conflict.any():
        return v
    d = pos - centre[None]
    w = v - v_b[None]
    dist = np.linalg.norm(d, axis=1)
    axis = -d / np.maximum(dist, EPS)[:, None]                      # towards the obstacle
    half = np.arcsin(np.clip(r / np.maximum(dist, EPS), 0.0, 1.0))
    b_hat = v_b / max(float(np.linalg.norm(v_b)), EPS)
    edges, scores, right = [], [], []
    for sign in (1.0, -1.0):                                         # the two edges of the cone
        e = rotate(axis, np.degrees(sign * half))
        off = d - np.sum(d * e, axis=1)[:, None] * e                 # where the edge passes the centre
        scores.append(off @ b_hat / np.maximum(np.linalg.norm(off, axis=1), EPS))
        right.append(cross(w, e) > 0.0)
        edges.append(np.maximum(np.sum(w * e, axis=1), 0.0)[:, None] * e)
    tie = np.abs(scores[0] - scores[1]) < EVADE_TIE
    first = np.where(tie, right[0], scores[0] <= scores[1])
    best = np.where(first[:, None], edges[0], edges[1])
    inside = dist <= r                                               # no cone: take the approach out
    out_n = -axis
    w_in = w - np.minimum(np.sum(w * out_n, axis=1), 0.0)[:, None] * out_n
    best = np.where(inside[:, None], w_in, best)
    return np.where(conflict[:, None], best + v_b[None], v)


EVADE_TIE = 0.2      # edges whose behind-scores differ by less than this are a head-on: turn right


def cap_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v * np.minimum(1.0, limit / np.maximum(n, EPS))
