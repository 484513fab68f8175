"""`gcs fly`: the formation flown over MAVLink, on the bundled stub or real PX4 vehicles.

Structure (docs/architecture.md): one TaskGroup with the links' heartbeat, the control
loop (which streams setpoints to every vehicle at the control rate, whatever else is being
awaited), and the status display; the flight sequence awaits commands beside them. Any
failure, or Ctrl-C, leaves every airborne vehicle in hold or landing before exit.
Flight keeps the tasks, the links and the clock; the policies are gcs.supervisor's (pure),
the run folder gcs.recorder's, the formation's control gcs.formation_control's.
"""

from __future__ import annotations

import asyncio
import gc
import time
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mav

from gcs import safety, safety_response, vehicle_actions
from gcs.control.response import GuardResponse
from gcs.control.step import Gains
from gcs.errors import CommandRejected, GcsError
from gcs.flight_links import FlightLinks, open_links
from gcs.formation import replan_tables
from gcs.formation_control import FormationControl, plan_and_warm
from gcs.link.vehicle import VehicleLink, to_ned
from gcs.mission import Mission
from gcs.recorder import Recorder
from gcs.safety_watch import SafetyWatch
from gcs.supervisor import Abort, Action, Event, Land, Phase, Rejoin, Supervisor
from px4wire import px4

_CLIMB_GAIN_1_S, _CLIMB_MAX_UP, _CLIMB_MAX_DOWN = 1.0, 2.0, 1.0
TRACK_FRESH_S = 0.1       # mission seconds: an older velocity sample gets no tracking correction
STOPPED_M_S = 0.5         # horizontal speed under which a vehicle counts as stopped before it is told to land or hold
# what the ground station uses from each vehicle, Hz (<= 0: stop); the rest of PX4's
# default telemetry (ATTITUDE at 100 Hz above all) is turned down on this link
STREAMS_HZ = {mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
              mav.MAVLINK_MSG_ID_SYS_STATUS: 2.0, mav.MAVLINK_MSG_ID_ATTITUDE: 5.0,
              mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.0, mav.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0}


