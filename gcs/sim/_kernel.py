"""gcs.sim's inner loop compiled (numba, cached on disk): between two events (a pop-up
obstacle becoming known) every physics step and control tick runs here, so a 1 ms
physics step costs microseconds. The vehicle model is px4wire.physics.step (either model) for velocity
commands with an altitude hold (no wind, always armed), the control tick is
gcs.control._kernel.control_kernel; tests check both against their numpy originals.
Arguments are typed records: the vehicle model's parameters as a (1,) record of PHYS_DTYPE,
the bodies, the noise and the trace as named tuples.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

from gcs._jitcache import use_versioned_cache
from gcs.control._kernel import cap_norm, control_kernel, formation_error, guard_kernel, track_kernel
from gcs.control.step import CtrlState, Diag, KernelPaths, Obstacles
from px4wire.physics import G_M_S2

if TYPE_CHECKING:
    from px4wire import physics

use_versioned_cache("sim")          # before the first @njit (gcs._jitcache)

# the vehicle model as physics_step takes it (px4wire.physics.VehicleParams; px4: the PX4 model, else the paper's)
PHYS_DTYPE = np.dtype([("px4", np.bool_)] + [(f, np.float64) for f in (
    "a_max_m_s2", "v_max_m_s", "tau_s", "a_max_z_m_s2", "v_up_max_m_s", "v_down_max_m_s", "k_pos_1_s", "vel_p_acc_1_s",
    "vel_i_acc_1_s2", "vel_d_acc", "z_vel_p_acc_1_s", "z_vel_i_acc_1_s2", "a_tilt_m_s2", "att_tau_s", "drag_1_s")])


def phys_record(vp: physics.VehicleParams) -> np.ndarray:
    """VehicleParams as physics_step's (1,) record of PHYS_DTYPE."""
    rec = np.zeros(1, PHYS_DTYPE)
    for name in PHYS_DTYPE.names or ():
        rec[0][name] = vp.model == "px4" if name == "px4" else float(getattr(vp, name))
    return rec


class Bodies(NamedTuple):
    """The simulated vehicles (n,) and their setpoint stage, updated in place."""
    pos_ned_m: np.ndarray          # (n, 3)
    vel_ned_m_s: np.ndarray        # (n, 3)
    thrust_m_s2: np.ndarray        # (n, 3) the PX4 model's thrust after its attitude lag
    vel_int_m_s2: np.ndarray       # (n, 3) the PX4 model's velocity integral
    track_int_m_s: np.ndarray      # (n,) gcs.control.track's integral
    setpoint_m_s: np.ndarray       # (n, 2) the last velocity setpoint sent
    z_sp_m: np.ndarray             # (n,) altitude setpoints, NED down


class Noise(NamedTuple):
    """Sensor noise: standard normal draws (ticks, 2, n, 2) for position and velocity, scaled."""
    draws: np.ndarray
    sigma_pos_m: float
    sigma_vel_m_s: float


class Plant(NamedTuple):
    """The simulated vehicles' model and the loop's clock: physics every dt_s, control every `every` steps."""
    steps: int                     # the run's last physics step
    every: int                     # physics steps per control tick
    dt: float                      # physics step, s
    phys: np.ndarray               # (1,) record of PHYS_DTYPE
    wind: np.ndarray               # (2,) steady wind, NED m/s


class Law(NamedTuple):
    """What the control step reads that no tick changes (re-planning makes a new one)."""
    paths: KernelPaths
    obs: Obstacles
    gains: np.ndarray              # (1,) record of gcs.control.step.GAINS_DTYPE
    traditional: bool              # the baseline's law instead of the improved one
    adjacency: np.ndarray          # (n, n) who hears whom (eq. 3)
    offsets: np.ndarray            # (n, 2) slots in the leader's SF frame, m
    leader: int


class Trace(NamedTuple):
    """gcs.sim.result.SimResult's arrays, one row per control tick, written in place."""
    t_s: np.ndarray                # (ticks,)
    pos_m: np.ndarray              # (ticks, n, 2)
    vel_m_s: np.ndarray            # (ticks, n, 2)
    cmd_m_s: np.ndarray            # (ticks, n, 2)
    zeta_m: np.ndarray             # (ticks, n, 2)
    cross_m: np.ndarray            # (ticks, n)
    moving_m: np.ndarray           # (ticks, m, 2)
    avoid_m_s: np.ndarray          # (ticks, n)
    max_accel_m_s2: np.ndarray     # (n,)


