"""The control laws, compiled (numba, cached on disk): the only implementation the product
runs (gcs fly through gcs.control.step and .track, gcs sim from gcs.sim._kernel).

Each function works on one vehicle (scalars) or loops over them, and cites the equation or
docs section it implements. The constants are imported from the modules that document
them (gcs.control.avoid, .pathfollow, .coordinate, .step, .track, gcs.mission.geometry,
gcs.planning.formation), never written here (the annotations are for readers and mypy;
numba types the functions itself). The kernels take typed records: the gains as a (1,)
record of step.GAINS_DTYPE (fields by name), the paths as step.KernelPaths, the
obstacles as step.Obstacles, the controller state and diagnostics as step.CtrlState and
step.Diag.

tests/oracle/control.py is the same tick in numpy, written from the paper and the docs for
reading; tests/test_kernel_equivalence.py holds the two together, and shows that it catches
a change to any constant, branch or gain on one side.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from gcs._jitcache import use_versioned_cache
from gcs.control.avoid import (
    EPS,
    EVADE_LAG,
    EVADE_MIN_CLOSING_M_S,
    EVADE_STILL_M2_S2,
    EVADE_TIE,
    GUARD_MARGIN_M,
    RECOVER_MAX_M_S,
    REPULSION_X_FLOOR,
)
from gcs.control.coordinate import CATCH_FREE_M, CROSS_FLOOR_1_S
from gcs.control.pathfollow import AHEAD_SAMPLES, BACK_SAMPLES, L1_MIN_M, L1_PACE_FLOOR, TURN_SPEED_FLOOR_M_S
from gcs.control.step import (
    JOIN_BRAKE_FRACTION,
    JOIN_SPAN_M,
    OBSTACLE_BRAKE_FRACTION,
    SEPARATION_BRAKE_FRACTION,
    SLOT_SPAN_M,
    TRADITIONAL_HEADING_MIN_M_S,
    CtrlState,
    Diag,
    KernelPaths,
    Obstacles,
)
from gcs.control.track import MIN_SPEED_M_S as TRACK_MIN_SPEED_M_S
from gcs.mission.geometry import DIRECTION_FLOOR_M, VIRTUAL_MIN_M
from gcs.planning.formation import DEGREE_FLOOR

use_versioned_cache("control")          # before the first @njit: a cache folder per version of the kernels' sources

# --- gcs.control.avoid ---------------------------------------------------------------


@njit(cache=True, inline="always")
def cap_norm(x: float, y: float, limit: float) -> tuple[float, float]:
    """(x, y) scaled down to a norm of at most limit."""
    n = math.sqrt(x * x + y * y)
    s = min(1.0, limit / max(n, EPS))
    return x * s, y * s


@njit(cache=True, inline="always")
def repulsion(dx: float, dy: float, r_min: float, r_max: float, b: float, c: float) -> tuple[float, float]:
    """eq. 21's force on a vehicle at offset (dx, dy) from a source (docs/paper-reading.md §8)."""
    d = math.sqrt(dx * dx + dy * dy)
    if d >= r_max:
        return 0.0, 0.0
    th = math.tanh(max((d - r_min) / c, REPULSION_X_FLOOR))
    mag = (b / c) * (1.0 - th * th) / (th * th) / max(d, EPS)
    return mag * dx, mag * dy


@njit(cache=True)
def vehicle_repulsion(i: int, pos: np.ndarray, adjacency: np.ndarray, g: Any, cap: float, near_start: np.ndarray,
                      near: np.ndarray) -> tuple[float, float]:
    """eq. 22 on vehicle i: its neighbours' forces, each capped (docs/paper-reading.md §8),
    over the vehicles near it (near[near_start[i]:near_start[i + 1]], ascending: every one
    within rep_r_max, beyond which the force is exactly 0, so the sum is the all-pairs one)."""
    fx, fy = 0.0, 0.0
    for jj in range(near_start[i], near_start[i + 1]):
        j = near[jj]
        if adjacency[i, j] != 0.0:
            ux, uy = repulsion(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], g.rep_r_min_m, g.rep_r_max_m, g.rep_b,
                               g.rep_c_m)
            ux, uy = cap_norm(ux, uy, cap)
            fx += adjacency[i, j] * ux
            fy += adjacency[i, j] * uy
    return fx, fy


GRID_FROM = 32          # from this many vehicles the pairwise terms look only at grid neighbours
GRID_CELLS_PER_VEHICLE = 16   # a swarm more spread than this many cells a vehicle is scanned pair by pair
# the grid's cell a hair over the reach (relative and absolute): the neighbour search's own
# detail, with no counterpart in the laws (the oracle scans every pair), so not imported
GRID_CELL_SLACK = 1e-9
WIDE_REACH = 2.0        # a vehicle whose reach is over this many times the median's scans every vehicle
SKIP_SLACK = 1e-9       # and the path searches' skips a hair short, likewise


@njit(cache=True)
def _grid_pairs(pos: np.ndarray, cid: np.ndarray, head: np.ndarray, members: np.ndarray, ncy: int, ncx: int,
                r2: np.ndarray, cell2: float, w: np.ndarray, out: np.ndarray) -> None:
    """Every pair (i, j) within sqrt(r2[j]) (n,), j in the 3 x 3 cells round i's and no
    wider than the cell (r2[j] <= cell2): i written at out[w[j]], and w[j] moved on. i
    ascending, appended to each neighbour's list: every list comes out ascending with no
    sort, since (a - b)^2 is (b - a)^2 exactly and a pair is seen alike from both ends."""
    for i in range(pos.shape[0]):
        a, b = cid[i] // ncy, cid[i] % ncy
        for ca in range(max(a - 1, 0), min(a + 2, ncx)):
            for cb in range(max(b - 1, 0), min(b + 2, ncy)):
                for q in range(head[ca * ncy + cb], head[ca * ncy + cb + 1]):
                    j = members[q]
                    if r2[j] <= cell2 and (pos[i, 0] - pos[j, 0]) ** 2 + (pos[i, 1] - pos[j, 1]) ** 2 <= r2[j]:
                        out[w[j]] = i
                        w[j] += 1