class Flight:
    def __init__(self, mission: Mission, out_dir: Path, speed_factor: float = 1.0, on_finish: str | None = None,
                 quiet: bool = False, log=print, stub_args: list[str] | None = None, plots: bool = True,
                 forward: list[str] | tuple = ()):
        self.m, self.out, self.k = mission, Path(out_dir), speed_factor
        self.forward_urls = list(forward)      # gcs.link.forward: other ground stations watching
        self.plots = plots                     # the run folder's figures (about 3 s of CPU at the end)
        self.quiet, self.log = quiet, log
        self.n = len(mission.vehicles)
        self.leader = mission.leader_index
        self.rate = mission.control.rate_hz
        self.offsets = np.array([v.offset_m[:2] for v in mission.vehicles])
        self.alt = np.array([v.altitude_m for v in mission.vehicles])
        self.sup = Supervisor.of(mission, on_finish)
        self.rec = Recorder(self.out, mission, self.rate, log=None if quiet else (lambda text: self.log(text)))
        self.record = self.rec.record
        self.v_cmd = np.zeros((self.n, 3))
        self.links: list[VehicleLink] = []
        self.fl: FlightLinks | None = None
        self.stub_args = stub_args or []
        self.t_start = time.monotonic()
        self.done = asyncio.Event()
        self._vt0: float | None = None
        self.gains = Gains.of(mission)
        self.watch = SafetyWatch(mission)
        self.response = GuardResponse([v.id for v in mission.vehicles], self.gains.response_s, self.rate)
        self.control: FormationControl | None = None
        self.pending: list = []                # pop-up obstacles not yet known
        self._replan_job: tuple | None = None  # (the pop-up, the worker's future)
        self.t_formation = 0.0                 # mission time the formation phase began
        self.violations: list[str] = []
        self.warnings: list[str] = []          # predicted violations corrected (gcs.safety_response)
        self.ages_s = np.zeros(self.n)
        self.lateness_s: list[float] = []
        self.summary: dict = {}
        self._side_tasks: list[asyncio.Task] = []

    @property
    def phase(self) -> Phase:
        return self.sup.phase

    # -------------------------------------------------------------- clock
    def now(self) -> float:
        """Mission time: seconds on the vehicles' clock (the leader's) since the flight
        started, so at a speed factor the moving obstacle and every duration follow the
        vehicles' time; real time times K until the first timestamp arrives."""
        mono = time.monotonic()
        if self.links:
            vt = self.links[self.leader].state.vehicle_time_s(mono, self.k)
            if vt is not None:
                if self._vt0 is None:
                    self._vt0 = vt - (mono - self.t_start) * self.k
                return vt - self._vt0
        return (mono - self.t_start) * self.k

    def event(self, text: str) -> None:
        self.rec.event(self.now(), text)

    def _apply(self, actions: list[Action]) -> None:
        """Carry out the supervisor's actions; an Abort is raised, so every task stops and
        _abort leaves the vehicles safe."""
        for a in actions:
            if isinstance(a, Event):
                self.event(a.text)
            elif isinstance(a, Land):
                self._side_tasks.append(asyncio.ensure_future(vehicle_actions.land(self.links[a.vehicle], self.event)))
            elif isinstance(a, Rejoin):
                self._side_tasks.append(asyncio.ensure_future(self._vehicle_back(a.vehicle)))
            elif isinstance(a, Abort):
                raise GcsError(a.reason)

    # -------------------------------------------------------------- run
    async def run(self) -> dict:
        # a full collection over the flight's growing records can stall the setpoint stream
        # for tens of ms: freeze what exists, and collect only the young generations in flight
        # (what the flight allocates is freed by reference counting)
        gc.collect()
        gc.freeze()
        old = gc.get_threshold()
        gc.set_threshold(old[0], old[1], 1_000_000)
        try:
            return await self._run()
        finally:
            gc.set_threshold(*old)
            gc.unfreeze()

    async def _run(self) -> dict:
        self._cpu0, self._wall0 = time.process_time(), time.monotonic()
        self.rec.open()
        try:
            await self._connect()
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._heartbeats())
                tg.create_task(self._control_loop())
                tg.create_task(self._sequence())
                if not self.quiet:
                    tg.create_task(self._status())
        except BaseException as e:
            await self._abort(e)
            raise _unwrap(e) from None
        finally:
            if self.fl is not None:
                self.fl.close()
            self._write_outputs()
        return self.summary

    async def _connect(self) -> None:
        self.fl = await open_links(self.m, self.k, self.rec.tlog, self.forward_urls, self.stub_args)
        self.links = self.fl.links
        if self.fl.forwarders:
            self.event("forwarding every vehicle's frames to " + ", ".join(self.forward_urls))
        self.t_start = time.monotonic()
        await asyncio.gather(*(link.wait_heartbeat(self.m.flight.connect_timeout_s) for link in self.links))
        self.event("connected: " + ", ".join(f"{lk.name} sysid {lk.state.sysid}" for lk in self.links)
                   + (" (MAVLink 2 signed)" if self.fl.signed else ""))

    async def _status(self) -> None:
        """The live view (rich): per vehicle mode, armed, position, speed, formation error
        and link age, and the flight's phase and progress."""
        from rich.live import Live

        from gcs.report import flight_status

        with Live(flight_status(self), refresh_per_second=4, transient=True) as live:
            self.log = live.console.print
            while not self.done.is_set():
                live.update(flight_status(self))
                try:
                    await asyncio.wait_for(self.done.wait(), 0.25)
                except asyncio.TimeoutError:
                    pass

    async def _heartbeats(self) -> None:
        """1 Hz GCS heartbeat and TIMESYNC (the round trip gives each link's latency)."""
        while not self.done.is_set():
            for link in self.links:
                link.heartbeat()
                link.timesync()
            await self._sleep_mission(1.0)

    async def _sleep_mission(self, seconds: float) -> None:
        try:
            await asyncio.wait_for(self.done.wait(), seconds / self.k)
        except asyncio.TimeoutError:
            pass

    async def _wait_for(self, pred, mission_s: float, what: str) -> None:
        end = self.now() + mission_s
        while not pred():
            if self.now() > end:
                raise GcsError(what)
            await asyncio.sleep(0.01 / self.k)

    # -------------------------------------------------------------- sequence
    async def _sequence(self) -> None:
        m, links = self.m, self.links
        def ready(lk: VehicleLink) -> bool:
            return lk.state.pos_ned_m is not None and lk.state.prearm_ok

        await self._wait_for(lambda: all(ready(lk) for lk in links), 20.0,
                             "preflight: " + ", ".join(lk.name for lk in links if not ready(lk))
                             + " never reported a valid position")
        await asyncio.gather(*(lk.request_streams(STREAMS_HZ) for lk in links))
        await asyncio.gather(*(vehicle_actions.offboard_loss_action(lk, m.flight.offboard_loss, self.event)
                               for lk in links))
        # planned in the worker thread that re-plans in flight (so its start-up is paid now,
        # not inside the setpoint stream); an infeasible mission stops here, nothing armed
        tables = await asyncio.get_running_loop().run_in_executor(None, plan_and_warm, m, self.offsets, self.gains)
        self.record.tables.append((self.now(), tables))
        report = safety.check_plan(m, tables)
        for w in report.warnings:
            self.event(f"pre-arm warning: {w}")
        if report.errors:
            raise GcsError(f"pre-arm: mission refused, nothing armed: {'; '.join(report.errors)}")
        self.event("pre-arm: plan checked (geofence, obstacles, turn radius, altitudes, separation)")
        self.sup.phase = Phase.STREAM                    # setpoints first (docs/px4-behaviour.md)
        await self._sleep_mission(1.2)
        # all at once: one after the other, the first would sit armed on the ground past
        # COM_DISARM_PRFLT in a large swarm and PX4 would disarm them again
        results = await asyncio.gather(*(lk.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) for lk in links),
                                       return_exceptions=True)
        for lk, result in zip(links, results):
            if isinstance(result, CommandRejected):
                raise GcsError(f"vehicle {lk.name} refused to arm: {result.reason}")
            if isinstance(result, BaseException):
                raise result
        self.event("armed: all")
        await asyncio.gather(*(lk.set_mode(px4.OFFBOARD_MODE, 5.0) for lk in links))
        self.event("OFFBOARD: all")
        self.sup.phase = Phase.CLIMB
        def at_alt() -> list[bool]:
            return [lk.state.pos_ned_m is not None and abs(lk.state.pos_ned_m[2] + a) < 0.5
                    for lk, a in zip(links, self.alt)]

        try:
            await self._wait_for(lambda: all(at_alt()), 30.0, "")
        except GcsError:
            low = [lk.name + ("" if lk.state.armed else " (disarmed)") for lk, ok in zip(links, at_alt()) if not ok]
            raise GcsError(f"climb: {', '.join(low)} did not reach the mission altitude within 30 s") from None
        pos, vel = self._state()
        self.control = FormationControl(m, self.gains, tables, pos[:, :2], vel[:, :2], self.response)
        self.pending = sorted(m.popup_obstacles, key=lambda o: o.known_at_s)
        self.t_formation = self.now()
        self.event("formation: flying")
        self.sup.phase = Phase.FORMATION
        await self._wait_for(lambda: self.sup.phase == Phase.ARRIVED, m.sim.duration_s + 5.0,
                             "formation: did not finish")
        await self._stop()
        await self._finish()

    async def _stop(self) -> None:
        """Let the arrival ramp bring every live vehicle to a stop before it is told to land
        or hold: handed over at speed (the mission time ran out with a follower at 8 m/s),
        PX4's LAND or HOLD brakes at its tilt limit, past a_max."""
        def moving() -> list[str]:
            return [lk.name for i, lk in enumerate(self.links) if self.sup.live(i)
                    and lk.state.vel_ned_m_s is not None and np.hypot(*lk.state.vel_ned_m_s[:2]) >= STOPPED_M_S]
        within_s = self.m.limits.v_max_m_s / self.gains.track_slew_m_s2 + 5.0
        try:
            await self._wait_for(lambda: not moving(), within_s, "")
        except GcsError:
            self.event(f"warning: {', '.join(moving())} still moving {within_s:.0f} s after the formation ended")

    async def _finish(self) -> None:
        sup = self.sup
        live = [lk for i, lk in enumerate(self.links) if sup.live(i)]
        if sup.lost:                               # if one can still hear us, it lands; else its own failsafe
            await asyncio.gather(*(vehicle_actions.try_land_lost(self.links[i], self.m.flight.offboard_loss, self.event)
                                   for i in sorted(sup.lost)))
        if sup.on_finish == "hold":
            await asyncio.gather(*(lk.set_mode(px4.HOLD_MODE, 5.0) for lk in live))
            self.event("finished: holding")
        else:
            # all at once, as in _abort: on a lossy link one vehicle's retries must not hold up the rest
            await asyncio.gather(*(lk.command(mav.MAV_CMD_NAV_LAND) for lk in live))
            sup.phase = Phase.LANDING
            down = live + [self.links[i] for i in sup.grounded]
            await self._wait_for(lambda: all(not lk.state.armed for lk in down), 60.0,
                                 "landing: not every vehicle disarmed")
            lost = f" (lost: {', '.join(self.links[i].name for i in sorted(sup.lost))})" if sup.lost else ""
            self.event("finished: landed and disarmed" + lost)
        sup.phase = Phase.DONE
        self.done.set()

    async def _abort(self, why: BaseException) -> None:
        """Leave every vehicle safe: airborne ones hold or land, armed ones on the ground disarm."""
        self.done.set()
        self.event(f"abort: {type(_unwrap(why)).__name__}: {_unwrap(why)}")
        await vehicle_actions.make_safe(self.links, self.sup, self.event)

    # -------------------------------------------------------------- control
    def _state(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) positions and velocities now: each vehicle's last fix moved on by its
        velocity over the fix's age (VehicleState.age_s: since arrival plus the link's
        latency, or by the vehicle's clock), so a late or lost sample does not read as the
        vehicle standing still. Sets self.ages_s (mission s)."""
        to_ned(self.links)
        now = time.monotonic()
        self.ages_s = np.array([lk.state.age_s(now, self.k) for lk in self.links]) * self.k
        pos = np.array([lk.state.pos_ned_m for lk in self.links])
        vel = np.array([lk.state.vel_ned_m_s for lk in self.links])
        return pos + vel * np.minimum(self.ages_s, self.m.flight.stale_state_s)[:, None], vel

    async def _control_loop(self) -> None:
        """Stream a setpoint to every vehicle every control period (never paused)."""
        period = 1.0 / (self.rate * self.k)
        next_t = time.monotonic()
        self.rec.open_series()
        while not self.done.is_set():
            if self.sup.phase.streaming:
                self.lateness_s.append(time.monotonic() - next_t)
                self._tick()
                for i, (lk, v) in enumerate(zip(self.links, self.v_cmd)):
                    if self.sup.commanded(i):
                        lk.velocity(v)
            next_t += period
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))

    def _drain_notices(self) -> None:
        """Every link's notices (what a vehicle said, traffic ignored) into the event log."""
        for lk in self.links:
            while lk.notices:
                self.event(lk.notices.pop(0))

    def _tick(self) -> None:
        t, phase = self.now(), self.sup.phase
        self._drain_notices()
        pos, vel = self._state()
        vz = np.clip(_CLIMB_GAIN_1_S * (-self.alt - pos[:, 2]), -_CLIMB_MAX_UP, _CLIMB_MAX_DOWN)
        zeta = np.zeros((self.n, 2))
        if phase == Phase.STREAM:
            self.v_cmd = np.zeros((self.n, 3))
        elif phase == Phase.CLIMB:
            self.v_cmd = np.column_stack([np.zeros((self.n, 2)), vz])
        elif phase in (Phase.FORMATION, Phase.ARRIVED):
            zeta = self._formation_tick(t - self.t_formation, pos, vel, vz)
        if self.sup.phase in (Phase.CLIMB, Phase.FORMATION, Phase.ARRIVED):
            self._monitor(t, pos, vel)
        self.rec.series_row(t, self.sup.phase.value, pos, vel, self.v_cmd, zeta)

    def _formation_tick(self, tm: float, pos: np.ndarray, vel: np.ndarray, vz: np.ndarray) -> np.ndarray:
        """The formation's setpoints for this tick (self.v_cmd); its formation error (n, 2)."""
        flying = self.sup.phase == Phase.FORMATION
        if flying:
            now = time.monotonic()
            self._apply(self.sup.watch_links(np.array([(now - lk.state.rx_s) * self.k for lk in self.links])))
            self._apply(self.sup.watch_modes([lk.state.custom_mode for lk in self.links], px4.OFFBOARD_MODE,
                                             px4.mode_name))
            self._replan_step(pos, tm)
        c = self._control()
        fresh = self._fresh_velocity()
        v_out, diag, notes = c.step(tm, pos[:, :2], vel[:, :2], self._fresh_adjacency(), fresh, stopping=not flying)
        for note in notes:
            self.event(note)
        self.v_cmd = np.column_stack([c.sp, vz])
        if self.sup.phase == Phase.FORMATION:         # not if a loss just ended the formation
            self.rec.sample(tm, pos[:, :2], vel[:, :2], v_out, diag.zeta_sf_m, diag.cross_track_m,
                            c.obs.moving_at(tm), np.linalg.norm(c.cst.w_avoid_m_s, axis=1))
            done = c.at_goal(vel[:, :2])
            if done or tm > self.m.sim.duration_s:
                self.sup.phase = Phase.ARRIVED
                self.event("goal reached" if done else f"mission time {self.m.sim.duration_s:g} s over: stopping")
        return diag.zeta_sf_m

    def _monitor(self, t: float, pos: np.ndarray, vel: np.ndarray) -> None:
        """The safety monitor on this tick's state and commands (gcs.safety_response): a
        predicted violation the vehicle can still avoid is a warning and a correction of
        this tick's setpoints; an actual one, or a predicted one inside the stopping
        distance, goes to the supervisor's safety policy (docs/safety.md)."""
        active = np.array([self.sup.live(i) for i in range(self.n)])
        tob = t - self.t_formation if self.sup.phase != Phase.CLIMB else None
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
            self._apply(self.sup.violation(tuple(v.vehicles), text))

    def _control(self) -> FormationControl:
        if self.control is None:
            raise RuntimeError("the formation's control is used before the formation began")
        return self.control

    def _fresh_velocity(self) -> np.ndarray:
        """(n,) bool: whose velocity sample is young enough for the tracking stage to act
        on (three control periods, at least TRACK_FRESH_S)."""
        return self.ages_s <= max(TRACK_FRESH_S, 3.0 / self.rate)

    def _fresh_adjacency(self) -> np.ndarray:
        """The graph for this tick (gcs.supervisor.Supervisor.consensus): stale followers out."""
        a, actions = self.sup.consensus(self.ages_s)
        self._apply(actions)
        return a

    async def _vehicle_back(self, i: int) -> None:
        """Vehicle i is heard again after being lost (gcs.supervisor.Supervisor.heard_again
        decides): landed and left out, or streamed setpoints, switched to OFFBOARD and given
        back its edges."""
        lk, error = self.links[i], None
        try:
            st = lk.state
            airborne = st.armed and st.landed_state in (mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_LANDING) \
                and st.pos_ned_m is not None and -st.pos_ned_m[2] > 2.0
            actions = self.sup.heard_again(i, bool(st.armed), bool(airborne))
            self._apply([a for a in actions if isinstance(a, Event)])
            if any(isinstance(a, Land) for a in actions):
                await lk.command(mav.MAV_CMD_NAV_LAND)
            if i not in self.sup.streaming_to:
                return
            await self._sleep_mission(1.2)                    # PX4 wants the stream first
            await lk.set_mode(px4.OFFBOARD_MODE, 5.0)
            # it may have come back low (PX4's land failsafe): the floor holds again once it
            # has climbed clear of it, as at the start (UAV3 rejoined at 1.9 m, floor 2 m)
            self.watch.at_altitude[i] = False
            self._apply(self.sup.rejoined(i))
        except GcsError as e:
            error = str(e)
        finally:
            self._apply(self.sup.rejoin_over(i, error))

    def _replan_step(self, pos: np.ndarray, tm: float) -> None:
        """Start a re-plan in a worker thread when a pop-up obstacle becomes known (the
        stream must never wait on planning), and swap the paths in when it is done."""
        job, c = self._replan_job, self._control()
        if job is None and self.pending and self.pending[0].known_at_s <= tm:
            pop = self.pending.pop(0)
            known = self.m.obstacles_known_at(tm)
            c.known(known)                                                   # avoid it at once
            fut = asyncio.get_running_loop().run_in_executor(
                None, replan_tables, self.m, c.tables.leader, pos[self.leader, :2].copy(), known, self.offsets)
            self._replan_job = (pop, fut)
        elif job is not None and job[1].done():
            pop, fut = job
            self._replan_job = None
            try:
                tables = fut.result()
            except GcsError as e:
                self.event(f"re-plan for {pop.id} failed, keeping the old path: {e}")
                return
            c.swap(tables, pos[:, :2])
            self.record.tables.append((tm, tables))
            self.event(f"{pop.id} known: re-planned, {tables.leader.length_m:.0f} m to go")

    # -------------------------------------------------------------- outputs
    def _write_outputs(self) -> None:
        self._drain_notices()                      # what the vehicles said after the last tick
        sup = self.sup
        names = [v.id for v in self.m.vehicles]
        late = np.array(self.lateness_s or [0.0]) * 1e3
        self.summary = {"completed": sup.phase == Phase.DONE, "run_dir": str(self.out),
                        "lost": [names[i] for i in sorted(sup.lost)],
                        "landed_by_safety": [names[i] for i in sorted(sup.grounded)],
                        "safety_violations": self.violations, "safety_warnings": self.warnings,
                        "tick_lateness_ms": {"p50": round(float(np.percentile(late, 50)), 3),
                                             "p99": round(float(np.percentile(late, 99)), 3),
                                             "max": round(float(late.max()), 3), "ticks": int(len(late))},
                        "gcs_cpu_s": round(time.process_time() - self._cpu0, 3),   # this process only
                        "wall_s": round(time.monotonic() - self._wall0, 3),
                        "velocity_response_s": self.response.summary()}
        self.summary = self.rec.finish(self.summary, self.t_formation, self.plots)


def _unwrap(e: BaseException) -> BaseException:
    """The first real error inside a TaskGroup's ExceptionGroup."""
    while isinstance(e, BaseExceptionGroup):
        inner = [x for x in e.exceptions if not isinstance(x, asyncio.CancelledError)]
        e = (inner or list(e.exceptions))[0]
    return e
