"""In-process simulation of a mission (section 4): the vehicle model the stub flies (px4wire.physics, pure
step) on a 1 ms physics step (sim.dt_s; the paper gives none), sensor noise, the moving and the pop-up obstacle, and the
same control step as `gcs fly`. Deterministic for a seed."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from gcs.control import formation_level as fl
from gcs.control.step import (
    CtrlState,
    Diag,
    Gains,
    Obstacles,
    empty_state,
    initial_state,
    kernel_inputs,
    resync,
    typed_state,
)
from gcs.errors import GcsError
from gcs.mission import Mission
from gcs.planning.formation import PathTables, plan_tables, replan_tables
from gcs.sim.result import SimResult
from px4wire import physics


def warm(duration_s: float = 1.0) -> float:
    """Plan and fly the bundled paper mission for duration_s and measure it, so that every
    kernel (the planner's, the control law's, the simulation's, the metrics' encounter test)
    is compiled, or loaded from numba's disk cache, in this process; the seconds it took."""
    import time

    from gcs import mission
    from gcs.sim import metrics

    t0 = time.perf_counter()
    m = mission.load("paper")
    metrics.method_metrics(simulate(m, "improved", control_rate_hz=50.0, duration_s=duration_s), m, 10.0)
    return time.perf_counter() - t0


def simulate(mission: Mission, method: str = "improved", seed: int | None = None, control_rate_hz: float | None = None,
             dt_s: float | None = None, duration_s: float | None = None, vehicle: str = "px4", start: str = "mission",
             formation_level: str | None = None, laws: str = "ours") -> SimResult:
    """Fly `mission` in process with `method`; control at control_rate_hz (default the
    mission's), physics every dt_s (default the mission's sim.dt_s, 1 ms; control at
    control.rate_hz), in the compiled loop of gcs.sim._kernel (tests/oracle/sim.py is the
    same loop in numpy, from the same draws, that it is tested against). vehicle
    "px4" (default) flies px4wire.physics' PX4-like model, so that sim predicts flight;
    "paper" the paper's double integrator (eq. 1-2): x' = v, v' = u, |u| <= a_max, |v| <=
    v_max (the mission's), u driving v to V_out within one control period.
    laws "ours" (default) flies the controller as gcs fly does; "printed" the paper's laws
    exactly as printed (Gains.printed; no formation level, no clearance margin, no
    tracking stage).
    start "mission" (default) starts every vehicle at its velocity_m_s (the paper's initial
    conditions, section 4); "hover" at rest, as gcs fly starts the formation after takeoff.
    The run lasts until the formation has arrived (every vehicle settled at its slot at the
    goal, gcs.control.formation_level.at_goal_slots) or the duration (default the mission's
    sim.duration_s) is over, whichever comes first: SimResult.arrived_s says which.
    formation_level: the formation-level layer's mode (default the mission's
    control.formation_level; gcs.control.formation_level.MODES)."""
    run = prepare_run(mission, method, seed, control_rate_hz, dt_s, duration_s, vehicle, start, formation_level, laws)
    _loop_compiled(run)
    return run.res


def prepare_run(mission: Mission, method: str = "improved", seed: int | None = None,
                control_rate_hz: float | None = None, dt_s: float | None = None, duration_s: float | None = None,
                vehicle: str = "px4", start: str = "mission", formation_level: str | None = None,
                laws: str = "ours") -> _Run:
    """simulate's set-up, its arguments checked: the run's plan, gains, draws and initial
    state, before the first step (also the start of the numpy loop in tests/oracle/sim.py)."""
    if vehicle not in ("px4", "paper"):
        raise ValueError(f"unknown vehicle model {vehicle!r} (px4 or paper)")
    if laws not in ("ours", "printed"):
        raise ValueError(f"unknown laws {laws!r} (ours or printed)")
    if laws == "printed":
        mission = replace(mission, control=replace(mission.control, formation_level="off", clearance_m=0.0))
        formation_level = "off"
    if start not in ("mission", "hover"):
        raise ValueError(f"unknown start {start!r} (mission or hover)")
    seed = mission.noise.seed if seed is None else seed
    rate = control_rate_hz or mission.control.rate_hz
    dt = dt_s or mission.sim.dt_s
    duration = duration_s or mission.sim.duration_s
    every = max(1, int(round(1.0 / (rate * dt))))
    n, leader = len(mission.vehicles), mission.leader_index
    offsets = mission.offsets_sf_m
    alt = np.array([v.altitude_m for v in mission.vehicles])
    tables = plan_tables(mission, offsets)
    pos0 = np.array([v.position_m for v in mission.vehicles])
    vel0 = np.array([v.velocity_m_s for v in mission.vehicles]) * (start == "mission")
    g = Gains.of(mission)
    clearance = mission.control.clearance_m
    if laws == "printed":
        g = g.printed()
    run = _Run(mission, method, g, np.random.default_rng(seed), offsets, alt, leader, dt, every,
               int(round(duration / dt)), SimResult(method, seed, rate, tables=[(0.0, tables)]),
               physics.State(np.column_stack([pos0, -alt]), np.column_stack([vel0, np.zeros(n)])),
               initial_state(tables, pos0, vel0, mission.control.l1_m), vel0.copy(), tables,
               Obstacles.of(mission.obstacles, mission.moving_obstacles, clearance),
               sorted(mission.popup_obstacles, key=lambda o: o.known_at_s), vehicle, clearance,
               fl.of_mission(mission, formation_level), max(1, int(round(fl.UPDATE_S * rate))))
    run.state = physics.cruising(run.state, run.vp)
    return run