# one compiled pass over the grid: split per cell, it would cost a call per cell on the hot path
@njit(cache=True)
def near_lists(pos: np.ndarray, reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # noqa: C901
    """(start (n + 1,), near (m,)): for each vehicle i, near[start[i]:start[i + 1]] in
    ascending order holds every vehicle within reach[i] (n,) of it (to a hair over it), i
    included. They are found in the 3 x 3 cells of a uniform grid round its own, whose cell
    is the largest reach up to WIDE_REACH times the median; a vehicle of a wider reach
    scans every vehicle. Under GRID_FROM vehicles, for a reach that is not finite and
    positive, or for a swarm so spread that its grid would have more than
    GRID_CELLS_PER_VEHICLE cells a vehicle, every vehicle (all pairs)."""
    n = pos.shape[0]
    ok = n >= GRID_FROM and reach.min() > 0.0 and reach.max() < np.inf
    if ok:
        wide = WIDE_REACH * np.median(reach)
        cell = 0.0
        for i in range(n):
            if reach[i] <= wide:
                cell = max(cell, reach[i])
        cell = cell * (1.0 + GRID_CELL_SLACK) + GRID_CELL_SLACK   # two points within reach never two cells apart
        x0, y0 = pos[:, 0].min(), pos[:, 1].min()
        ncx = int((pos[:, 0].max() - x0) / cell) + 1
        ncy = int((pos[:, 1].max() - y0) / cell) + 1
        ok = ncx * ncy <= GRID_CELLS_PER_VEHICLE * n
    if not ok:
        start = np.arange(n + 1) * n
        near = np.empty(n * n, np.int64)
        for i in range(n):
            near[i * n:(i + 1) * n] = np.arange(n)
        return start, near
    r2 = (reach * (1.0 + GRID_CELL_SLACK) + GRID_CELL_SLACK) ** 2
    cid = np.empty(n, np.int64)                               # counting sort by cell
    head = np.zeros(ncx * ncy + 1, np.int64)
    for i in range(n):
        cid[i] = min(int((pos[i, 0] - x0) / cell), ncx - 1) * ncy + min(int((pos[i, 1] - y0) / cell), ncy - 1)
        head[cid[i] + 1] += 1
    for c in range(ncx * ncy):
        head[c + 1] += head[c]
    fill = head[:-1].copy()
    members = np.empty(n, np.int64)
    for i in range(n):
        members[fill[cid[i]]] = i
        fill[cid[i]] += 1
    # each list in a slot as long as its 3 x 3 cells' vehicles (a wide one's: every vehicle
    # within its reach), filled in one pass, then packed: a count pass before the fill made
    # LLVM slow the fill 3x
    slot = np.zeros(n + 1, np.int64)
    for i in range(n):
        k = 0
        if r2[i] > cell * cell:
            for j in range(n):
                k += (pos[i, 0] - pos[j, 0]) ** 2 + (pos[i, 1] - pos[j, 1]) ** 2 <= r2[i]
        else:
            a, b = cid[i] // ncy, cid[i] % ncy
            for ca in range(max(a - 1, 0), min(a + 2, ncx)):
                for cb in range(max(b - 1, 0), min(b + 2, ncy)):
                    k += head[ca * ncy + cb + 1] - head[ca * ncy + cb]
        slot[i + 1] = slot[i] + k
    buf = np.empty(slot[n], np.int64)
    w = slot[:-1].copy()
    _grid_pairs(pos, cid, head, members, ncy, ncx, r2, cell * cell, w, buf)
    for i in range(n):
        if r2[i] > cell * cell:
            for j in range(n):
                if (pos[i, 0] - pos[j, 0]) ** 2 + (pos[i, 1] - pos[j, 1]) ** 2 <= r2[i]:
                    buf[w[i]] = j
                    w[i] += 1
    start = np.zeros(n + 1, np.int64)
    for i in range(n):
        start[i + 1] = start[i] + w[i] - slot[i]
    near = np.empty(start[n], np.int64)
    for i in range(n):
        near[start[i]:start[i + 1]] = buf[slot[i]:w[i]]
    return start, near


@njit(cache=True)
def separation_reach(vel: np.ndarray, v: np.ndarray, g: Any,
                     response_max: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(reach (n,), bound (n,), u0x, u0y): beyond reach[i] the separation guard
    (braking_guard between two vehicles) is exactly the identity on vehicle i's command u
    while u is within bound[i] of the swarm's mean velocity u0, whatever the other's
    velocity (docs/avoidance.md §2): the closing speed |u - vel_j| is at most
    bound[i] + dj, dj the largest velocity's distance from u0, and the gap shrinks over
    the response time by at most 2 dj; so past the safe radius, that shrink and the
    stopping distance at bound[i] + dj, braking allows more than any closing speed. In a
    formation flying together dj and the bounds are small, and so are the reaches. The
    bound is the command's distance from u0 plus RECOVER_MAX_M_S."""
    n = vel.shape[0]
    u0x, u0y = vel[:, 0].sum() / n, vel[:, 1].sum() / n
    dj = 0.0
    for i in range(n):
        dj = max(dj, math.sqrt((vel[i, 0] - u0x) ** 2 + (vel[i, 1] - u0y) ** 2))
    a_sep = SEPARATION_BRAKE_FRACTION * g.a_max
    bound, reach = np.empty(n), np.empty(n)
    for i in range(n):
        bound[i] = math.sqrt((v[i, 0] - u0x) ** 2 + (v[i, 1] - u0y) ** 2) + RECOVER_MAX_M_S
        reach[i] = g.separation_m + GUARD_MARGIN_M + 2.0 * response_max * dj + (bound[i] + dj) ** 2 / (2.0 * a_sep)
    return reach, bound, u0x, u0y


@njit(cache=True)
def brake_over(i: int, vx: float, vy: float, pos: np.ndarray, vel: np.ndarray, g: Any, response: float,
               idx: np.ndarray, bound: float, u0x: float, u0y: float) -> tuple[float, float, bool]:
    """braking_guard of vehicle i's command against each vehicle in idx in turn (i skipped);
    False as the third value, and where it stopped, as soon as the command leaves `bound`
    of (u0x, u0y)."""
    a_sep = SEPARATION_BRAKE_FRACTION * g.a_max
    for j in idx:
        if j != i:
            vx, vy = braking_guard(vx, vy, pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], vel[j, 0], vel[j, 1],
                                   vel[i, 0], vel[i, 1], g.separation_m, a_sep, response, g.guard_recover_1_s)
            if (vx - u0x) ** 2 + (vy - u0y) ** 2 > bound * bound:
                return vx, vy, False
    return vx, vy, True


@njit(cache=True)
def separation_guard(i: int, vx: float, vy: float, pos: np.ndarray, vel: np.ndarray, g: Any, response: float,
                     near_start: np.ndarray, near: np.ndarray, bound: np.ndarray, u0x: float,
                     u0y: float) -> tuple[float, float]:
    """The separation part of the guard (docs/avoidance.md §3) for vehicle i, over the vehicles near it in
    ascending order (near_lists at its separation_reach): the all-pairs result, since
    those not visited are beyond its reach, where the guard is the identity while its
    command stays within its bound of u0 (separation_reach); should it not (each brake can add
    speed along its normal), every vehicle is visited, from the command as it was."""
    ux, uy, within = brake_over(i, vx, vy, pos, vel, g, response, near[near_start[i]:near_start[i + 1]], bound[i],
                                u0x, u0y)
    if within:
        return ux, uy
    ux, uy, _ = brake_over(i, vx, vy, pos, vel, g, response, np.arange(pos.shape[0]), np.inf, u0x, u0y)
    return ux, uy


@njit(cache=True)
def static_count(obs: Obstacles) -> int:
    """How many static obstacles: one per vertex when every core is a point."""
    out: int = obs.static_centre_m.shape[0] if obs.static_first.shape[0] == 0 else obs.static_first.shape[0] - 1
    return out


@njit(cache=True)
def static_seen(px: float, py: float, obs: Obstacles, k: int) -> tuple[float, float, float]:
    """Static obstacle k seen from (px, py) as a circle: its centre and the shift to add to
    its radii: a point core is its own centre; a polygon's centre is its nearest boundary
    point while the point is at least VIRTUAL_MIN_M outside, and slides inwards with the
    shift otherwise, so that the circle laws act at the boundary's distance (docs/zones.md)."""
    if obs.static_first.shape[0] == 0:
        return obs.static_centre_m[k, 0], obs.static_centre_m[k, 1], 0.0
    s, e = obs.static_first[k], obs.static_first[k + 1]
    v = obs.static_centre_m
    if e - s == 1:
        return v[s, 0], v[s, 1], 0.0
    best, qx, qy, crossings = np.inf, 0.0, 0.0, 0
    for j in range(s, e):
        nxt = j + 1 if j + 1 < e else s
        ax, ay, bx, by = v[j, 0], v[j, 1], v[nxt, 0], v[nxt, 1]
        abx, aby = bx - ax, by - ay
        ll = abx * abx + aby * aby
        t = min(max(((px - ax) * abx + (py - ay) * aby) / (ll if ll > 0 else 1.0), 0.0), 1.0)
        cx, cy = ax + t * abx, ay + t * aby
        d = math.sqrt((px - cx) ** 2 + (py - cy) ** 2)
        if d < best:
            best, qx, qy = d, cx, cy
        if (ay > py) != (by > py) and px < ax + (py - ay) * abx / aby:
            crossings += 1
    sd = -best if crossings % 2 == 1 else best
    ox, oy = px - qx, py - qy
    norm = max(math.sqrt(ox * ox + oy * oy), DIRECTION_FLOOR_M)
    sign = 1.0 if sd >= 0 else -1.0
    dv = max(sd, VIRTUAL_MIN_M)
    return px - dv * sign * ox / norm, py - dv * sign * oy / norm, dv - sd


@njit(cache=True)
def obstacle_repulsion(px: float, py: float, obs: Obstacles, g: Any, cap: float) -> tuple[float, float]:
    """The static obstacles' forces on a vehicle at (px, py), each capped (eq. 21-22)."""
    fx, fy = 0.0, 0.0
    for k in range(static_count(obs)):
        cx, cy, shift = static_seen(px, py, obs, k)
        ux, uy = repulsion(px - cx, py - cy, obs.static_r_min_m[k] + shift, obs.static_r_max_m[k] + shift, g.obs_b,
                           g.obs_c_m)
        ux, uy = cap_norm(ux, uy, cap)
        fx += ux
        fy += uy
    return fx, fy


@njit(cache=True, inline="always")
def predicted_offset(dx: float, dy: float, wx: float, wy: float, horizon_s: float) -> tuple[float, float]:
    """The offset (dx, dy) at closest approach within horizon_s, relative velocity (wx, wy)
    (section 3.2's path prediction)."""
    if horizon_s <= 0:
        return dx, dy
    tc = min(max(-(dx * wx + dy * wy) / max(wx * wx + wy * wy, EPS), 0.0), horizon_s)
    return dx + tc * wx, dy + tc * wy


@njit(cache=True)
def moving_obstacle_rule(ux: float, uy: float, vrx: float, vry: float, bx: float, by: float, tx: float, ty: float,
                         g: Any) -> tuple[float, float]:
    """eq. 23-24 on the repulsion (ux, uy) of an obstacle moving at (bx, by), for a vehicle
    commanding (vrx, vry) whose target lies along (tx, ty) from the obstacle (eq. 23-24, docs/paper-reading.md §8)."""
    c2 = ux * by - uy * bx
    apply = (vrx * uy - vry * ux) * c2 <= 0.0 if g.printed_rule else ux * bx + uy * by > 0.0
    if not (apply and math.sqrt(ux * ux + uy * uy) > 0.0):
        return ux, uy
    if g.turn_printed:
        r = math.radians(-90.0 if tx * by - ty * bx > 0.0 else 90.0)
    else:
        r = math.radians(90.0 if c2 < 0.0 else -90.0)
    cr, sr = math.cos(r), math.sin(r)
    return cr * ux - sr * uy, sr * ux + cr * uy


@njit(cache=True, inline="always")
def braking_guard(vx: float, vy: float, dx: float, dy: float, ox: float, oy: float, vlx: float, vly: float, r: float,
                  a_b: float, response: float, recover: float) -> tuple[float, float]:
    """The braking guard (docs/avoidance.md §2) for one vehicle commanding (vx, vy), flying (vlx, vly), at
    offset (dx, dy) from one source moving at (ox, oy) with safe radius r."""
    d = max(math.sqrt(dx * dx + dy * dy), EPS)
    nx, ny = dx / d, dy / d
    hx, hy = dx + response * (vlx - ox), dy + response * (vly - oy)
    gap = min(math.sqrt(hx * hx + hy * hy), d) - r - GUARD_MARGIN_M
    allowed = math.sqrt(2.0 * a_b * gap) if gap > 0.0 else max(recover * gap, -RECOVER_MAX_M_S)
    ex = max(-((vx - ox) * nx + (vy - oy) * ny) - allowed, 0.0)
    return vx + ex * nx, vy + ex * ny


@njit(cache=True, inline="always")
def conflict(vx: float, vy: float, dx: float, dy: float, bx: float, by: float, r_m: float, a_max: float,
             response: float) -> tuple[bool, float]:
    """(whether a conflict is predicted, the radius r it is judged on) for one vehicle
    commanding (vx, vy) at offset (dx, dy) from a moving obstacle with velocity (bx, by) and
    safe radius r_m: the relative track's closest approach passes inside r = r_m + EVADE_LAG
    response |w| within the horizon response + 2 |w| / a_max + r / |w| (docs/avoidance.md §1)."""
    wx, wy = vx - bx, vy - by
    ww = wx * wx + wy * wy
    if ww <= EVADE_STILL_M2_S2:
        return False, r_m
    wn = math.sqrt(ww)
    r = r_m + EVADE_LAG * response * wn
    t = max(-(dx * wx + dy * wy) / max(ww, EPS), 0.0)
    mx, my = dx + t * wx, dy + t * wy
    wc = max(wn, EVADE_MIN_CLOSING_M_S)
    return not (math.sqrt(mx * mx + my * my) >= r or t > response + 2.0 * wc / a_max + r / wc), r


@njit(cache=True)
def conflicts(vel: np.ndarray, pos: np.ndarray, centre: np.ndarray, bx: float, by: float, r_m: float, a_max: float,
              response: float) -> np.ndarray:
    """(N,) bool: conflict() for each of N vehicles flying vel (N, 2) from pos (N, 2)
    against an obstacle at centre (N, 2) moving at (bx, by); gcs.sim.metrics's encounters."""
    out = np.zeros(vel.shape[0], np.bool_)
    for i in range(vel.shape[0]):
        out[i] = conflict(vel[i, 0], vel[i, 1], pos[i, 0] - centre[i, 0], pos[i, 1] - centre[i, 1], bx, by, r_m, a_max,
                          response)[0]
    return out


@njit(cache=True)
def evade_moving(vx: float, vy: float, dx: float, dy: float, bx: float, by: float, r_m: float, a_max: float,
                 response: float) -> tuple[float, float]:
    """One vehicle commanding (vx, vy) at offset (dx, dy) from a moving obstacle with
    velocity (bx, by) and safe radius r_m: on a predicted conflict, its relative velocity
    put on the collision cone's edge that passes behind (docs/avoidance.md §1)."""
    hit, r = conflict(vx, vy, dx, dy, bx, by, r_m, a_max, response)
    if not hit:
        return vx, vy
    wx, wy = vx - bx, vy - by
    dist = max(math.sqrt(dx * dx + dy * dy), EPS)
    if dist <= r:                                             # inside: the approach taken out
        ox, oy = dx / dist, dy / dist
        a = min(wx * ox + wy * oy, 0.0)
        return wx - a * ox + bx, wy - a * oy + by
    ax, ay = -dx / dist, -dy / dist
    half = math.asin(min(r / dist, 1.0))
    bn = max(math.sqrt(bx * bx + by * by), EPS)
    ex0, ey0, px0, sc0, rt0 = 0.0, 0.0, 0.0, 0.0, False
    ex1, ey1, px1, sc1 = 0.0, 0.0, 0.0, 0.0
    for e in range(2):                                        # the two edges of the cone
        sign = 1.0 if e == 0 else -1.0
        c, s = math.cos(sign * half), math.sin(sign * half)
        ex, ey = c * ax - s * ay, s * ax + c * ay
        de = dx * ex + dy * ey
        ox, oy = dx - de * ex, dy - de * ey                   # where the edge passes the centre
        sc = (ox * bx + oy * by) / bn / max(math.sqrt(ox * ox + oy * oy), EPS)
        rt = wx * ey - wy * ex > 0.0
        p = max(wx * ex + wy * ey, 0.0)
        if e == 0:
            ex0, ey0, px0, sc0, rt0 = ex, ey, p, sc, rt
        else:
            ex1, ey1, px1, sc1 = ex, ey, p, sc              # the second edge's side is not needed
    first = rt0 if abs(sc0 - sc1) < EVADE_TIE else sc0 <= sc1
    if first:
        return px0 * ex0 + bx, px0 * ey0 + by
    return px1 * ex1 + bx, px1 * ey1 + by


# --- gcs.control.pathfollow -------------------------------------------------------------


@njit(cache=True, inline="always")
def skip_to(arc_m: np.ndarray, k: int, gap_m: float, sign: int) -> int:
    """The next sample to look at from sample k (sign 1: ahead, -1: back) on a path with
    cumulative arc length arc_m (N,), when every sample nearer to k along the path than
    gap_m is of no interest: a chord is no longer than its arc, so a sample that close is
    less than gap_m away from sample k's point (the window searches below skip them and
    give the full scan's answer, in a few samples where the path runs away)."""
    target = arc_m[k] + sign * (gap_m / (1.0 + SKIP_SLACK) - SKIP_SLACK)
    last = arc_m.shape[0] - 1
    # galloping from k, then halving: the skip is short, and a binary search over the
    # whole row would read far from k (the tables of a thousand vehicles miss the cache)
    near, far, step = k, k + sign, 1          # near: surely skipped (or k); far: to be tested
    while 0 <= far <= last and sign * (arc_m[far] - target) < 0.0:
        near, step = far, step * 2
        far = k + sign * step
    far = min(max(far, -1), last + 1)
    while abs(far - near) > 1:                # near skipped, far the first not (or out of the row)
        mid = (near + far) // 2
        if sign * (arc_m[mid] - target) < 0.0:
            near = mid
        else:
            far = mid
    return far


@njit(cache=True)
def nearest(points: np.ndarray, arc_m: np.ndarray, i: int, px: float, py: float, idx0: int) -> tuple[int, float]:
    """(sample, distance m) of vehicle i's path nearest (px, py), the first of the window
    from idx0 BACK_SAMPLES back to AHEAD_SAMPLES ahead (docs/paper-reading.md §7); arc_m
    (n, N) each path's cumulative arc length, for the skips (skip_to): a sample nearer along
    the path than the distance a point is beyond the best is surely no nearer."""
    n_s = points.shape[1]
    lo, hi = max(idx0 - BACK_SAMPLES, 0), min(idx0 + AHEAD_SAMPLES - 1, n_s - 1)
    k0 = min(max(idx0, lo), hi)
    bk = k0
    best2 = (points[i, k0, 0] - px) ** 2 + (points[i, k0, 1] - py) ** 2
    for sign in (1, -1):                                     # ahead from idx0, then back from it
        k = k0 + sign
        while lo <= k <= hi:
            d2 = (points[i, k, 0] - px) ** 2 + (points[i, k, 1] - py) ** 2
            if d2 < best2 or (sign < 0 and d2 == best2):     # a tie goes to the earlier sample
                best2, bk = d2, k
                k += sign
            else:
                k = skip_to(arc_m[i], k, math.sqrt(d2) - math.sqrt(best2), sign)
    return bk, math.sqrt(best2)


@njit(cache=True)
def l1_reference(points: np.ndarray, arc_m: np.ndarray, i: int, px: float, py: float, k0: int, cross: float,
                 l1_m: float) -> tuple[float, float]:
    """Vehicle i's L1 reference point (docs/paper-reading.md §7): its path's first sample
    from k0 on, within AHEAD_SAMPLES, at least l1_m from (px, py); arc_m as for nearest
    (a sample nearer along the path than l1_m less the distance is surely nearer than l1_m)."""
    n_s = points.shape[1]
    hi = min(k0 + AHEAD_SAMPLES - 1, n_s - 1)
    kref = hi
    k = k0
    while k <= hi:
        d = math.sqrt((points[i, k, 0] - px) ** 2 + (points[i, k, 1] - py) ** 2)
        if d >= l1_m:
            kref = k
            break
        k = skip_to(arc_m[i], k, l1_m - d, 1)
    if cross >= l1_m:
        kref = k0
    return points[i, kref, 0], points[i, kref, 1]


@njit(cache=True)
def l1_course_rate(course: float, speed: float, px: float, py: float, rx: float, ry: float, a_max: float) -> float:
    """d(course)/dt from the L1 law (eq. 17, docs/paper-reading.md §7)."""
    lx, ly = rx - px, ry - py
    l1_len = max(math.sqrt(lx * lx + ly * ly), L1_MIN_M)
    x = math.atan2(ly, lx) - course
    eta = math.atan2(math.sin(x), math.cos(x))
    v = max(speed, TURN_SPEED_FLOOR_M_S)
    a = min(max(2.0 * v * v * math.sin(eta) / l1_len, -a_max), a_max)     # eq. 17
    if abs(eta) > math.pi / 2:                                # past 90 degrees: turn at the limit
        a = a_max if eta > 0 else -a_max
    return a / v


# --- gcs.planning.formation and gcs.control.coordinate --------------------------------------------


@njit(cache=True)
def planned_offsets(points_m: np.ndarray, k: int, leader: int, tx: float, ty: float) -> np.ndarray:
    """(n, 2) every path's sample k relative to the leader's, in the SF frame of (tx, ty)
    (docs/paper-reading.md §6)."""
    n = points_m.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        dx, dy = points_m[i, k, 0] - points_m[leader, k, 0], points_m[i, k, 1] - points_m[leader, k, 1]
        out[i, 0], out[i, 1] = dx * tx + dy * ty, dx * -ty + dy * tx
    return out


@njit(cache=True)
def formation_error(pos: np.ndarray, leader: int, tx: float, ty: float, offsets: np.ndarray, adjacency: np.ndarray,
                    out_zeta: np.ndarray) -> None:
    """zeta (n, 2) into out_zeta, in the SF frame of the leader's tangent (tx, ty) (eq. 15-16,
    docs/paper-reading.md §6): zeta_i = E_i - sum_j a_ij E_j / deg_i, E = D - d_0."""
    n = pos.shape[0]
    e = np.empty((n, 2))
    for i in range(n):
        dx, dy = pos[i, 0] - pos[leader, 0], pos[i, 1] - pos[leader, 1]
        e[i, 0] = dx * tx + dy * ty - offsets[i, 0]
        e[i, 1] = dx * -ty + dy * tx - offsets[i, 1]
    for i in range(n):
        deg, sx, sy = 0.0, 0.0, 0.0
        for j in range(n):
            deg += adjacency[i, j]
            sx += adjacency[i, j] * e[j, 0]
            sy += adjacency[i, j] * e[j, 1]
        deg = max(deg, DEGREE_FLOOR)
        out_zeta[i, 0], out_zeta[i, 1] = e[i, 0] - sx / deg, e[i, 1] - sy / deg


@njit(cache=True, inline="always")
def coordinate(vdx: float, vdy: float, along_error_m: float, delta_v: float, g: Any, leader: bool,
               cross: float, catch_up: float, own_m: float) -> tuple[float, float]:
    """V_r along V_d: eq. 19 at the formation's pace with the catch-up term, the leader's
    speed-up scaled by the pace, a floor off the path (eq. 19, docs/paper-reading.md §7).
    A follower's terms beyond eq. 19 (the catch-up, and below pace 1 the speed it keeps)
    act on its consensus error only as far as its own along-track error own_m (m, > 0
    ahead of its slot) agrees: on a directed ring a follower at its slot whose neighbour
    lags read as far behind, and the formation's wait sent it on past its slot."""
    sp = math.sqrt(vdx * vdx + vdy * vdy)
    pace = g.pace
    f = 2.0 / (1.0 + math.exp(-g.coord_gain_1_m * along_error_m)) - 1.0   # eq. 19's f
    e_x = along_error_m
    if not leader:
        e_x = math.copysign(min(abs(along_error_m), max(math.copysign(1.0, along_error_m) * own_m, 0.0)),
                            along_error_m)
    f_x = 2.0 / (1.0 + math.exp(-g.coord_gain_1_m * e_x)) - 1.0
    extra = catch_up * max(abs(e_x) - CATCH_FREE_M, 0.0)
    if f > 0.0:
        change = -(delta_v * f + extra)
    elif leader:
        change = (delta_v * -f + extra) * min(pace, 1.0)
    else:
        change = delta_v * -f + max(1.0 - pace, 0.0) * sp * -f_x + extra
    floor = max(1.0 - pace, 0.0) * min(CROSS_FLOOR_1_S * cross, sp)
    k = min(max(pace * sp + change, floor), g.v_max) / max(sp, EPS)
    return k * vdx, k * vdy


# --- gcs.control.step ---------------------------------------------------------------------


@njit(cache=True)
def desired_speed(paths: KernelPaths, i: int, k: int, g: Any) -> tuple[float, float]:
    """(|V_d| m/s, path remaining m) of vehicle i at sample k (eq. 18, docs/paper-reading.md §5)."""
    n_s = paths.s_m.shape[0]
    remaining = paths.s_m[n_s - 1] - paths.s_m[k]
    speed = g.v_des * g.speed_scale * min(max(remaining / g.arrive_m, 0.0), 1.0)
    if g.shared_rate:
        lo, hi = (g.v_min + g.delta_v) / g.v_des, (g.v_max - g.delta_v) / g.v_des
        speed *= min(max(paths.rate[i, k], lo), hi)
    return speed, remaining


@njit(cache=True)
def arrival(paths: KernelPaths, i: int, px: float, py: float, remaining: float, vdx: float, vdy: float,
            g: Any) -> tuple[float, float, float]:
    """(V_d north, east, taper) of vehicle i (the arrival, docs/paper-reading.md §7)."""
    if remaining >= g.arrive_m:
        return vdx, vdy, 1.0
    n_s = paths.points_m.shape[1]
    ex, ey = paths.points_m[i, n_s - 1, 0] - px, paths.points_m[i, n_s - 1, 1] - py
    de = math.sqrt(ex * ex + ey * ey)
    taper = min(max(de / g.arrive_m, 0.0), 1.0)
    k = g.v_des * g.speed_scale * taper / max(de, EPS)
    return k * ex, k * ey, taper


@njit(cache=True)
def slot_window(paths: KernelPaths, leader: int, kl: int, vlx: float, vly: float) -> tuple[int, int, float]:
    """(k0, k1, rate): the table samples SLOT_SPAN_M of the leader's path apart round its
    sample kl, and the windows per second the leader's velocity (vlx, vly) m/s moves the
    shared parameter on, never backwards: every slot then moves at rate (points[i, k1] -
    points[i, k0]), the velocity of eq. 13's point at the leader's progress (the joining,
    docs/paper-reading.md §7)."""
    n_s = paths.points_m.shape[1]
    kw = max(1, int(round(SLOT_SPAN_M / max(paths.s_m[1] - paths.s_m[0], EPS))))
    k1 = min(kl + kw, n_s - 1)
    k0 = max(k1 - kw, 0)
    dx = paths.points_m[leader, k1, 0] - paths.points_m[leader, k0, 0]
    dy = paths.points_m[leader, k1, 1] - paths.points_m[leader, k0, 1]
    return k0, k1, max(vlx * dx + vly * dy, 0.0) / max(dx * dx + dy * dy, EPS)


@njit(cache=True, inline="always")
def join_speed(d_m: float, join_kp: float, a_max: float) -> float:
    """The speed (m/s) at which a follower d_m from its slot closes on it: join_kp d, but
    never faster than it can stop from at JOIN_BRAKE_FRACTION of a_max (the joining, §7)."""
    return min(join_kp * d_m, math.sqrt(2.0 * JOIN_BRAKE_FRACTION * a_max * d_m))


@njit(cache=True)
def reference_velocity(vd: np.ndarray, zeta: np.ndarray, pos: np.ndarray, vel: np.ndarray, offsets: np.ndarray,
                       leader: int, taper: np.ndarray, g: Any, traditional: bool, heading: np.ndarray,
                       cross: np.ndarray, remaining: np.ndarray, paths: KernelPaths, kl: int, out_vr: np.ndarray,
                       out_heading: np.ndarray) -> None:
    """V_r (n, 2) into out_vr, the held leader heading (n,) into out_heading: eq. 19's
    coordinator or the traditional baseline (eq. 19; the baseline, docs/paper-reading.md §10)."""
    n = pos.shape[0]
    vlx, vly = vel[leader, 0], vel[leader, 1]
    held = math.atan2(vly, vlx) if math.sqrt(vlx * vlx + vly * vly) > TRADITIONAL_HEADING_MIN_M_S else heading[leader]
    out_heading[:] = held
    if not traditional:
        k0, k1, rate = slot_window(paths, leader, kl, vlx, vly)
        # with a conflict left to the per-vehicle layers, the slots move with the leader's
        # displacement off its path: the formation keeps its shape round the leader's evasion
        cx = g.carry * (pos[leader, 0] - paths.points_m[leader, kl, 0])
        cy = g.carry * (pos[leader, 1] - paths.points_m[leader, kl, 1])
        for i in range(n):
            dv = g.delta_v * g.speed_scale * taper[i]
            cu = g.catch_up_1_s if remaining[i] >= g.arrive_m else 0.0
            ex, ey = paths.points_m[i, kl, 0] - pos[i, 0], paths.points_m[i, kl, 1] - pos[i, 1]
            own = -(ex * paths.tangents[i, kl, 0] + ey * paths.tangents[i, kl, 1])   # > 0: ahead of its slot
            vx, vy = coordinate(vd[i, 0], vd[i, 1], zeta[i, 0], dv, g, i == leader, cross[i], cu, own)
            ox, oy = ex + cx, ey + cy                                         # to the slot flown
            d = math.sqrt(ox * ox + oy * oy)
            w = min(d / JOIN_SPAN_M, 1.0)
            if i == leader or g.join_kp <= 0.0:
                w = 0.0
            u = join_speed(d, g.join_kp, g.a_max) / max(d, EPS)
            jx = rate * (paths.points_m[i, k1, 0] - paths.points_m[i, k0, 0]) + u * ox
            jy = rate * (paths.points_m[i, k1, 1] - paths.points_m[i, k0, 1]) + u * oy
            out_vr[i, 0], out_vr[i, 1] = (1.0 - w) * vx + w * jx, (1.0 - w) * vy + w * jy
        return
    lx, ly = math.cos(held), math.sin(held)
    for i in range(n):
        sx = pos[leader, 0] + offsets[i, 0] * lx + offsets[i, 1] * -ly       # formation.from_sf
        sy = pos[leader, 1] + offsets[i, 0] * ly + offsets[i, 1] * lx
        out_vr[i, 0] = vlx + g.kp_traditional * (sx - pos[i, 0])
        out_vr[i, 1] = vly + g.kp_traditional * (sy - pos[i, 1])
    out_vr[leader, 0], out_vr[leader, 1] = g.pace * vd[leader, 0], g.pace * vd[leader, 1]


@njit(cache=True)
def avoidance_acc(i: int, t: float, pos: np.ndarray, vr: np.ndarray, ref: np.ndarray, taper: float, obs: Obstacles,
                  g: Any, adjacency: np.ndarray, near_start: np.ndarray, near: np.ndarray) -> tuple[float, float]:
    """Vehicle i's avoidance acceleration (eq. 20-25)."""
    cap = g.a_max * g.mass_factor
    fx, fy = vehicle_repulsion(i, pos, adjacency, g, cap, near_start, near)   # eq. 22
    ox, oy = obstacle_repulsion(pos[i, 0], pos[i, 1], obs, g, cap)
    fx += taper * ox                                                       # faded on arrival
    fy += taper * oy
    for k in range(obs.moving_start_m.shape[0]):                          # eq. 23-24
        bx, by = obs.moving_vel_m_s[k, 0], obs.moving_vel_m_s[k, 1]
        cx, cy = obs.moving_start_m[k, 0] + t * bx, obs.moving_start_m[k, 1] + t * by
        dx, dy = predicted_offset(pos[i, 0] - cx, pos[i, 1] - cy, vr[i, 0] - bx, vr[i, 1] - by, g.predict_s)
        ux, uy = repulsion(dx, dy, obs.moving_r_min_m[k], obs.moving_r_max_m[k], g.mov_b, g.mov_c_m)
        ux, uy = moving_obstacle_rule(ux, uy, vr[i, 0], vr[i, 1], bx, by, ref[i, 0] - cx, ref[i, 1] - cy, g)
        ux, uy = cap_norm(ux, uy, cap)
        fx += ux
        fy += uy
    return cap_norm(fx / g.mass_factor, fy / g.mass_factor, g.a_max)


@njit(cache=True, inline="always")
def speed_band(vx: float, vy: float, v_min: float, v_max: float) -> tuple[float, float]:
    """(vx, vy) scaled into v_min <= |v| <= v_max (eq. 25)."""
    s = math.sqrt(vx * vx + vy * vy)
    scale = v_max / max(s, EPS) if s > v_max else 1.0
    if s < v_min and s > EPS:
        scale = v_min / max(s, EPS)
    return vx * scale, vy * scale


@njit(cache=True)
def guard_world(i: int, vx: float, vy: float, t: float, pos: np.ndarray, vel: np.ndarray, obs: Obstacles, g: Any,
                response: float) -> tuple[float, float]:
    """The guard's first part (docs/avoidance.md §2) for vehicle i commanding (vx, vy), whose velocity response
    time is response: every static obstacle, every moving one relative to its velocity
    (separation_guard does the other vehicles)."""
    a_obs = OBSTACLE_BRAKE_FRACTION * g.a_max
    for k in range(static_count(obs)):
        cx, cy, shift = static_seen(pos[i, 0], pos[i, 1], obs, k)
        vx, vy = braking_guard(vx, vy, pos[i, 0] - cx, pos[i, 1] - cy, 0.0, 0.0, vel[i, 0], vel[i, 1],
                               obs.static_r_min_m[k] + shift, a_obs, response, g.guard_recover_1_s)
    for k in range(obs.moving_start_m.shape[0]):
        bx, by = obs.moving_vel_m_s[k, 0], obs.moving_vel_m_s[k, 1]
        vx, vy = braking_guard(vx, vy, pos[i, 0] - (obs.moving_start_m[k, 0] + t * bx),
                               pos[i, 1] - (obs.moving_start_m[k, 1] + t * by), bx, by, vel[i, 0], vel[i, 1],
                               obs.moving_r_min_m[k], a_obs, response, g.guard_recover_1_s)
    return vx, vy


@njit(cache=True)
def track_kernel(v_out: np.ndarray, vel: np.ndarray, integ: np.ndarray, gains: np.ndarray, dt: float,
                 fresh: np.ndarray, sp: np.ndarray) -> None:
    """gcs.control.track's PI loop on the speed along V_out, in place: sp (n, 2) the last
    setpoint, then the new one; integ (n,) updated; fresh (n,) bool, whose velocity sample
    is fresh (a stale one gets no correction and holds its integral)."""
    g = gains[0]
    kp, ki, v_max, slew, c_max = g.track_kp, g.track_ki_1_s, g.v_max, g.track_slew_m_s2, g.track_max_m_s
    for i in range(v_out.shape[0]):
        speed = math.sqrt(v_out[i, 0] ** 2 + v_out[i, 1] ** 2)
        moving = speed > TRACK_MIN_SPEED_M_S
        ux, uy = (v_out[i, 0] / speed, v_out[i, 1] / speed) if moving else (0.0, 0.0)
        err = speed - (vel[i, 0] * ux + vel[i, 1] * uy) if moving else 0.0
        raw = kp * err + integ[i]
        corr = min(max(raw, -c_max), c_max)
        held = raw != corr or not moving
        if not fresh[i]:                                               # an old velocity winds the loop up
            corr, held = 0.0, True
        x, y = v_out[i, 0] + corr * ux, v_out[i, 1] + corr * uy
        # V_out too small to give a direction (a stop): the whole velocity is tracked, P only;
        # else PX4's integrator, wound up against drag, creeps the vehicle on for seconds
        if not moving and fresh[i]:
            ex, ey = cap_norm(kp * (v_out[i, 0] - vel[i, 0]), kp * (v_out[i, 1] - vel[i, 1]), c_max)
            x, y = v_out[i, 0] + ex, v_out[i, 1] + ey
        s = math.sqrt(x * x + y * y)
        over = s > v_max
        if over:
            x, y = x * (v_max / s), y * (v_max / s)
        sx, sy = x - sp[i, 0], y - sp[i, 1]
        step = math.sqrt(sx * sx + sy * sy)
        f = min(1.0, slew * dt / max(step, EPS))
        if not (held or over or step > slew * dt):                    # held while any limit binds
            integ[i] += ki * err * dt
        sp[i, 0] += sx * f
        sp[i, 1] += sy * f


@njit(cache=True)
def guard_kernel(t: float, pos: np.ndarray, vel: np.ndarray, v: np.ndarray, obs: Obstacles, gains: np.ndarray,
                 response: np.ndarray) -> None:
    """The braking guards (docs/avoidance.md §2-3) on v (n, 2) in place, response (n,) each vehicle's response time (the
    caller checks the guard switch)."""
    g = gains[0]
    for i in range(v.shape[0]):
        v[i, 0], v[i, 1] = guard_world(i, v[i, 0], v[i, 1], t, pos, vel, obs, g, response[i])
    if g.separation_m > 0.0:
        reach, bound, u0x, u0y = separation_reach(vel, v, g, response.max())
        start, near = near_lists(pos, reach)
        for i in range(v.shape[0]):
            v[i, 0], v[i, 1] = separation_guard(i, v[i, 0], v[i, 1], pos, vel, g, response[i], start, near, bound,
                                                u0x, u0y)


@njit(cache=True, inline="always")
def rate_limit(vx: float, vy: float, px: float, py: float, dv_max: float) -> tuple[float, float]:
    """(vx, vy) moved from the last command (px, py) by at most dv_max (|dV_out/dt| <= a_max)."""
    dx, dy = cap_norm(vx - px, vy - py, dv_max)
    return px + dx, py + dy


@njit(cache=True)
def control_kernel(t: float, pos: np.ndarray, vel: np.ndarray, state: CtrlState, paths: KernelPaths, obs: Obstacles,
                   gains: np.ndarray, traditional: bool, adjacency: np.ndarray, offsets: np.ndarray, leader: int,
                   dt: float, out: CtrlState, diag: Diag) -> None:
    """step.control_step for n vehicles: V_out (n, 2) and the next state into out
    (a CtrlState of arrays), the diagnostics into diag (a Diag)."""
    g = gains[0]
    n = pos.shape[0]
    taper, rem = np.empty(n), np.empty(n)
    vd, vr = np.empty((n, 2)), np.empty((n, 2))
    for i in range(n):
        px, py = pos[i, 0], pos[i, 1]
        k, cross = nearest(paths.points_m, paths.arc_m, i, px, py, state.idx[i])
        out.idx[i], diag.cross_track_m[i] = k, cross
        speed, remaining = desired_speed(paths, i, k, g)
        rem[i] = remaining
        # L1's cross-track time constant is l1 / v: a formation waiting at pace p would close
        # its followers' cross-track errors 1 / p times slower (ring_5: 11 s at pace 0.3); the
        # leader keeps l1_m (the baseline's slots turn with its heading)
        l1 = g.l1_m if i == leader else g.l1_m * max(g.pace, L1_PACE_FLOOR)
        rx, ry = l1_reference(paths.points_m, paths.arc_m, i, px, py, k, cross, l1)
        diag.ref_m[i, 0], diag.ref_m[i, 1] = rx, ry
        c = state.course_rad[i] + l1_course_rate(state.course_rad[i], speed, px, py, rx, ry, g.a_max) * dt  # eq. 18
        out.course_rad[i] = c
        vd[i, 0], vd[i, 1], taper[i] = arrival(paths, i, px, py, remaining, speed * math.cos(c), speed * math.sin(c), g)
    kl = out.idx[leader]
    tx, ty = paths.tangents[leader, kl, 0], paths.tangents[leader, kl, 1]
    formation_error(pos, leader, tx, ty, planned_offsets(paths.points_m, kl, leader, tx, ty), adjacency,
                    diag.zeta_sf_m)                                           # eq. 15-16
    reference_velocity(vd, diag.zeta_sf_m, pos, vel, offsets, leader, taper, g, traditional, state.lead_heading_rad,
                       diag.cross_track_m, rem, paths, kl, vr, out.lead_heading_rad)
    rep_start, rep_near = near_lists(pos, np.full(n, g.rep_r_max_m))                     # eq. 22's reach
    v = np.empty((n, 2))
    for i in range(n):
        ax, ay = avoidance_acc(i, t, pos, vr, diag.ref_m, taper[i], obs, g, adjacency, rep_start, rep_near)
        wx = state.w_avoid_m_s[i, 0] + (ax - state.w_avoid_m_s[i, 0] / g.leak_tau_s) * dt   # eq. 25's integral
        wy = state.w_avoid_m_s[i, 1] + (ay - state.w_avoid_m_s[i, 1] / g.leak_tau_s) * dt
        out.w_avoid_m_s[i, 0], out.w_avoid_m_s[i, 1] = wx, wy
        vx, vy = vr[i, 0] + wx, vr[i, 1] + wy                                 # eq. 25
        if g.evade:
            for k in range(obs.moving_start_m.shape[0]):
                bx, by = obs.moving_vel_m_s[k, 0], obs.moving_vel_m_s[k, 1]
                vx, vy = evade_moving(vx, vy, pos[i, 0] - (obs.moving_start_m[k, 0] + t * bx),
                                      pos[i, 1] - (obs.moving_start_m[k, 1] + t * by), bx, by, obs.moving_r_min_m[k],
                                      g.a_max, g.response_s)
        vx, vy = speed_band(vx, vy, g.v_min, g.v_max)
        if g.guard:
            vx, vy = guard_world(i, vx, vy, t, pos, vel, obs, g, g.response_s)
        v[i, 0], v[i, 1] = vx, vy
    if g.guard and g.separation_m > 0.0:                                      # the separation guard
        reach, bound, u0x, u0y = separation_reach(vel, v, g, g.response_s)
        sep_start, sep_near = near_lists(pos, reach)
        for i in range(n):
            v[i, 0], v[i, 1] = separation_guard(i, v[i, 0], v[i, 1], pos, vel, g, g.response_s, sep_start, sep_near,
                                                bound, u0x, u0y)
    for i in range(n):
        out.v_out_m_s[i, 0], out.v_out_m_s[i, 1] = rate_limit(v[i, 0], v[i, 1], state.v_out_m_s[i, 0],
                                                              state.v_out_m_s[i, 1], g.a_max * dt)

