"""The formation phase's control in flight, tick by tick: the control step (eq. 13-25,
gcs.control.step, the very one gcs.sim runs), the tracking stage that closes the loop on
measured velocity (gcs.control.track), and the braking guard again on the setpoints, with a
vehicle fitted slower than the model braked earlier (gcs.control.response). No I/O: the
measured state in, the horizontal setpoints out."""

from __future__ import annotations

from collections.abc import Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from gcs.control import formation_level as fl
from gcs.control._kernel import formation_error
from gcs.control.response import GuardResponse
from gcs.control.step import Diag, Gains, Obstacles, control_step, guard, initial_state, resync
from gcs.control.track import track
from gcs.control.velocity_bias import VelocityBias
from gcs.mission import Mission
from gcs.planning.formation import PathTables, plan_tables

if TYPE_CHECKING:
    from gcs.mission import Obstacle

class FormationControl:
    """tables: the planned paths; pos_xy, vel_xy (n, 2) NED m, m/s: the state the formation
    starts from; response: each vehicle's fitted velocity response (kept by the flight)."""

    def __init__(self, mission: Mission, gains: Gains, tables: PathTables, pos_xy: np.ndarray, vel_xy: np.ndarray,
                 response: GuardResponse):
        self.m, self.gains, self.tables, self.response = mission, gains, tables, response
        self.rate = mission.control.rate_hz
        self.leader = mission.leader_index
        self.offsets = mission.offsets_sf_m
        self.cst = initial_state(tables, pos_xy, vel_xy, gains.l1_m)
        self.obs = Obstacles.of(mission.obstacles, mission.moving_obstacles, mission.control.clearance_m)
        self.track_i = np.zeros(len(pos_xy))     # gcs.control.track's integral
        self.sp = vel_xy.copy()                  # the last horizontal setpoint (n, 2), the laws' own
        self.bias = VelocityBias(len(pos_xy), mission.control.velocity_bias_tau_s)
        self.speed_scale = 1.0                   # the formation's speed, ramped to zero once it has arrived
        self.level = fl.of_mission(mission)      # the formation level (gcs.control.formation_level)
        self.next_decision_s = 0.0
        self.settled_s = 0.0                     # how long every vehicle has been at its goal slot
        self.sidestepped: list[tuple[float, PathTables]] = []   # (formation time, tables) of each sidestep
        # the decisions run in a worker thread: a search for a sidestep can take a few hundred
        # ms, and the setpoint stream must never wait on it (one stalled it 0.26 s on the stub)
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="formation-level")
        self._job: tuple[Future, PathTables] | None = None     # (the decision under way, the tables it is on)

    def step(self, tm_s: float, pos_xy: np.ndarray, vel_xy: np.ndarray, adjacency: np.ndarray,
             fresh: np.ndarray, stopping: bool) -> tuple[np.ndarray, Diag, list[str]]:
        """One tick at tm_s (s since the formation started): (V_out (n, 2), the control step's
        diagnostics, the response fit's notes); the setpoint is left in self.sp. fresh (n,)
        bool: whose velocity sample the tracking stage may act on. stopping: the formation
        has arrived and stops on its paths with avoidance still on, its speed ramped to zero
        at the setpoint's slew rate (a straight-line stop from a turn near an obstacle ran
        UAV1 inside O2's safe radius)."""
        gains, dt = self.gains, 1.0 / self.rate
        notes: list[str] = []
        vel_xy = vel_xy - self.bias.update(pos_xy, vel_xy, dt, fresh)     # the velocity the positions show
        if not stopping:
            notes += self._decide(tm_s, pos_xy, fresh)
            gains = self.gains
        if stopping:
            self.speed_scale = max(0.0, self.speed_scale - gains.track_slew_m_s2 / gains.v_des / self.rate)
            gains = replace(gains, speed_scale=self.speed_scale)
        v_out, self.cst, diag = control_step(tm_s, pos_xy, vel_xy, self.cst, self.tables, self.obs, gains, adjacency,
                                             self.offsets, self.leader, dt)
        self.sp, self.track_i = track(v_out, vel_xy, self.track_i, self.sp, gains, dt, fresh)
        # again, after tracking; a vehicle fitted slower than the model is braked earlier
        self.sp = guard(tm_s, self.sp, pos_xy, vel_xy, self.obs, gains, response_s=self.response.response_s)
        notes += self.response.step(self.sp, vel_xy, dt, fresh)
        return v_out, diag, notes

    @property
    def setpoint(self) -> np.ndarray:
        """(n, 2) the horizontal setpoint to send: the laws' plus each vehicle's velocity-estimate
        error, which PX4's loop, tracking its estimate, takes off again (gcs.control.velocity_bias)."""
        out: np.ndarray = self.sp + self.bias.bias_m_s
        return out

    def shape_error(self, pos_xy: np.ndarray, adjacency: np.ndarray) -> np.ndarray:
        """zeta (n, 2) against the mission's own shape (eq. 15 on d_0i), the figure recorded and
        reported, as gcs.sim records it; the control step's diag holds it against the shape
        its paths draw (docs/paper-reading.md §6), which differs on a fold's bridge. Compiled
        (gcs.control._kernel.formation_error), the one gcs.sim records with."""
        tx, ty = self.tables.tangents[self.leader, self.cst.idx[self.leader]]
        out = np.empty((len(pos_xy), 2))
        formation_error(np.ascontiguousarray(pos_xy, float), self.leader, float(tx), float(ty),
                        np.ascontiguousarray(self.offsets[:, :2], float), np.ascontiguousarray(adjacency, float), out)
        return out

    def _decide(self, tm_s: float, pos_xy: np.ndarray, active: np.ndarray) -> list[str]:
        """The formation level (gcs.control.formation_level), every tick: a decision done in
        the worker is applied (the pace into the gains, the moving obstacles' field reach into
        the obstacles, a sidestep into the tables, unless the tables changed meanwhile), and
        every fl.UPDATE_S the next one is started on this tick's state."""
        notes: list[str] = []
        if self._job is not None and self._job[0].done():
            fut, based_on = self._job
            self._job = None
            dec, new = fut.result()
            self.gains, self.obs = fl.applied(dec, self.level.pace, self.gains, self.obs)
            if new is not None and self.tables is based_on:
                self.swap(new, pos_xy, replanned=False)
                self.sidestepped.append((tm_s, new))
                notes.append(f"the formation sidesteps {fl.describe(dec)}")
        if self._job is None and tm_s >= self.next_decision_s - 1e-9:
            self.next_decision_s = tm_s + fl.UPDATE_S
            fut = self._pool.submit(self.level.update, tm_s, pos_xy.copy(), self.tables, self.cst.idx.copy(),
                                    np.asarray(active, bool).copy())
            self._job = (fut, self.tables)
        return notes

    def at_goal(self, pos_xy: np.ndarray, vel_xy: np.ndarray, active: np.ndarray) -> bool:
        """Every active vehicle has been settled at its slot at the goal for fl.ARRIVED_HOLD_S
        (gcs.control.formation_level.at_goal_slots); called once per tick."""
        here = fl.at_goal_slots(pos_xy, vel_xy, self.tables, active, self.leader, self.offsets,
                                leader_idx=int(self.cst.idx[self.leader]))
        self.settled_s = self.settled_s + 1.0 / self.rate if here else 0.0
        return self.settled_s >= fl.ARRIVED_HOLD_S - 1e-9

    def progress_m(self) -> tuple[float, float]:
        """(the leader's arc length so far, the path's length), m."""
        return float(self.tables.s_m[self.cst.idx[self.leader]]), float(self.tables.s_m[-1])

    def known(self, obstacles: Iterable[Obstacle]) -> None:
        """Avoid these static obstacles from now on (a pop-up just became known)."""
        reach = self.obs.moving_r_max_m
        obs = list(obstacles)
        self.obs = Obstacles.of(obs, self.m.moving_obstacles, self.m.control.clearance_m)._replace(moving_r_max_m=reach)
        self.level.known(fl.static_of(obs, self.m.control.clearance_m, self.m.fence_m))

    def swap(self, tables: PathTables, pos_xy: np.ndarray, replanned: bool = True, carried: bool = False) -> None:
        """Fly new paths from here (re-planned, or the formation level's sidestep): every
        vehicle re-synchronised onto them; carried: re-planned paths that carry the sidestep
        under way on (gcs.planning.formation.replan_tables)."""
        s_old = float(self.tables.s_m[self.cst.idx[self.leader]])
        self.tables = tables
        self.cst = resync(tables, pos_xy, self.cst)
        if replanned:
            self.level.replanned(float(tables.s_m[self.cst.idx[self.leader]]) - s_old if carried else None)


def plan_and_warm(mission: Mission, offsets: np.ndarray, gains: Gains) -> PathTables:
    """The plan, and one control step, tracking stage and guard on it, so the compiled
    kernels are loaded (or built, the first time on a machine) here, in the worker thread,
    not in the first formation tick (a guard built there stalled the setpoints past
    COM_OF_LOSS_T; the tracking stage's load from the disk cache takes about 0.3 s)."""
    tables = plan_tables(mission, offsets)
    n = len(offsets)
    pos = tables.points_m[:, 0]
    st = initial_state(tables, pos, np.zeros((n, 2)))
    obs = Obstacles.of(mission.obstacles, mission.moving_obstacles)
    v, _, _ = control_step(0.0, pos, np.zeros((n, 2)), st, tables, obs, gains, mission.adjacency, offsets,
                           mission.leader_index, 1.0 / mission.control.rate_hz)
    track(v, np.zeros((n, 2)), np.zeros(n), v, gains, 1.0 / mission.control.rate_hz, np.ones(n, bool))
    guard(0.0, v, pos, np.zeros((n, 2)), obs, gains)
    return tables
