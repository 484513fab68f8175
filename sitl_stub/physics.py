"""The vehicle model: the paper's double integrator (eq. 1-2) under a PX4-like velocity
controller. Pure functions over arrays shaped (n_vehicles, 3), local NED, metres and
seconds; no I/O. gcs.sim and the MAVLink stub both step vehicles with `step`.

Each vehicle's local frame has its origin on the ground at its spawn point (z = 0 is
the ground, down positive), as PX4's EKF origin is where it powered on.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class VehicleParams:
    a_max_m_s2: float = 5.0          # horizontal acceleration limit (eq. 2)
    v_max_m_s: float = 10.0          # horizontal speed limit (eq. 2)
    tau_s: float = 0.8               # first-order velocity response (PX4 SIH: ~2.5 of 3 m/s in 5 s from hover under MPC_ACC limits)
    a_max_z_m_s2: float = 3.0        # vertical acceleration limit
    v_up_max_m_s: float = 3.0        # PX4 MPC_Z_VEL_MAX_UP
    v_down_max_m_s: float = 1.5      # PX4 MPC_Z_VEL_MAX_DN
    k_pos_1_s: float = 0.3125        # position-hold gain: 1 / (4 tau), critically damped with tau, so a
                                     # take-off or hold settles without overshoot, as PX4's does
    wind_drag_1_s: float = 0.0       # how strongly wind pushes the vehicle (0: no wind effect)


@dataclass(frozen=True)
class State:
    pos_ned_m: np.ndarray            # (n, 3)
    vel_ned_m_s: np.ndarray          # (n, 3)

    @classmethod
    def at_rest(cls, n: int) -> "State":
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
    def velocity(cls, vel_ned_m_s: np.ndarray) -> "Command":
        v = np.asarray(vel_ned_m_s, float)
        return cls(np.full_like(v, np.nan), v)


def velocity_setpoint(state: State, cmd: Command, p: VehicleParams) -> np.ndarray:
    """(n, 3) velocity the controller tracks: position error through k_pos where a position
    setpoint is given, then limited like PX4's (horizontal norm, up and down separately)."""
    err = cmd.pos_sp_ned_m - state.pos_ned_m
    v = cmd.vel_sp_ned_m_s + p.k_pos_1_s * np.where(np.isnan(err), 0.0, err)
    _limit_xy(v, p.v_max_m_s)
    np.clip(v[:, 2], -p.v_up_max_m_s, p.v_down_max_m_s, out=v[:, 2])
    return v


def step(state: State, cmd: Command, dt_s: float, p: VehicleParams = VehicleParams(),
         wind_ned_m_s: np.ndarray | None = None, armed: np.ndarray | None = None) -> State:
    """Advance every vehicle by dt_s: x' = v, v' = u (eq. 1) with u the first-order
    response to the velocity setpoint, |u_xy| <= a_max, |v_xy| <= v_max (eq. 2).

    armed (n,) bool: a disarmed vehicle has no thrust (it falls to and rests on the
    ground). Ground contact stops a vehicle at z = 0.
    """
    vel0 = state.vel_ned_m_s
    acc = velocity_setpoint(state, cmd, p)
    acc -= vel0
    acc *= 1.0 / p.tau_s
    _limit_xy(acc, p.a_max_m_s2)
    np.clip(acc[:, 2], -p.a_max_z_m_s2, p.a_max_z_m_s2, out=acc[:, 2])
    if wind_ned_m_s is not None and p.wind_drag_1_s > 0:
        acc += p.wind_drag_1_s * (np.asarray(wind_ned_m_s, float) - vel0)
    if armed is not None and not armed.all():
        acc[~armed] = (0.0, 0.0, 9.81)                                    # unpowered: gravity only
    vel = vel0 + acc * dt_s
    _limit_xy(vel, p.v_max_m_s)
    pos = state.pos_ned_m + (0.5 * dt_s) * (vel0 + vel)
    ground = pos[:, 2] >= 0.0
    if ground.any():
        pos[ground, 2] = 0.0
        vel[ground & (vel[:, 2] > 0), 2] = 0.0
        if armed is not None:
            vel[ground & ~armed] = 0.0                                    # resting on the ground
    return replace(state, pos_ned_m=pos, vel_ned_m_s=vel)


def measure(state: State, rng: np.random.Generator, pos_sigma_m: float = 0.2,
            vel_sigma_m_s: float = 0.1) -> State:
    """A noisy estimate of the state (the paper's sigma 0.2 m and 0.1 m/s by default)."""
    return State(state.pos_ned_m + rng.normal(0.0, pos_sigma_m, state.pos_ned_m.shape),
                 state.vel_ned_m_s + rng.normal(0.0, vel_sigma_m_s, state.vel_ned_m_s.shape))


def _limit_xy(v: np.ndarray, limit: float) -> None:
    """Scale the horizontal part of each row of v (in place) down to a norm of at most limit."""
    n2 = v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1]
    over = n2 > limit * limit
    if over.any():
        v[over, :2] *= (limit / np.sqrt(n2[over]))[:, None]
