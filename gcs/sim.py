"""In-process simulation of a mission (section 4): the vehicle model of sitl_stub (its pure
step), the paper's 1 ms step, sensor noise, the moving and the pop-up obstacle, and the
same control step as `gcs fly`. Deterministic for a seed."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gcs.control.step import Gains, Obstacles, control_step, initial_state, resync
from gcs.errors import GcsError
from gcs.formation import PathTables, formation_error, plan_tables, replan_tables
from sitl_stub import physics



@dataclass
class SimResult:
    method: str
    seed: int
    control_rate_hz: float
    t_s: np.ndarray = None                 # (T,)
    pos_m: np.ndarray = None               # (T, n, 2) true NED positions
    vel_m_s: np.ndarray = None             # (T, n, 2) true velocities
    cmd_m_s: np.ndarray = None             # (T, n, 2) V_out
    zeta_m: np.ndarray = None              # (T, n, 2) formation error (true positions, leader's SF frame)
    cross_m: np.ndarray = None             # (T, n) distance to own path
    moving_m: np.ndarray = None            # (T, m, 2) moving obstacle centres
    max_accel_m_s2: np.ndarray = None      # (n,) at the physics rate
    tables: list = field(default_factory=list)       # (t_s, PathTables) per plan, first at 0
    events: list = field(default_factory=list)       # (t_s, text)


def simulate(mission, method: str = "improved", seed: int | None = None, control_rate_hz: float | None = None,
             dt_s: float | None = None, duration_s: float | None = None) -> SimResult:
    """Fly `mission` in process with `method`; control at control_rate_hz (default the
    mission's), physics every dt_s (default the mission's, the paper's 1 ms)."""
    seed = mission.noise.seed if seed is None else seed
    rate = control_rate_hz or mission.control.rate_hz
    dt = dt_s or mission.sim.dt_s
    duration = duration_s or mission.sim.duration_s
    every = max(1, int(round(1.0 / (rate * dt))))
    rng = np.random.default_rng(seed)
    g = Gains.of(mission)
    n, leader = len(mission.vehicles), mission.leader_index
    offsets = np.array([v.offset_m[:2] for v in mission.vehicles])
    alt = np.array([v.altitude_m for v in mission.vehicles])
    tables = plan_tables(mission, offsets)
    obs = Obstacles.of(mission.obstacles, mission.moving_obstacles)
    vp = physics.VehicleParams(a_max_m_s2=mission.limits.a_max_m_s2, v_max_m_s=mission.limits.v_max_m_s)
    pos0 = np.array([v.position_m for v in mission.vehicles])
    vel0 = np.array([v.velocity_m_s for v in mission.vehicles])
    state = physics.State(np.column_stack([pos0, -alt]), np.column_stack([vel0, np.zeros(n)]))
    cst = initial_state(tables, pos0, vel0)
    v_out = vel0.copy()
    pending = sorted(mission.popup_obstacles, key=lambda o: o.known_at_s)
    res = SimResult(method, seed, rate, tables=[(0.0, tables)])
    rec = {k: [] for k in ("t", "pos", "vel", "cmd", "zeta", "cross", "moving")}
    max_acc = np.zeros(n)
    pos_sp = np.column_stack([np.full((n, 2), np.nan), -alt])
    steps = int(round(duration / dt))
    sig_p, sig_v = mission.noise.position_sigma_m, mission.noise.velocity_sigma_m_s
    for k in range(steps + 1):
        t = k * dt
        if k % every == 0:
            while pending and pending[0].known_at_s <= t:
                pop = pending.pop(0)
                tables, obs = _replan(mission, state, tables, obs, leader, offsets, t, pop, res)
                cst = resync(tables, state.pos_ned_m[:, :2], cst)
            meas_p = state.pos_ned_m[:, :2] + rng.normal(0.0, sig_p, (n, 2))
            meas_v = state.vel_ned_m_s[:, :2] + rng.normal(0.0, sig_v, (n, 2))
            v_out, cst, diag = control_step(t, meas_p, meas_v, cst, tables, obs, g, mission.adjacency, offsets,
                                            leader, every * dt, method)
            true_p = state.pos_ned_m[:, :2]
            rec["t"].append(t)
            rec["pos"].append(true_p.copy())
            rec["vel"].append(state.vel_ned_m_s[:, :2].copy())
            rec["cmd"].append(v_out.copy())
            rec["zeta"].append(formation_error(true_p, true_p[leader], tables.tangents[leader, cst.idx[leader]],
                                               offsets, mission.adjacency))
            rec["cross"].append(diag.cross_track_m.copy())
            rec["moving"].append(obs.moving_at(t))
        if k == steps:
            break
        vel_sp = np.column_stack([v_out, np.zeros(n)])
        new = physics.step(state, physics.Command(pos_sp, vel_sp), dt, vp)
        max_acc = np.maximum(max_acc, np.linalg.norm(new.vel_ned_m_s[:, :2] - state.vel_ned_m_s[:, :2], axis=1) / dt)
        state = new
    res.t_s = np.array(rec["t"])
    for key, attr in (("pos", "pos_m"), ("vel", "vel_m_s"), ("cmd", "cmd_m_s"), ("zeta", "zeta_m"),
                      ("cross", "cross_m"), ("moving", "moving_m")):
        setattr(res, attr, np.array(rec[key]))
    res.max_accel_m_s2 = max_acc
    return res


def _replan(mission, state, tables: PathTables, obs: Obstacles, leader: int, offsets, t: float, pop, res: SimResult):
    """The pop-up obstacle is known: the leader plans again from where it is (NOTES 4)."""
    known = mission.obstacles_known_at(t)
    obs = Obstacles.of(known, mission.moving_obstacles)
    try:
        new = replan_tables(mission, tables.leader, state.pos_ned_m[leader, :2], known, offsets)
    except GcsError as e:
        res.events.append((t, f"re-plan for {pop.id} failed, keeping the old path: {e}"))
        return tables, obs
    res.tables.append((t, new))
    res.events.append((t, f"{pop.id} known: re-planned from ({state.pos_ned_m[leader, 0]:.1f}, "
                          f"{state.pos_ned_m[leader, 1]:.1f}) m, {new.leader.length_m:.0f} m to go"))
    return new, obs
