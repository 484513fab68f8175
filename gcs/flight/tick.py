"""What `gcs fly` does every control period, phase by phase (gcs.flight.fly streams the result):
the vehicles' state from their links (positions carried forward over their age), the
setpoints (zero while the stream starts, the climb, the formation's control), the
supervisor's checks on links and modes, the safety monitor and its corrections, the
re-plan worker, and the run folder's rows. No sockets: the links' states in, v_cmd out."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from gcs.control.response import GuardResponse
from gcs.control.step import Gains
from gcs.flight.formation_control import FormationControl
from gcs.flight.recorder import Recorder
from gcs.flight.replan_worker import ReplanWorker
from gcs.flight.snapshot import FormationSample, TickSample, frozen
from gcs.flight.supervisor import Action, Phase, Supervisor
from gcs.link.protocol import Link
from gcs.link.vehicle import to_ned
from gcs.mission import Mission
from gcs.planning.formation import PathTables
from gcs.safety import response as safety_response
from gcs.safety.watch import SafetyWatch
from px4wire import px4

CLIMB_GAIN_1_S, CLIMB_MAX_UP_M_S, CLIMB_MAX_DOWN_M_S = 1.0, 2.0, 1.0
TRACK_FRESH_S = 0.1       # mission seconds: an older velocity sample gets no tracking correction


def mission_ages_s(states: list, now: float, k: float) -> np.ndarray:
    """(n,) each state's position age (VehicleState.age_s at time.monotonic() `now`) in
    mission s: real s times the speed factor k."""
    return np.array([s.age_s(now, k) for s in states], float).reshape(-1) * k


class FlightTick:
    """links(): the flight's links now; clock(): mission time now; event(text): the event
    log; apply(actions): the flight carries out the supervisor's actions; k: the speed
    factor (mission s per real s)."""

    def __init__(self, mission: Mission, gains: Gains, sup: Supervisor, rec: Recorder,
                 links: Callable[[], list[Link]], clock: Callable[[], float], event: Callable[[str], None],
                 apply: Callable[[list[Action]], None], k: float):
        self.m, self.gains, self.sup, self.rec, self._links, self.k = mission, gains, sup, rec, links, k
        self.clock, self.event, self.apply = clock, event, apply
        self.n, self.rate = len(mission.vehicles), mission.control.rate_hz
        self.alt = np.array([v.altitude_m for v in mission.vehicles])
        self.offsets = mission.offsets_sf_m
        self.watch = SafetyWatch(mission)
        self.response = GuardResponse([v.id for v in mission.vehicles], gains.response_s, self.rate)
        self.replan = ReplanWorker(mission, self.offsets)
        self.control: FormationControl | None = None
        self.t_formation = 0.0                 # mission time the formation phase began
        self.v_cmd = np.zeros((self.n, 3))     # this tick's setpoints (n, 3) NED m/s
        self.ages_s = np.zeros(self.n)         # each vehicle's position age, mission s
        self.arrived_s: float | None = None   # formation time the formation arrived; None: not (yet)
        self.violations: list[str] = []
        self.warnings: list[str] = []          # predicted violations corrected (gcs.safety.response)

    @property
    def links(self) -> list[Link]:
        return self._links()

    def start_formation(self, tables: PathTables) -> None:
        """The formation phase begins now, from where the vehicles are, on `tables`."""
        pos, vel = self.state()
        self.control = FormationControl(self.m, self.gains, tables, pos[:, :2], vel[:, :2], self.response)
        self.t_formation = self.clock()

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(pos, vel) (n, 3) NED: each position carried forward by its velocity over its
        age (at most flight.stale_state_s), so a late fix does not read as a vehicle
        standing still. Sets self.ages_s (mission s)."""
        to_ned(self.links)
        now = time.monotonic()
        self.ages_s = mission_ages_s([lk.state for lk in self.links], now, self.k)
        pos = np.array([lk.state.pos_ned_m for lk in self.links])
        vel = np.array([lk.state.vel_ned_m_s for lk in self.links])
        return pos + vel * np.minimum(self.ages_s, self.m.flight.stale_state_s)[:, None], vel

    def tick(self) -> None:
        """This period's setpoints into v_cmd, and the tick published to the recorder (a TickSample)."""
        t, phase = self.clock(), self.sup.phase
        pos, vel = self.state()
        vz = np.clip(CLIMB_GAIN_1_S * (-self.alt - pos[:, 2]), -CLIMB_MAX_UP_M_S, CLIMB_MAX_DOWN_M_S)
        zeta = np.zeros((self.n, 2))
        plans: tuple[tuple[float, PathTables], ...] = ()
        formation: FormationSample | None = None
        climbing = np.zeros(self.n, bool)
        if phase == Phase.STREAM:
            # a vehicle already in OFFBOARD and armed climbs while the others are still being
            # switched and armed: held on the ground by zero setpoints it is disarmed by PX4
            # after COM_DISARM_PRFLT (10 s), as one was at 40 % loss and 250 ms, waiting on another
            climbing = np.array([lk.state.armed and lk.state.custom_mode == px4.OFFBOARD_MODE for lk in self.links])
            self.v_cmd = np.column_stack([np.zeros((self.n, 2)), np.where(climbing, vz, 0.0)])
        elif phase == Phase.CLIMB:
            self.v_cmd = np.column_stack([np.zeros((self.n, 2)), vz])
        elif phase in (Phase.FORMATION, Phase.ARRIVED):
            zeta, plans, formation = self._formation(t - self.t_formation, pos, vel, vz)
        if self.sup.phase in (Phase.CLIMB, Phase.FORMATION, Phase.ARRIVED) or climbing.any():
            self._monitor(t, pos, vel)
        self.rec.take(TickSample(t, self.sup.phase.value, frozen(pos), frozen(vel[:, :2]), frozen(self.v_cmd),
                                 frozen(zeta), plans, formation))

    def _formation(self, tm: float, pos: np.ndarray, vel: np.ndarray,
                   vz: np.ndarray) -> tuple[np.ndarray, tuple[tuple[float, PathTables], ...], FormationSample | None]:
        """The formation's setpoints for this tick (self.v_cmd); its formation error (n, 2),
        the plans made in it (formation time, tables), and its FormationSample (None once the
        formation phase is over)."""
        c = self._control()
        plans: list[tuple[float, PathTables]] = []
        sample = None
        flying = self.sup.phase == Phase.FORMATION
        if flying:
            now = time.monotonic()
            self.apply(self.sup.watch_links(np.array([(now - lk.state.rx_s) * self.k for lk in self.links])))
            self.apply(self.sup.watch_modes([lk.state.custom_mode for lk in self.links], px4.OFFBOARD_MODE,
                                            px4.mode_name))
            self.replan.step(c, pos, tm, self.event, lambda tm_s, tables: plans.append((tm_s, tables)))
        fresh = self.ages_s <= max(TRACK_FRESH_S, 3.0 / self.rate)       # the tracking stage acts on these
        adjacency = self.adjacency()
        v_out, diag, notes = c.step(tm, pos[:, :2], vel[:, :2], adjacency, fresh, stopping=not flying)
        for note in notes:
            self.event(note)
        while c.sidestepped:
            plans.append(c.sidestepped.pop(0))
        self.v_cmd = np.column_stack([c.setpoint, vz])
        zeta = c.shape_error(pos[:, :2], adjacency)
        if self.sup.phase == Phase.FORMATION:         # not if a loss just ended the formation
            done = c.at_goal(pos[:, :2], vel[:, :2], self._active())
            sample = FormationSample(tm, frozen(v_out), frozen(diag.cross_track_m), frozen(c.obs.moving_at(tm)),
                                     frozen(np.linalg.norm(c.cst.w_avoid_m_s, axis=1)), done)
            if done or tm > self.m.sim.duration_s:
                self.sup.phase = Phase.ARRIVED
                if done:
                    self.arrived_s = tm
                self.event("the formation has arrived: every vehicle settled at its slot at the goal" if done else
                           f"mission time limit {self.m.sim.duration_s:g} s: the formation has NOT arrived; stopping")
        return zeta, tuple(plans), sample

    def adjacency(self) -> np.ndarray:
        """The graph for this tick (gcs.flight.supervisor.Supervisor.consensus): stale followers out."""
        a, actions = self.sup.consensus(self.ages_s)
        self.apply(actions)
        return a

    def _monitor(self, t: float, pos: np.ndarray, vel: np.ndarray) -> None:
        """The safety monitor on this tick's state and commands (gcs.safety.response): a
        predicted violation the vehicle can still avoid is a warning and a correction of
        this tick's setpoints; an actual one, or a predicted one inside the stopping
        distance, goes to the supervisor's safety policy (docs/safety.md)."""
        active = self._active()
        tob = t - self.t_formation if self.sup.phase not in (Phase.STREAM, Phase.CLIMB) else None
        names = [lk.name for lk in self.links]
        stamps = np.array([lk.state.pos_time_s for lk in self.links])
        reported = self.watch.step(t, tob, pos, vel, self.v_cmd, active, stamps)
        lim, a_brake = self.watch.limits, self.m.limits.a_max_m_s2
        avoidable = [v for v in self.watch.found if not safety_response.unavoidable(v, pos, vel, lim, tob, a_brake)]
        if avoidable:
            self.v_cmd = safety_response.correct(self.v_cmd, avoidable, pos, vel, lim, tob)
        for v in reported:
            text = f"{v.text(names)} (t = {t:.2f} s)"
            if v in avoidable:
                self.warnings.append(text)
                self.event(f"warning: {text}; corrected: {'braking' if v.kind != 'speed' else 'speed capped'}"
                           f" ({', '.join(names[i] for i in v.vehicles)})")
                continue
            self.violations.append(text)
            self.apply(self.sup.violation(tuple(v.vehicles), text))

    def _active(self) -> np.ndarray:
        """(n,) bool: the vehicles still flown (the supervisor's)."""
        return np.array([self.sup.live(i) for i in range(self.n)])

    def _control(self) -> FormationControl:
        if self.control is None:
            raise RuntimeError("the formation's control is used before the formation began")
        return self.control
