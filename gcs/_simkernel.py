"""gcs.sim's inner loop compiled (numba, cached on disk): between two events (a pop-up
obstacle becoming known) every physics step and control tick runs here, so the paper's
1 ms step costs microseconds. The vehicle model is px4wire.physics.step (either model) for velocity
commands with an altitude hold (no wind, always armed), the control tick is
gcs.control._kernel.control_kernel; tests check both against their numpy originals.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gcs.control._kernel import (
    RESPONSE,
    TRACK_KI,
    TRACK_KP,
    TRACK_MAX,
    TRACK_SLEW,
    V_MAX,
    cap_xy,
    control_kernel,
    formation_error,
    guard_kernel,
)
from gcs.control.track import _MIN_SPEED_M_S as MIN_TRACK_SPEED

# physics parameters, in this order (px4wire.physics.VehicleParams; model: 1 px4, 0 paper)
PHYS_FIELDS = ("model", "a_max_m_s2", "v_max_m_s", "tau_s", "a_max_z_m_s2", "v_up_max_m_s", "v_down_max_m_s",
               "k_pos_1_s", "vel_p_acc_1_s", "vel_i_acc_1_s2", "vel_d_acc", "z_vel_p_acc_1_s", "z_vel_i_acc_1_s2",
               "a_tilt_m_s2", "att_tau_s", "drag_1_s")


def phys_params(vp) -> np.ndarray:
    """VehicleParams as the kernel's pp array (PHYS_FIELDS order)."""
    return np.array([float(vp.model == "px4") if f == "model" else float(getattr(vp, f)) for f in PHYS_FIELDS])


@njit(cache=True)
def physics_step(pos, vel, thrust, vint, z_sp, vel_sp, dt, pp, wind):
    """px4wire.physics.step in place for velocity setpoints vel_sp (n, 2) and an
    altitude setpoint z_sp (n,) (NED down), no wind, always armed: PX4's velocity loop
    (pp[0] = 1; thrust and vint are its state, (n, 3)) or eq. 1-2 under the first-order loop."""
    a_max, v_max, tau, a_max_z, v_up, v_down, k_pos = pp[1], pp[2], pp[3], pp[4], pp[5], pp[6], pp[7]
    px4 = pp[0] > 0.5
    kp, ki, kd, kpz, kiz, a_tilt, att_tau, drag = pp[8], pp[9], pp[10], pp[11], pp[12], pp[13], pp[14], pp[15]
    lag = min(1.0, dt / att_tau)
    for i in range(pos.shape[0]):
        sx, sy = cap_xy(vel_sp[i, 0], vel_sp[i, 1], v_max)
        sz = min(max(k_pos * (z_sp[i] - pos[i, 2]), -v_up), v_down)
        if px4:
            # SIH: the drag is air-relative
            dx, dy, dz = drag * (vel[i, 0] - wind[0]), drag * (vel[i, 1] - wind[1]), drag * vel[i, 2]
            ex, ey, ez = sx - vel[i, 0], sy - vel[i, 1], sz - vel[i, 2]
            vint[i, 2] = min(max(vint[i, 2], -9.80665), 9.80665)
            spx = kp * ex + vint[i, 0] - kd * (thrust[i, 0] - dx)
            spy = kp * ey + vint[i, 1] - kd * (thrust[i, 1] - dy)
            spz = kpz * ez + vint[i, 2]
            cx, cy = cap_xy(spx, spy, a_tilt)
            cz = min(max(spz, -a_max_z), a_max_z)
            if spx * spx + spy * spy > cx * cx + cy * cy:           # tracking anti-windup, gain 2 / P
                ex -= (2.0 / kp) * (spx - cx)
                ey -= (2.0 / kp) * (spy - cy)
            if (spz <= -a_max_z and ez <= 0.0) or (spz >= a_max_z and ez >= 0.0):
                ez = 0.0
            vint[i, 0] += ki * ex * dt
            vint[i, 1] += ki * ey * dt
            vint[i, 2] += kiz * ez * dt
            thrust[i, 0] += lag * (cx - thrust[i, 0])
            thrust[i, 1] += lag * (cy - thrust[i, 1])
            thrust[i, 2] += lag * (cz - thrust[i, 2])
            nx = vel[i, 0] + (thrust[i, 0] - dx) * dt
            ny = vel[i, 1] + (thrust[i, 1] - dy) * dt
            nz = vel[i, 2] + (thrust[i, 2] - dz) * dt
        else:
            ax, ay = cap_xy((sx - vel[i, 0]) * (1.0 / tau), (sy - vel[i, 1]) * (1.0 / tau), a_max)
            az = min(max((sz - vel[i, 2]) * (1.0 / tau), -a_max_z), a_max_z)
            nx, ny = cap_xy(vel[i, 0] + ax * dt, vel[i, 1] + ay * dt, v_max)
            nz = vel[i, 2] + az * dt
        pos[i, 0] += (0.5 * dt) * (vel[i, 0] + nx)
        pos[i, 1] += (0.5 * dt) * (vel[i, 1] + ny)
        pos[i, 2] += (0.5 * dt) * (vel[i, 2] + nz)
        if pos[i, 2] >= 0.0:
            pos[i, 2] = 0.0
            if nz > 0.0:
                nz = 0.0
        vel[i, 0], vel[i, 1], vel[i, 2] = nx, ny, nz