@njit(cache=True)
def physics_step(pos: np.ndarray, vel: np.ndarray, thrust: np.ndarray, vint: np.ndarray, z_sp: np.ndarray,
                 vel_sp: np.ndarray, dt: float, phys: np.ndarray, wind: np.ndarray) -> None:
    """px4wire.physics.step in place for velocity setpoints vel_sp (n, 2) and an
    altitude setpoint z_sp (n,) (NED down), always armed: PX4's velocity loop (thrust and
    vint are its state, (n, 3)) or eq. 1-2 under the first-order loop. phys: (1,) PHYS_DTYPE."""
    p = phys[0]
    kp, ki, kd, drag = p.vel_p_acc_1_s, p.vel_i_acc_1_s2, p.vel_d_acc, p.drag_1_s
    lag = min(1.0, dt / p.att_tau_s)
    for i in range(pos.shape[0]):
        sx, sy = cap_norm(vel_sp[i, 0], vel_sp[i, 1], p.v_max_m_s)
        sz = min(max(p.k_pos_1_s * (z_sp[i] - pos[i, 2]), -p.v_up_max_m_s), p.v_down_max_m_s)
        if p.px4:
            # SIH: the drag is air-relative
            dx, dy, dz = drag * (vel[i, 0] - wind[0]), drag * (vel[i, 1] - wind[1]), drag * vel[i, 2]
            ex, ey, ez = sx - vel[i, 0], sy - vel[i, 1], sz - vel[i, 2]
            vint[i, 2] = min(max(vint[i, 2], -G_M_S2), G_M_S2)
            spx = kp * ex + vint[i, 0] - kd * (thrust[i, 0] - dx)
            spy = kp * ey + vint[i, 1] - kd * (thrust[i, 1] - dy)
            spz = p.z_vel_p_acc_1_s * ez + vint[i, 2]
            cx, cy = cap_norm(spx, spy, p.a_tilt_m_s2)
            cz = min(max(spz, -p.a_max_z_m_s2), p.a_max_z_m_s2)
            if spx * spx + spy * spy > cx * cx + cy * cy:           # tracking anti-windup, gain 2 / P
                ex -= (2.0 / kp) * (spx - cx)
                ey -= (2.0 / kp) * (spy - cy)
            if (spz <= -p.a_max_z_m_s2 and ez <= 0.0) or (spz >= p.a_max_z_m_s2 and ez >= 0.0):
                ez = 0.0
            vint[i, 0] += ki * ex * dt
            vint[i, 1] += ki * ey * dt
            vint[i, 2] += p.z_vel_i_acc_1_s2 * ez * dt
            thrust[i, 0] += lag * (cx - thrust[i, 0])
            thrust[i, 1] += lag * (cy - thrust[i, 1])
            thrust[i, 2] += lag * (cz - thrust[i, 2])
            nx = vel[i, 0] + (thrust[i, 0] - dx) * dt
            ny = vel[i, 1] + (thrust[i, 1] - dy) * dt
            nz = vel[i, 2] + (thrust[i, 2] - dz) * dt
        else:
            inv = 1.0 / p.tau_s
            ax, ay = cap_norm((sx - vel[i, 0]) * inv, (sy - vel[i, 1]) * inv, p.a_max_m_s2)
            az = min(max((sz - vel[i, 2]) * inv, -p.a_max_z_m_s2), p.a_max_z_m_s2)
            nx, ny = cap_norm(vel[i, 0] + ax * dt, vel[i, 1] + ay * dt, p.v_max_m_s)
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
def _record(tick: int, t: float, body: Bodies, ctrl: CtrlState, diag: Diag, paths: KernelPaths, obs: Obstacles,
            adjacency: np.ndarray, offsets: np.ndarray, leader: int, trace: Trace) -> None:
    """One row of the trace: the true positions and velocities, V_out, the formation error
    on the true positions, the cross-track distance, the avoidance integral's size."""
    n = body.pos_ned_m.shape[0]
    true_p, zeta = np.empty((n, 2)), np.empty((n, 2))
    for i in range(n):
        true_p[i, 0], true_p[i, 1] = body.pos_ned_m[i, 0], body.pos_ned_m[i, 1]
    kl = ctrl.idx[leader]
    formation_error(true_p, leader, paths.tangents[leader, kl, 0], paths.tangents[leader, kl, 1], offsets, adjacency,
                    zeta)
    trace.t_s[tick] = t
    trace.pos_m[tick] = true_p
    trace.vel_m_s[tick] = body.vel_ned_m_s[:, :2]
    trace.cmd_m_s[tick] = ctrl.v_out_m_s
    trace.zeta_m[tick] = zeta
    trace.cross_m[tick] = diag.cross_track_m
    for i in range(n):
        trace.avoid_m_s[tick, i] = math.sqrt(ctrl.w_avoid_m_s[i, 0] ** 2 + ctrl.w_avoid_m_s[i, 1] ** 2)
    for j in range(obs.moving_start_m.shape[0]):
        trace.moving_m[tick, j, 0] = obs.moving_start_m[j, 0] + t * obs.moving_vel_m_s[j, 0]
        trace.moving_m[tick, j, 1] = obs.moving_start_m[j, 1] + t * obs.moving_vel_m_s[j, 1]


