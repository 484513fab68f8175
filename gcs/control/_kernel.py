"""The control step compiled (numba, cached on disk): the same laws as gcs.control.step's
numpy expression (eq. 17-25, docs/paper-reading.md §7-10), in loops over vehicles, so one tick for a
hundred vehicles costs microseconds instead of numpy's per-call overhead. tests check it
against the numpy step on random states; gcs.control.step is the one to read.

Every function takes plain arrays; `gp` holds the gains in the order of GAIN_FIELDS.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

GAIN_FIELDS = ("v_des", "v_min", "v_max", "a_max", "delta_v", "l1_m", "coord_gain_1_m", "rep_b", "rep_c_m",
               "rep_r_min_m", "rep_r_max_m", "obs_b", "obs_c_m", "mov_b", "mov_c_m", "leak_tau_s", "mass_factor",
               "kp_traditional", "predict_s", "arrive_m", "response_s", "track_kp", "track_ki_1_s", "track_slew_m_s2",
               "track_max_m_s",
               "speed_scale", "evade", "turn_printed", "separation_m", "guard_recover_1_s")
(V_DES, V_MIN, V_MAX, A_MAX, DELTA_V, L1, COORD_GAIN, REP_B, REP_C, REP_RMIN, REP_RMAX, OBS_B, OBS_C, MOV_B, MOV_C,
 LEAK_TAU, MASS, KP_TRAD, PREDICT, ARRIVE, RESPONSE, TRACK_KP, TRACK_KI, TRACK_SLEW, TRACK_MAX, SPEED_SCALE, EVADE,
 TURN_PRINTED, SEPARATION,
 RECOVER) = range(len(GAIN_FIELDS))
EVADE_LAG, EVADE_TIE = 0.5, 0.2   # gcs.control.avoid's
RECOVER_MAX = 2.0                 # avoid.RECOVER_MAX_M_S
TURN_FLOOR = 1.0                  # gcs.control.pathfollow.TURN_SPEED_FLOOR_M_S
BACK, AHEAD = 20, 240         # the progress search window (gcs.control.pathfollow)
_EPS = 1e-9


@njit(cache=True, inline="always")
def _repulsion(dx, dy, r_min, r_max, b, c):
    """eq. 21 force on a vehicle at offset (dx, dy) from a source (avoid.repulsion)."""
    d = math.sqrt(dx * dx + dy * dy)
    if d >= r_max:
        return 0.0, 0.0
    th = math.tanh(max((d - r_min) / c, 1e-3))
    mag = (b / c) * (1.0 - th * th) / (th * th) / max(d, _EPS)
    return mag * dx, mag * dy


@njit(cache=True, inline="always")
def cap_xy(x, y, limit):
    """(x, y) scaled down to a norm of at most limit (avoid.cap_norm, physics._limit_xy)."""
    n = math.sqrt(x * x + y * y)
    s = min(1.0, limit / max(n, _EPS))
    return x * s, y * s


@njit(cache=True, inline="always")
def _guard(vx, vy, dx, dy, ox, oy, vlx, vly, r, a_b, response, recover):
    """avoid.braking_guard for one vehicle commanding (vx, vy), flying (vlx, vly), at
    offset (dx, dy) from a source moving at (ox, oy) with safe radius r."""
    d = max(math.sqrt(dx * dx + dy * dy), _EPS)
    nx, ny = dx / d, dy / d
    hx, hy = dx + response * (vlx - ox), dy + response * (vly - oy)
    gap = min(math.sqrt(hx * hx + hy * hy), d) - r - 0.5
    allowed = math.sqrt(2.0 * a_b * gap) if gap > 0.0 else max(recover * gap, -RECOVER_MAX)
    ex = max(-((vx - ox) * nx + (vy - oy) * ny) - allowed, 0.0)
    return vx + ex * nx, vy + ex * ny


@njit(cache=True, inline="always")
def _guards(i, vx, vy, t, pos, vel, st_c, st_rmin, mv_start, mv_vel, mv_rmin, gp, response):
    """gcs.control.step.guard for vehicle i commanding (vx, vy), whose velocity response
    time is response: every static obstacle, every moving one relative to its velocity,
    every other vehicle (separation_m > 0)."""
    a_b = 0.5 * gp[A_MAX]
    for k in range(st_c.shape[0]):
        vx, vy = _guard(vx, vy, pos[i, 0] - st_c[k, 0], pos[i, 1] - st_c[k, 1], 0.0, 0.0, vel[i, 0], vel[i, 1],
                        st_rmin[k], a_b, response, gp[RECOVER])
    for k in range(mv_start.shape[0]):
        bx, by = mv_vel[k, 0], mv_vel[k, 1]
        vx, vy = _guard(vx, vy, pos[i, 0] - (mv_start[k, 0] + t * bx), pos[i, 1] - (mv_start[k, 1] + t * by),
                        bx, by, vel[i, 0], vel[i, 1], mv_rmin[k], a_b, response, gp[RECOVER])
    if gp[SEPARATION] > 0.0:
        for j in range(pos.shape[0]):
            if j != i:
                vx, vy = _guard(vx, vy, pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], vel[j, 0], vel[j, 1],
                                vel[i, 0], vel[i, 1], gp[SEPARATION], 0.25 * gp[A_MAX], response, gp[RECOVER])
    return vx, vy


@njit(cache=True)
def guard_kernel(t, pos, vel, v, st_c, st_rmin, mv_start, mv_vel, mv_rmin, gp, response):
    """gcs.control.step.guard on v (n, 2) in place, response (n,) each vehicle's response
    time (the caller checks the guard switch)."""
    for i in range(v.shape[0]):
        v[i, 0], v[i, 1] = _guards(i, v[i, 0], v[i, 1], t, pos, vel, st_c, st_rmin, mv_start, mv_vel, mv_rmin, gp,
                                   response[i])


@njit(cache=True, inline="always")
def _evade(vx, vy, dx, dy, bx, by, r_m, a_max, response):
    """avoid.evade_moving for one vehicle commanding (vx, vy) at offset (dx, dy) from a
    moving obstacle with velocity (bx, by) and safe radius r_m."""
    wx, wy = vx - bx, vy - by
    ww = wx * wx + wy * wy
    if ww <= 1e-6:
        return vx, vy
    wn = math.sqrt(ww)
    r = r_m + EVADE_LAG * response * wn
    t = max(-(dx * wx + dy * wy) / max(ww, 1e-9), 0.0)
    mx, my = dx + t * wx, dy + t * wy
    wc = max(wn, 1.0)
    if math.sqrt(mx * mx + my * my) >= r or t > response + 2.0 * wc / a_max + r / wc:
        return vx, vy
    dist = max(math.sqrt(dx * dx + dy * dy), _EPS)
    if dist <= r:                                             # inside: the approach taken out
        ox, oy = dx / dist, dy / dist
        a = min(wx * ox + wy * oy, 0.0)
        return wx - a * ox + bx, wy - a * oy + by
    ax, ay = -dx / dist, -dy / dist
    half = math.asin(min(r / dist, 1.0))
    bn = max(math.sqrt(bx * bx + by * by), _EPS)
    ex0, ey0, px0, sc0, rt0 = 0.0, 0.0, 0.0, 0.0, False
    ex1, ey1, px1, sc1 = 0.0, 0.0, 0.0, 0.0
    for e in range(2):                                        # the two edges of the cone
        sign = 1.0 if e == 0 else -1.0
        c, s = math.cos(sign * half), math.sin(sign * half)
        ex, ey = c * ax - s * ay, s * ax + c * ay
        de = dx * ex + dy * ey
        ox, oy = dx - de * ex, dy - de * ey                   # where the edge passes the centre
        sc = (ox * bx + oy * by) / bn / max(math.sqrt(ox * ox + oy * oy), _EPS)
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


@njit(cache=True)
def formation_error(pos, leader, tx, ty, offsets, adjacency, out_zeta):
    """zeta (n, 2) into out_zeta, in the SF frame of the leader's tangent (tx, ty) (eq. 15-16,
    gcs.formation.formation_error)."""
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
        deg = max(deg, 1e-12)
        out_zeta[i, 0], out_zeta[i, 1] = e[i, 0] - sx / deg, e[i, 1] - sy / deg


@njit(cache=True)
def control_kernel(t, pos, vel, idx0, course0, w0, vout0, points, tangents, s_m, rate, shared_rate, st_c, st_rmin,
                   st_rmax,
                   mv_start, mv_vel, mv_rmin, mv_rmax, gp, traditional, printed_rule, guard, adjacency, offsets,
                   leader, dt, out_v, out_idx, out_course, out_w, out_zeta, out_cross, out_ref):
    """One control tick for n vehicles; writes V_out (n, 2) and the next state and
    diagnostics into the out_ arrays (same meaning as control_step's)."""
    n = pos.shape[0]
    n_s = points.shape[1]
    speed, taper = np.empty(n), np.empty(n)
    vd = np.empty((n, 2))
    vr = np.empty((n, 2))
    # progress, cross-track, L1 reference and course (pathfollow.nearest, l1_reference, eq. 17-18)
    for i in range(n):
        best, bk = np.inf, 0
        for j in range(-BACK, AHEAD):
            k = min(max(idx0[i] + j, 0), n_s - 1)
            dx, dy = points[i, k, 0] - pos[i, 0], points[i, k, 1] - pos[i, 1]
            d2 = dx * dx + dy * dy
            if d2 < best:
                best, bk = d2, k
        out_idx[i] = bk
        cross = math.sqrt(best)
        out_cross[i] = cross
        remaining = s_m[n_s - 1] - s_m[bk]
        speed[i] = gp[V_DES] * gp[SPEED_SCALE] * min(max(remaining / gp[ARRIVE], 0.0), 1.0)
        if shared_rate:                                       # the shared parameter's rate (step.py)
            lo, hi = (gp[V_MIN] + gp[DELTA_V]) / gp[V_DES], (gp[V_MAX] - gp[DELTA_V]) / gp[V_DES]
            speed[i] *= min(max(rate[i, bk], lo), hi)
        kref = min(bk + AHEAD - 1, n_s - 1)
        for j in range(AHEAD):
            k = min(bk + j, n_s - 1)
            dx, dy = points[i, k, 0] - pos[i, 0], points[i, k, 1] - pos[i, 1]
            if math.sqrt(dx * dx + dy * dy) >= gp[L1]:
                kref = k
                break
        if cross >= gp[L1]:
            kref = bk
        rx, ry = points[i, kref, 0], points[i, kref, 1]
        out_ref[i, 0], out_ref[i, 1] = rx, ry
        lx, ly = rx - pos[i, 0], ry - pos[i, 1]
        l1_len = max(math.sqrt(lx * lx + ly * ly), 1e-6)
        x = math.atan2(ly, lx) - course0[i]
        eta = math.atan2(math.sin(x), math.cos(x))
        v = max(speed[i], TURN_FLOOR)
        a = min(max(2.0 * v * v * math.sin(eta) / l1_len, -gp[A_MAX]), gp[A_MAX])     # eq. 17
        if abs(eta) > math.pi / 2:                            # past 90 degrees: turn at the limit
            a = gp[A_MAX] if eta > 0 else -gp[A_MAX]
        c = course0[i] + a / v * dt
        out_course[i] = c
        vd[i, 0], vd[i, 1] = speed[i] * math.cos(c), speed[i] * math.sin(c)
        taper[i] = 1.0
        if remaining < gp[ARRIVE]:                             # arrival (step.py): straight at the end
            ex, ey = points[i, n_s - 1, 0] - pos[i, 0], points[i, n_s - 1, 1] - pos[i, 1]
            de = math.sqrt(ex * ex + ey * ey)
            taper[i] = min(max(de / gp[ARRIVE], 0.0), 1.0)
            k = gp[V_DES] * gp[SPEED_SCALE] * taper[i] / max(de, 1e-9)
            vd[i, 0], vd[i, 1] = k * ex, k * ey
    formation_error(pos, leader, tangents[leader, out_idx[leader], 0], tangents[leader, out_idx[leader], 1],
                    offsets, adjacency, out_zeta)
    # V_r: the coordinator (eq. 19) or the traditional baseline (docs/paper-reading.md §10)
    if not traditional:
        for i in range(n):
            sp = math.sqrt(vd[i, 0] ** 2 + vd[i, 1] ** 2)
            f = 2.0 / (1.0 + math.exp(-gp[COORD_GAIN] * out_zeta[i, 0])) - 1.0
            k = gp[DELTA_V] * gp[SPEED_SCALE] * taper[i] * f / max(sp, _EPS)
            vr[i, 0], vr[i, 1] = vd[i, 0] - k * vd[i, 0], vd[i, 1] - k * vd[i, 1]
    else:
        vlx, vly = vel[leader, 0], vel[leader, 1]
        nl = max(math.sqrt(vlx * vlx + vly * vly), 1e-6)
        lx, ly = vlx / nl, vly / nl
        for i in range(n):
            sx = pos[leader, 0] + offsets[i, 0] * lx + offsets[i, 1] * -ly
            sy = pos[leader, 1] + offsets[i, 0] * ly + offsets[i, 1] * lx
            vr[i, 0] = vlx + gp[KP_TRAD] * (sx - pos[i, 0])
            vr[i, 1] = vly + gp[KP_TRAD] * (sy - pos[i, 1])
        vr[leader, 0], vr[leader, 1] = vd[leader, 0], vd[leader, 1]
    cap = gp[A_MAX] * gp[MASS]
    for i in range(n):
        fx, fy = 0.0, 0.0
        for j in range(n):                                   # eq. 22, each pair capped
            if adjacency[i, j] != 0.0:
                ux, uy = _repulsion(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], gp[REP_RMIN], gp[REP_RMAX],
                                    gp[REP_B], gp[REP_C])
                ux, uy = cap_xy(ux, uy, cap)
                fx += adjacency[i, j] * ux
                fy += adjacency[i, j] * uy
        for k in range(st_c.shape[0]):                       # static obstacles, each capped
            ux, uy = _repulsion(pos[i, 0] - st_c[k, 0], pos[i, 1] - st_c[k, 1], st_rmin[k], st_rmax[k],
                                gp[OBS_B], gp[OBS_C])
            ux, uy = cap_xy(ux, uy, cap)
            fx += taper[i] * ux                               # faded on arrival, as the numpy step's
            fy += taper[i] * uy
        for k in range(mv_start.shape[0]):                  # moving obstacles: prediction and eq. 23-24
            cx, cy = mv_start[k, 0] + t * mv_vel[k, 0], mv_start[k, 1] + t * mv_vel[k, 1]
            bx, by = mv_vel[k, 0], mv_vel[k, 1]
            dx, dy = pos[i, 0] - cx, pos[i, 1] - cy
            if gp[PREDICT] > 0:
                wx, wy = vr[i, 0] - bx, vr[i, 1] - by
                tc = min(max(-(dx * wx + dy * wy) / max(wx * wx + wy * wy, 1e-9), 0.0), gp[PREDICT])
                dx, dy = dx + tc * wx, dy + tc * wy
            ux, uy = _repulsion(dx, dy, mv_rmin[k], mv_rmax[k], gp[MOV_B], gp[MOV_C])
            c2 = ux * by - uy * bx
            if printed_rule:
                apply = (vr[i, 0] * uy - vr[i, 1] * ux) * c2 <= 0.0
            else:
                apply = ux * bx + uy * by > 0.0
            if apply and math.sqrt(ux * ux + uy * uy) > 0.0:
                r = math.radians(90.0 if c2 < 0.0 else -90.0)
                if gp[TURN_PRINTED] > 0.5:                    # eq. 24 as printed (avoid.moving_obstacle_rule)
                    tx, ty = out_ref[i, 0] - cx, out_ref[i, 1] - cy
                    r = math.radians(-90.0 if tx * by - ty * bx > 0.0 else 90.0)
                cr, sr = math.cos(r), math.sin(r)
                ux, uy = cr * ux - sr * uy, sr * ux + cr * uy
            ux, uy = cap_xy(ux, uy, cap)
            fx += ux
            fy += uy
        ax, ay = cap_xy(fx / gp[MASS], fy / gp[MASS], gp[A_MAX])
        wx = w0[i, 0] + (ax - w0[i, 0] / gp[LEAK_TAU]) * dt    # eq. 25's integral, with a leak
        wy = w0[i, 1] + (ay - w0[i, 1] / gp[LEAK_TAU]) * dt
        out_w[i, 0], out_w[i, 1] = wx, wy
        vx, vy = vr[i, 0] + wx, vr[i, 1] + wy                 # eq. 25
        if gp[EVADE] > 0.5:                                   # avoid.evade_moving, obstacle by obstacle
            for k in range(mv_start.shape[0]):
                bx, by = mv_vel[k, 0], mv_vel[k, 1]
                vx, vy = _evade(vx, vy, pos[i, 0] - (mv_start[k, 0] + t * bx), pos[i, 1] - (mv_start[k, 1] + t * by),
                                bx, by, mv_rmin[k], gp[A_MAX], gp[RESPONSE])
        s = math.sqrt(vx * vx + vy * vy)                      # eq. 25's speed band
        scale = gp[V_MAX] / max(s, _EPS) if s > gp[V_MAX] else 1.0
        if s < gp[V_MIN] and s > _EPS:
            scale = gp[V_MIN] / max(s, _EPS)
        vx, vy = vx * scale, vy * scale
        if guard:
            vx, vy = _guards(i, vx, vy, t, pos, vel, st_c, st_rmin, mv_start, mv_vel, mv_rmin, gp, gp[RESPONSE])
        dvx, dvy = cap_xy(vx - vout0[i, 0], vy - vout0[i, 1], gp[A_MAX] * dt)   # |dV_out/dt| <= a_max
        out_v[i, 0], out_v[i, 1] = vout0[i, 0] + dvx, vout0[i, 1] + dvy