@njit(cache=True)
def track_kernel(v_out, vel, integ, gp, dt, sp):
    """gcs.control.track.track in place: sp (n, 2) the last setpoint, then the new one;
    integ (n,) updated."""
    kp, ki, v_max, slew, c_max = gp[TRACK_KP], gp[TRACK_KI], gp[V_MAX], gp[TRACK_SLEW], gp[TRACK_MAX]
    for i in range(v_out.shape[0]):
        speed = math.sqrt(v_out[i, 0] ** 2 + v_out[i, 1] ** 2)
        moving = speed > MIN_TRACK_SPEED
        ux, uy = (v_out[i, 0] / speed, v_out[i, 1] / speed) if moving else (0.0, 0.0)
        err = speed - (vel[i, 0] * ux + vel[i, 1] * uy) if moving else 0.0
        raw = kp * err + integ[i]
        corr = min(max(raw, -c_max), c_max)
        held = raw != corr or not moving
        x, y = v_out[i, 0] + corr * ux, v_out[i, 1] + corr * uy
        if not moving:                                                 # a stop: the whole vector, P only
            ex, ey = kp * (v_out[i, 0] - vel[i, 0]), kp * (v_out[i, 1] - vel[i, 1])
            en = math.sqrt(ex * ex + ey * ey)
            fe = min(1.0, c_max / max(en, 1e-12))
            x, y = v_out[i, 0] + ex * fe, v_out[i, 1] + ey * fe
        s = math.sqrt(x * x + y * y)
        over = s > v_max
        if over:
            x, y = x * (v_max / s), y * (v_max / s)
        sx, sy = x - sp[i, 0], y - sp[i, 1]
        step = math.sqrt(sx * sx + sy * sy)
        f = min(1.0, slew * dt / max(step, 1e-12))                   # as track's: the same test, the same scale
        dx, dy = sx * f, sy * f
        if not (held or over or step > slew * dt):                    # held while any limit binds
            integ[i] += ki * err * dt
        sp[i, 0] += dx
        sp[i, 1] += dy