@njit(cache=True)
def _measure(body: Bodies, noise: Noise, tick: int, meas_p: np.ndarray, meas_v: np.ndarray) -> None:
    """The measured positions and velocities (n, 2): the true ones plus this tick's noise."""
    for i in range(body.pos_ned_m.shape[0]):
        for c in range(2):
            meas_p[i, c] = body.pos_ned_m[i, c] + noise.sigma_pos_m * noise.draws[tick, 0, i, c]
            meas_v[i, c] = body.vel_ned_m_s[i, c] + noise.sigma_vel_m_s * noise.draws[tick, 1, i, c]


@njit(cache=True)
def run(k0: int, k_end: int, plant: Plant, law: Law, body: Bodies, noise: Noise, ctrl: CtrlState,
        scratch: CtrlState, diag: Diag, trace: Trace) -> int:
    """Physics steps k0 .. k_end - 1 (control and a trace row at every plant.every-th; the
    last step, plant.steps, only records), updating body, ctrl (a CtrlState) and trace in
    place; scratch (a CtrlState) and diag (a Diag) are the control tick's outputs. Returns
    the next step."""
    steps, every, dt, phys, wind = plant.steps, plant.every, plant.dt, plant.phys, plant.wind
    paths, obs, gains, traditional = law.paths, law.obs, law.gains, law.traditional
    adjacency, offsets, leader = law.adjacency, law.offsets, law.leader
    n = body.pos_ned_m.shape[0]
    g = gains[0]
    meas_p, meas_v, vx0 = np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
    response = np.full(n, g.response_s)          # every simulated vehicle is the model's (gcs.control.response)
    fresh = np.ones(n, np.bool_)                 # and every sample is fresh (no link in between)
    k = k0
    while k < k_end:
        t = k * dt
        if k % every == 0:
            tick = k // every
            _measure(body, noise, tick, meas_p, meas_v)
            control_kernel(t, meas_p, meas_v, ctrl, paths, obs, gains, traditional, adjacency, offsets, leader,
                           every * dt, scratch, diag)
            ctrl.idx[:] = scratch.idx
            ctrl.course_rad[:] = scratch.course_rad
            ctrl.w_avoid_m_s[:, :] = scratch.w_avoid_m_s
            ctrl.v_out_m_s[:, :] = scratch.v_out_m_s
            ctrl.lead_heading_rad[:] = scratch.lead_heading_rad
            track_kernel(ctrl.v_out_m_s, meas_v, body.track_int_m_s, gains, every * dt, fresh, body.setpoint_m_s)
            if g.guard:                                     # the guards again, on the setpoint (docs/avoidance.md §2)
                guard_kernel(t, meas_p, meas_v, body.setpoint_m_s, obs, gains, response)
            _record(tick, t, body, ctrl, diag, paths, obs, adjacency, offsets, leader, trace)
        if k == steps:
            return k + 1
        vx0[:, :] = body.vel_ned_m_s[:, :2]
        physics_step(body.pos_ned_m, body.vel_ned_m_s, body.thrust_m_s2, body.vel_int_m_s2, body.z_sp_m,
                     body.setpoint_m_s, dt, phys, wind)
        for i in range(n):
            v = body.vel_ned_m_s
            a = math.sqrt((v[i, 0] - vx0[i, 0]) ** 2 + (v[i, 1] - vx0[i, 1]) ** 2) / dt
            if a > trace.max_accel_m_s2[i]:
                trace.max_accel_m_s2[i] = a
        k += 1
    return k