@dataclass
class _Run:
    """What a simulation carries from step to step."""
    mission: Mission
    method: str
    g: Gains
    rng: np.random.Generator
    offsets: np.ndarray
    alt: np.ndarray
    leader: int
    dt: float
    every: int
    steps: int
    res: SimResult
    state: physics.State
    cst: CtrlState
    v_out: np.ndarray
    tables: PathTables
    obs: Obstacles
    pending: list                          # pop-up obstacles not yet known, by known_at_s
    vehicle: str = "px4"                   # px4wire.physics model
    clearance_m: float = 0.0               # the controller's margin outside safe radii
    level: fl.FormationLevel | None = None  # the formation-level layer (gcs.control.formation_level)
    level_every: int = 10                  # its decisions every this many control ticks
    settled_s: float = 0.0                 # how long the formation has been at its goal slots

    @property
    def vp(self) -> physics.VehicleParams:
        if self.vehicle == "px4":
            return physics.VehicleParams()
        lim = self.mission.limits        # eq. 1-2: u = (V_out - v) / T capped at a_max, T the control period
        return physics.VehicleParams.paper(a_max_m_s2=lim.a_max_m_s2, v_max_m_s=lim.v_max_m_s,
                                           tau_s=self.every * self.dt)

    @property
    def wind(self) -> np.ndarray:
        """(3,) NED steady wind (sim.wind_m_s): the PX4-like vehicle's drag acts on the air-relative velocity."""
        return np.array([*self.mission.sim.wind_m_s, 0.0])

    @property
    def sigmas(self) -> tuple[float, float]:
        return self.mission.noise.position_sigma_m, self.mission.noise.velocity_sigma_m_s

    def events_until(self, t: float) -> None:
        """Pop-up obstacles known by t: re-plan and find everybody's progress again."""
        while self.pending and self.pending[0].known_at_s <= t:
            pop = self.pending.pop(0)
            s_old = float(self.tables.s_m[self.cst.idx[self.leader]])
            sidestep = None if self.level is None else self.level.held_shift(s_old)   # one under way
            self.tables, self.obs = _replan(self.mission, self.state, self.tables, self.obs, self.leader,
                                            self.offsets, t, pop, self.res, self.clearance_m, sidestep)
            self.cst = resync(self.tables, self.state.pos_ned_m[:, :2], self.cst)
            if self.level is not None:
                moved = float(self.tables.s_m[self.cst.idx[self.leader]]) - s_old
                self.level.replanned(None if sidestep is None else moved)
                self.level.known(fl.static_of(self.mission.obstacles_known_at(t), self.mission.control.clearance_m,
                                              self.mission.fence_m))

    def next_event_s(self) -> float:
        return self.pending[0].known_at_s if self.pending else np.inf

    def decide(self, t: float, pos: np.ndarray, vel: np.ndarray, cst: CtrlState) -> tuple[CtrlState, bool]:
        """The formation-level layer's decision at t on the true state pos, vel (n, 2): the
        pace into self.g, a sidestep into self.tables (cst resynchronised onto them). Returns
        (cst, whether the formation has arrived)."""
        assert self.level is not None
        active = np.ones(len(pos), bool)
        heading = float(cst.lead_heading_rad[self.leader]) if self.method == "traditional" else None
        dec, new = self.level.update(t, pos, self.tables, cst.idx, active, heading)
        if new is not None:
            self.tables = new
            cst = resync(new, pos, cst)
            self.res.tables.append((t, new))
            self.res.events.append((t, f"the formation sidesteps {fl.describe(dec)}"))
        self.g, self.obs = fl.applied(dec, self.level.pace, self.g, self.obs)
        self.res.pace.append((t, self.level.pace, dec.lag_pace, dec.cleared, dec.margin_m))
        at_goal = fl.at_goal_slots(pos, vel, self.tables, active, self.leader, self.offsets, heading,
                                   int(cst.idx[self.leader]))
        self.settled_s = self.settled_s + fl.UPDATE_S if at_goal else 0.0
        arrived = self.settled_s >= fl.ARRIVED_HOLD_S - 1e-9
        if arrived:
            self.res.arrived_s = t
            self.res.events.append((t, "the formation has arrived: every vehicle settled at its slot at the goal"))
        return cst, arrived


