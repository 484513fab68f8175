"""The vehicle model. Pure functions over arrays shaped (n_vehicles, 3), local NED, metres
and seconds; no I/O. gcs.sim and the MAVLink stub both step vehicles with `step`.

Two models (VehicleParams.model):

- "px4" (default): PX4 1.16's multicopter velocity control over the SIH quadrotor
  (docs/px4-behaviour.md, "Velocity response"): a PID velocity loop with PX4's gains
  (MPC_XY_VEL_P/I/D_ACC, MPC_Z_VEL_P/I/D_ACC), the acceleration limited by the tilt limit
  MPC_TILTMAX_AIR (g tan(tilt)), PX4's tracking anti-windup, an attitude lag, and linear
  drag (SIH_KDV / SIH_MASS) relative to the air. It is fast at first and slow to finish,
  as PX4 is: the integrator works against the drag. Fitted to PX4 SITL traces
  (tests/data/px4_velocity_steps.csv; tests/test_px4_model_fit.py).
- "paper": the paper's double integrator (eq. 1-2), x' = v, v' = u, with u the
  first-order response to the velocity setpoint, |u_xy| <= a_max, |v_xy| <= v_max.

Each vehicle's local frame has its origin on the ground at its spawn point (z = 0 is
the ground, down positive), as PX4's EKF origin is where it powered on. A gain may be a
float (all vehicles) or an (n,) array (one per vehicle: the stub's PARAM_SET).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

Gain = float | np.ndarray         # one value for every vehicle, or (n,) one each

G_M_S2 = 9.80665                     # PX4's CONSTANTS_ONE_G


@dataclass(frozen=True, kw_only=True)
class VehicleParams:
    model: str = "px4"               # "px4" or "paper"
    v_max_m_s: float = 12.0          # MPC_XY_VEL_MAX (px4); eq. 2's v_max (paper)
    v_up_max_m_s: float = 3.0        # MPC_Z_VEL_MAX_UP
    v_down_max_m_s: float = 1.5      # MPC_Z_VEL_MAX_DN
    k_pos_1_s: float = 0.3125        # position-hold gain (hold, take-off, land to a point): slow and
                                     # without overshoot, as PX4's smoothed position modes are
    # --- px4 model: effective gains at PX4's defaults (mc_pos_control, simulator_sih), fitted
    # to PX4 1.16 SITL's measured step response (sitl_stub.params.FIT_SCALE maps parameters)
    vel_p_acc_1_s: float = 2.005     # MPC_XY_VEL_P_ACC 1.8 x 1.114
    vel_i_acc_1_s2: float = 0.37     # MPC_XY_VEL_I_ACC 0.4 x 0.925
    vel_d_acc: float = 0.201         # MPC_XY_VEL_D_ACC 0.2
    z_vel_p_acc_1_s: float = 4.0     # MPC_Z_VEL_P_ACC
    z_vel_i_acc_1_s2: float = 2.0    # MPC_Z_VEL_I_ACC
    tilt_max_deg: float = 41.1       # MPC_TILTMAX_AIR 45 x 0.913: horizontal acceleration <= g tan(tilt)
    att_tau_s: float = 0.245         # attitude and thrust lag (fitted)
    drag_1_s: float = 1.0            # SIH_KDV / SIH_MASS: linear drag, 1/s, against air-relative velocity
    a_max_z_m_s2: float = 7.5        # vertical: (hover - MPC_THR_MIN) / hover * g down; the same up
    # --- paper model (eq. 1-2)
    a_max_m_s2: float = 5.0          # horizontal acceleration limit
    tau_s: float = 0.8               # first-order velocity response
    wind_drag_1_s: float = 0.0       # paper model: how strongly wind pushes the vehicle (0: none)

    @classmethod
    def paper(cls, a_max_m_s2: float = 5.0, v_max_m_s: float = 10.0, **kw: Any) -> VehicleParams:
        return cls(model="paper", a_max_m_s2=a_max_m_s2, v_max_m_s=v_max_m_s, a_max_z_m_s2=3.0, **kw)

    @property
    def a_tilt_m_s2(self) -> float | np.ndarray:
        """Horizontal acceleration the tilt limit allows (PositionControl's limitTilt)."""
        out: float | np.ndarray = G_M_S2 * np.tan(np.radians(self.tilt_max_deg))
        return out


@dataclass(frozen=True)
class State:
    pos_ned_m: np.ndarray            # (n, 3)
    vel_ned_m_s: np.ndarray          # (n, 3)
    acc_ned_m_s2: np.ndarray | None = None   # (n, 3) thrust acceleration after the attitude lag (px4)
    vel_int_m_s2: np.ndarray | None = None   # (n, 3) the velocity loop's integral (px4)

    @classmethod
    def at_rest(cls, n: int) -> State:
        return cls(np.zeros((n, 3)), np.zeros((n, 3)))

    @property
    def on_ground(self) -> np.ndarray:
        """(n,) bool: touching the ground (z >= 0, NED down) and not climbing."""
        return (self.pos_ned_m[:, 2] >= -1e-6) & (self.vel_ned_m_s[:, 2] >= -1e-6)


@dataclass(frozen=True)
class Command:
    """Setpoints per vehicle: a position setpoint where finite (hold, take-off, land to a
    point), plus a velocity setpoint (feed-forward when a position is given)."""
    pos_sp_ned_m: np.ndarray         # (n, 3), NaN where not used
    vel_sp_ned_m_s: np.ndarray       # (n, 3)

    @classmethod
    def velocity(cls, vel_ned_m_s: np.ndarray) -> Command:
        v = np.asarray(vel_ned_m_s, float)
        return cls(np.full_like(v, np.nan), v)


def cruising(state: State, p: VehicleParams) -> State:
    """The state with the px4 model's loop settled at its velocity (thrust and integral
    holding the drag), as a vehicle already flying there; unchanged for the paper model."""
    if p.model != "px4":
        return state
    hold = _col(p.drag_1_s) * state.vel_ned_m_s
    return replace(state, acc_ned_m_s2=hold.copy(), vel_int_m_s2=hold.copy())


def velocity_setpoint(state: State, cmd: Command, p: VehicleParams) -> np.ndarray:
    """(n, 3) velocity the controller tracks: position error through k_pos where a position
    setpoint is given, then limited like PX4's (horizontal norm, up and down separately)."""
    err = cmd.pos_sp_ned_m - state.pos_ned_m
    v = cmd.vel_sp_ned_m_s + _col(p.k_pos_1_s) * np.where(np.isnan(err), 0.0, err)
    _limit_xy(v, p.v_max_m_s)
    np.clip(v[:, 2], -np.asarray(p.v_up_max_m_s), np.asarray(p.v_down_max_m_s), out=v[:, 2])
    out: np.ndarray = v
    return out


def step(state: State, cmd: Command, dt_s: float, p: VehicleParams = VehicleParams(),
         wind_ned_m_s: np.ndarray | None = None, armed: np.ndarray | None = None) -> State:
    """Advance every vehicle by dt_s under p.model's velocity control (module docstring).

    armed (n,) bool: a disarmed vehicle has no thrust (it falls to and rests on the
    ground, its controller reset). Ground contact stops a vehicle at z = 0.
    """
    vel0 = state.vel_ned_m_s
    thrust: np.ndarray | None
    vint: np.ndarray | None
    if p.model == "px4":
        acc, thrust, vint = _px4_acceleration(state, cmd, dt_s, p, wind_ned_m_s)
    else:
        acc = velocity_setpoint(state, cmd, p)
        acc -= vel0
        acc *= 1.0 / p.tau_s                                              # eq. 1 under a first-order loop
        _limit_xy(acc, p.a_max_m_s2)                                      # eq. 2
        np.clip(acc[:, 2], -p.a_max_z_m_s2, p.a_max_z_m_s2, out=acc[:, 2])
        if wind_ned_m_s is not None and p.wind_drag_1_s > 0:
            acc += p.wind_drag_1_s * (np.asarray(wind_ned_m_s, float) - vel0)
        thrust, vint = None, None
    if armed is not None and not armed.all():
        acc[~armed] = (0.0, 0.0, G_M_S2)                                  # unpowered: gravity only
        if thrust is not None and vint is not None:
            thrust[~armed] = 0.0
            vint[~armed] = 0.0
    vel = vel0 + acc * dt_s
    if p.model != "px4":
        _limit_xy(vel, p.v_max_m_s)                                       # eq. 2
    pos = state.pos_ned_m + (0.5 * dt_s) * (vel0 + vel)
    ground = pos[:, 2] >= 0.0
    if ground.any():
        pos[ground, 2] = 0.0
        vel[ground & (vel[:, 2] > 0), 2] = 0.0
        if armed is not None:
            rest = ground & ~armed
            vel[rest] = 0.0                                               # resting on the ground
    return replace(state, pos_ned_m=pos, vel_ned_m_s=vel, acc_ned_m_s2=thrust, vel_int_m_s2=vint)


# (id(params), n) -> (params, arrays): built once, not per step
_GAINS: dict[tuple[int, int], tuple[VehicleParams, tuple[np.ndarray, ...]]] = {}


def _gains(p: VehicleParams, n: int) -> tuple[np.ndarray, ...]:
    """p's px4-model gains as arrays for n vehicles: kp, ki (n, 3), kd (n, 1), tilt
    acceleration (n,), vertical limit (n,), drag (n, 1), 2 / P (n, 1), attitude tau (n, 1)."""
    hit = _GAINS.get((id(p), n))
    if hit is not None and hit[0] is p:
        return hit[1]
    kp = np.column_stack([_vec(p.vel_p_acc_1_s, n), _vec(p.vel_p_acc_1_s, n), _vec(p.z_vel_p_acc_1_s, n)])
    ki = np.column_stack([_vec(p.vel_i_acc_1_s2, n), _vec(p.vel_i_acc_1_s2, n), _vec(p.z_vel_i_acc_1_s2, n)])
    arrays = (kp, ki, _vec(p.vel_d_acc, n)[:, None], _vec(p.a_tilt_m_s2, n).copy(), _vec(p.a_max_z_m_s2, n).copy(),
              _vec(p.drag_1_s, n)[:, None], (2.0 / kp[:, 0])[:, None], _vec(p.att_tau_s, n)[:, None])
    if len(_GAINS) > 64:
        _GAINS.clear()
    _GAINS[(id(p), n)] = (p, arrays)
    return arrays


def _px4_acceleration(state: State, cmd: Command, dt_s: float, p: VehicleParams,
                      wind: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(acceleration, thrust acceleration, integral), each (n, 3): PX4's PID velocity loop
    (PositionControl::_velocityControl), its tilt limit and anti-windup, then the attitude
    lag and SIH's linear drag (docs/px4-behaviour.md, "Velocity response")."""
    vel = state.vel_ned_m_s
    n = len(vel)
    kp, ki, kd, a_tilt, az_max, drag_k, arw_k, tau = _gains(p, n)
    thrust = np.zeros((n, 3)) if state.acc_ned_m_s2 is None else state.acc_ned_m_s2
    vint = np.zeros((n, 3)) if state.vel_int_m_s2 is None else state.vel_int_m_s2.copy()
    drag = drag_k * (vel if wind is None else vel - np.asarray(wind, float))
    err = velocity_setpoint(state, cmd, p) - vel
    np.clip(vint[:, 2], -G_M_S2, G_M_S2, out=vint[:, 2])
    acc_sp = err * kp + vint
    acc_sp[:, :2] -= (thrust[:, :2] - drag[:, :2]) * kd                 # D on the measured acceleration
    acc_cmd = acc_sp.copy()
    _limit_xy(acc_cmd, a_tilt)                                            # tilt limit
    np.clip(acc_cmd[:, 2], -az_max, az_max, out=acc_cmd[:, 2])
    # tracking anti-windup (PositionControl: gain 2 / P) horizontally, a frozen integral
    # vertically when saturated
    sat = (acc_sp[:, 0] ** 2 + acc_sp[:, 1] ** 2) > (acc_cmd[:, 0] ** 2 + acc_cmd[:, 1] ** 2)
    if sat.any():
        err[sat, :2] -= arw_k[sat] * (acc_sp[sat, :2] - acc_cmd[sat, :2])
    zsat = ((acc_sp[:, 2] <= -az_max) & (err[:, 2] <= 0)) | ((acc_sp[:, 2] >= az_max) & (err[:, 2] >= 0))
    err[zsat, 2] = 0.0
    vint += err * ki * dt_s
    thrust = thrust + np.minimum(1.0, dt_s / tau) * (acc_cmd - thrust)   # attitude / thrust lag
    return thrust - drag, thrust, vint


def measure(state: State, rng: np.random.Generator, pos_sigma_m: float = 0.2,
            vel_sigma_m_s: float = 0.1) -> State:
    """A noisy estimate of the state (the paper's sigma 0.2 m and 0.1 m/s by default)."""
    return State(state.pos_ned_m + rng.normal(0.0, pos_sigma_m, state.pos_ned_m.shape),
                 state.vel_ned_m_s + rng.normal(0.0, vel_sigma_m_s, state.vel_ned_m_s.shape),
                 state.acc_ned_m_s2, state.vel_int_m_s2)


def _vec(x: Gain, n: int) -> np.ndarray:
    """A gain as an (n,) array (a float for all, or one per vehicle)."""
    return np.broadcast_to(np.asarray(x, float), (n,))


def _col(x: Gain) -> np.ndarray:
    """A gain ready to scale (n, 3) rows: a float stays, an (n,) array becomes (n, 1)."""
    a = np.asarray(x, float)
    return a[:, None] if a.ndim == 1 else a


def _limit_xy(v: np.ndarray, limit: Gain) -> None:
    """Scale the horizontal part of each row of v (in place) down to a norm of at most limit
    (a float, or one per row)."""
    lim = np.broadcast_to(np.asarray(limit, float), (len(v),))
    n2 = v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1]
    over = n2 > lim * lim
    if over.any():
        v[over, :2] *= (lim[over] / np.sqrt(n2[over]))[:, None]