@njit(cache=True)
def run(k0, k_end, steps, every, dt, pos, vel, thrust, vint, integ, sp, z_sp, noise, sig_p, sig_v, idx, course, w,
        v_out, points, tangents,
        s_m, rate, shared_rate, st_c, st_rmin, st_rmax, mv_start, mv_vel, mv_rmin, mv_rmax, gp, traditional,
        printed_rule, guard,
        adjacency, offsets, leader, pp, wind, rec_t, rec_pos, rec_vel, rec_cmd, rec_zeta, rec_cross, rec_moving,
        rec_avoid,
        max_acc):
    """Physics steps k0 .. k_end - 1 (control and a record row at every `every`-th; the
    last step, `steps`, only records), updating the state arrays in place. Returns the
    next step. noise (ticks, 2, n, 2): standard normal draws for position and velocity."""
    n = pos.shape[0]
    meas_p, meas_v = np.empty((n, 2)), np.empty((n, 2))
    o_idx, o_course, o_cross = np.empty(n, np.int64), np.empty(n), np.empty(n)
    o_w, o_zeta, o_ref, o_v = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    true_p, zeta, vx0 = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    response = np.full(n, gp[RESPONSE])          # every simulated vehicle is the model's (gcs.control.response)
    k = k0
    while k < k_end:
        t = k * dt
        if k % every == 0:
            tick = k // every
            for i in range(n):
                for c in range(2):
                    meas_p[i, c] = pos[i, c] + sig_p * noise[tick, 0, i, c]
                    meas_v[i, c] = vel[i, c] + sig_v * noise[tick, 1, i, c]
            control_kernel(t, meas_p, meas_v, idx, course, w, v_out, points, tangents, s_m, rate, shared_rate, st_c,
                           st_rmin, st_rmax, mv_start, mv_vel, mv_rmin, mv_rmax, gp, traditional, printed_rule, guard,
                           adjacency, offsets, leader, every * dt, o_v, o_idx, o_course, o_w, o_zeta, o_cross, o_ref)
            idx[:] = o_idx
            course[:] = o_course
            w[:, :] = o_w
            v_out[:, :] = o_v
            track_kernel(v_out, meas_v, integ, gp, every * dt, sp)
            if guard:                                     # the guards again, on the setpoint (step.guard)
                guard_kernel(t, meas_p, meas_v, sp, st_c, st_rmin, mv_start, mv_vel, mv_rmin, gp, response)
            for i in range(n):
                true_p[i, 0], true_p[i, 1] = pos[i, 0], pos[i, 1]
            formation_error(true_p, leader, tangents[leader, idx[leader], 0], tangents[leader, idx[leader], 1],
                            offsets, adjacency, zeta)
            rec_t[tick] = t
            rec_pos[tick] = true_p
            rec_vel[tick] = vel[:, :2]
            rec_cmd[tick] = v_out
            rec_zeta[tick] = zeta
            rec_cross[tick] = o_cross
            for i in range(n):
                rec_avoid[tick, i] = math.sqrt(w[i, 0] * w[i, 0] + w[i, 1] * w[i, 1])
            for j in range(mv_start.shape[0]):
                rec_moving[tick, j, 0] = mv_start[j, 0] + t * mv_vel[j, 0]
                rec_moving[tick, j, 1] = mv_start[j, 1] + t * mv_vel[j, 1]
        if k == steps:
            return k + 1
        vx0[:, :] = vel[:, :2]
        physics_step(pos, vel, thrust, vint, z_sp, sp, dt, pp, wind)
        for i in range(n):
            a = math.sqrt((vel[i, 0] - vx0[i, 0]) ** 2 + (vel[i, 1] - vx0[i, 1]) ** 2) / dt
            if a > max_acc[i]:
                max_acc[i] = a
        k += 1
    return k


def _drop_stale_cache() -> None:
    """Empty this module's numba cache when gcs.control._kernel or gcs.control.track
    changed. numba checks only the file a cached function is defined in, and run inlines
    their functions and constants: after an edit to the guard there, gcs sim ran the old
    guard from the cache. A stamp of both files is kept beside the cache."""
    import hashlib
    from pathlib import Path

    from gcs.control import _kernel, track

    stamp = hashlib.sha256(b"".join(Path(str(m.__file__)).read_bytes() for m in (_kernel, track))).hexdigest()
    try:                                  # numba's private cache API: untyped, and guarded below
        mark = Path(run._cache._cache_path) / "_simkernel.deps"  # type: ignore[attr-defined]
        if mark.exists() and mark.read_text() == stamp:
            return
        for f in (physics_step, track_kernel, run):
            f._cache.flush()  # type: ignore[union-attr]
        mark.write_text(stamp)
    except (AttributeError, OSError):     # another numba's internals, or a read-only cache: left as it is
        pass


_drop_stale_cache()