def _loop_compiled(r: _Run) -> None:
    """The same loop in gcs.sim._kernel.run, called once per stretch between events."""
    from gcs.sim import _kernel as _simkernel

    n, m = len(r.alt), r.mission
    ticks = r.steps // r.every + 1
    # the draws in the order tests/oracle/sim.py draws them
    noise = _simkernel.Noise(r.rng.standard_normal((ticks, 2, n, 2)), *r.sigmas)
    res = r.res
    res.t_s, res.cross_m, res.avoid_m_s = np.empty(ticks), np.empty((ticks, n)), np.empty((ticks, n))
    res.pos_m, res.vel_m_s, res.cmd_m_s, res.zeta_m = (np.empty((ticks, n, 2)) for _ in range(4))
    res.moving_m = np.empty((ticks, len(m.moving_obstacles), 2))
    res.max_accel_m_s2 = np.zeros(n)
    trace = _simkernel.Trace(res.t_s, res.pos_m, res.vel_m_s, res.cmd_m_s, res.zeta_m, res.cross_m, res.moving_m,
                             res.avoid_m_s, res.max_accel_m_s2)
    s = r.state
    body = _simkernel.Bodies(s.pos_ned_m.copy(), s.vel_ned_m_s.copy(),
                             np.zeros((n, 3)) if s.acc_ned_m_s2 is None else s.acc_ned_m_s2.copy(),
                             np.zeros((n, 3)) if s.vel_int_m_s2 is None else s.vel_int_m_s2.copy(),
                             np.zeros(n), r.v_out.astype(float).copy(), (-r.alt).astype(float))
    ctrl = _ctrl_arrays(r.cst, r.v_out)
    scratch = empty_state(n)
    diag = Diag(np.empty((n, 2)), np.empty(n), np.empty((n, 2)))
    plant = _simkernel.Plant(r.steps, r.every, r.dt, _simkernel.phys_record(r.vp), r.wind)
    adjacency, offsets = np.ascontiguousarray(m.adjacency, float), np.ascontiguousarray(r.offsets, float)
    k, decided, period = 0, -1, r.every * r.level_every
    while k <= r.steps:
        t_event = r.next_event_s()
        k_end = r.steps + 1
        if np.isfinite(t_event):                          # stop before the first tick at or after it
            tick = int(np.ceil(t_event / (r.every * r.dt) - 1e-9))
            k_end = min(k_end, max(tick * r.every, k))
        if k_end == k:                                    # at the event's tick: re-plan, then go on
            r.state = physics.State(body.pos_ned_m.copy(), body.vel_ned_m_s.copy(), body.thrust_m_s2.copy(),
                                    body.vel_int_m_s2.copy())
            r.cst = ctrl
            r.events_until(k * r.dt)
            ctrl = _ctrl_arrays(r.cst, ctrl.v_out_m_s)
            continue
        if k % period == 0 and decided < k:               # the formation level's decision
            decided = k
            cst, arrived = r.decide(k * r.dt, body.pos_ned_m[:, :2].copy(), body.vel_ned_m_s[:, :2].copy(), ctrl)
            ctrl = _ctrl_arrays(cst, ctrl.v_out_m_s)
            if arrived:
                res.truncate(k // r.every)
                break
        k_end = min(k_end, (k // period + 1) * period)
        paths, obs, gains = kernel_inputs(r.tables, r.obs, r.g)
        law = _simkernel.Law(paths, obs, gains, r.method == "traditional", adjacency, offsets, r.leader)
        k = _simkernel.run(k, k_end, plant, law, body, noise, ctrl, scratch, diag, trace)
    r.state = physics.State(body.pos_ned_m, body.vel_ned_m_s, body.thrust_m_s2, body.vel_int_m_s2)


def _ctrl_arrays(cst: CtrlState, v_out: np.ndarray) -> CtrlState:
    """The controller state as the compiled loop updates it in place (its own arrays, typed)."""
    return typed_state(cst._replace(v_out_m_s=v_out))


def _replan(mission: Mission, state, tables: PathTables, obs: Obstacles, leader: int, offsets, t: float, pop,
            res: SimResult, clearance_m: float, sidestep=None):
    """The pop-up obstacle is known: the leader plans again from where it is (docs/paper-reading.md §4),
    the new paths keeping the formation's shift and the sidestep under way (FormationLevel.held_shift)."""
    known = mission.obstacles_known_at(t)
    obs = Obstacles.of(known, mission.moving_obstacles, clearance_m)
    try:
        new = replan_tables(mission, tables.leader, state.pos_ned_m[leader, :2], known, offsets, tables, sidestep)
    except GcsError as e:
        res.events.append((t, f"re-plan for {pop.id} failed, keeping the old path: {e}"))
        return tables, obs
    res.tables.append((t, new))
    res.events.append((t, f"{pop.id} known: re-planned from ({state.pos_ned_m[leader, 0]:.1f}, "
                          f"{state.pos_ned_m[leader, 1]:.1f}) m, {new.leader.length_m:.0f} m to go"))
    return new, obs
