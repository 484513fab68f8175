"""`gcs fly`: the formation flown over MAVLink, on the bundled stub or real PX4 vehicles.

Structure (docs/architecture.md): one TaskGroup with the links' heartbeat, the control
loop (which streams setpoints to every vehicle at the control rate, whatever else is being
awaited), and the status display; the flight sequence awaits commands beside them. Any
failure, or Ctrl-C, leaves every airborne vehicle in hold or landing before exit.
Flight keeps the tasks, the links and the clock; the policies are gcs.flight.supervisor's (pure),
the run folder gcs.flight.recorder's, each control period's work gcs.flight.tick's, the
formation's control gcs.flight.formation_control's, single vehicles' safety actions
gcs.flight.vehicle_actions'.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import common as mav

from gcs import safety
from gcs.control.step import Gains
from gcs.errors import GcsError
from gcs.flight import vehicle_actions
from gcs.flight.clock import MissionClock
from gcs.flight.formation_control import FormationControl, plan_and_warm
from gcs.flight.links import FlightLinks, open_links
from gcs.flight.recorder import Recorder
from gcs.flight.snapshot import Snapshot, frozen
from gcs.flight.supervisor import Abort, Action, Event, Land, Phase, Rejoin, Supervisor
from gcs.flight.tick import FlightTick, mission_ages_s
from gcs.link.protocol import Link
from gcs.link.quality import ReceiveLag
from gcs.mission import Mission
from gcs.safety.watch import SafetyWatch
from gcs.ui.report import live_status
from px4wire import px4

if TYPE_CHECKING:
    from gcs.ui.web.server import MapServer

STOPPED_M_S = 0.5         # horizontal speed under which a vehicle counts as stopped before it is told to land or hold
# what the ground station uses from each vehicle, Hz (<= 0: stop); the rest of PX4's
# default telemetry (ATTITUDE at 100 Hz above all) is turned down on this link, and what
# the flight does not read is stopped (rate 0): ATTITUDE, LOCAL_POSITION_NED, GPS_RAW_INT
# (GLOBAL_POSITION_INT, asked for first, at the control rate: Flight._sequence)
STREAMS_HZ = {mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
              mav.MAVLINK_MSG_ID_SYS_STATUS: 2.0, mav.MAVLINK_MSG_ID_ATTITUDE: 0.0,
              mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.0, mav.MAVLINK_MSG_ID_GPS_RAW_INT: 0.0}
TICK_EARLY_S = 0.003     # the control loop's wake-up before each tick, real s (_control_loop)
# what the flight cannot do without when a rate request goes unanswered (a lossy radio): the
# position for the controller (at a fifth of what it asks; a fix is stale after
# flight.stale_state_s), the landed state and the health flags; the rest only warn
STREAMS_NEED_HZ = {mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.5,
                   mav.MAVLINK_MSG_ID_SYS_STATUS: 0.5}


class Flight:
    def __init__(self, mission: Mission, out_dir: Path, speed_factor: float = 1.0, on_finish: str | None = None,
                 quiet: bool = False, log=print, stub_args: list[str] | None = None, plots: bool = True,
                 forward: list[str] | tuple = (), web: MapServer | None = None):
        self.m, self.out, self.k = mission, Path(out_dir), speed_factor
        self.web = web                         # the live map's server, started by the caller (gcs.ui.web)
        self.forward_urls = list(forward)      # gcs.link.forward: other ground stations watching
        self.plots = plots                     # the run folder's figures (about 3 s of CPU at the end)
        self.quiet, self.log = quiet, log
        self.n = len(mission.vehicles)
        self.leader = mission.leader_index
        self.rate = mission.control.rate_hz
        self.offsets = mission.offsets_sf_m
        self.alt = np.array([v.altitude_m for v in mission.vehicles])
        self.sup = Supervisor.of(mission, on_finish)
        self.rec = Recorder(self.out, mission, self.rate, log=None if quiet else (lambda text: self.log(text)))
        self.record = self.rec.record
        self.gains = Gains.of(mission)
        self.links: list[Link] = []
        self.clock = MissionClock(speed_factor, lambda: self.links[self.leader] if self.links else None)
        self.now = self.clock.now                      # mission time, s (gcs.flight.clock)
        self.tick = FlightTick(mission, self.gains, self.sup, self.rec, lambda: self.links, self.now, self.event,
                               self._apply, speed_factor)
        self.fl: FlightLinks | None = None
        self.stub_args = stub_args or []
        self.done = asyncio.Event()
        self.lateness_s: list[float] = []
        self.summary: dict = {}
        self._side_tasks: list[asyncio.Task] = []

    @property
    def phase(self) -> Phase:
        return self.sup.phase

    @property
    def control(self) -> FormationControl | None:
        """The formation's control once the formation phase has begun (gcs.flight.tick)."""
        return self.tick.control

    @property
    def watch(self) -> SafetyWatch:
        return self.tick.watch

    def event(self, text: str) -> None:
        self.rec.event(self.now(), text)

    def snapshot(self) -> Snapshot:
        """This moment of the flight, read-only: all the terminal view and the live map read."""
        n, states = self.n, [lk.state for lk in self.links]     # no links before they are open
        pos, vel, age = np.full((n, 3), np.nan), np.full((n, 2), np.nan), np.full(n, np.nan)
        for i, s in enumerate(states):
            if s.pos_ned_m is not None and s.vel_ned_m_s is not None:
                pos[i], vel[i] = s.pos_ned_m[:3], s.vel_ned_m_s[:2]
        heard = np.array([s.pos_rx_s > 0 for s in states], bool)
        age[:len(states)][heard] = mission_ages_s(states, time.monotonic(), self.k)[heard]
        stale_s, now = self.m.flight.stale_state_s, self.now()
        link = tuple("lost" if i in self.sup.lost else "stale" if age[i] > stale_s else "ok"
                     for i in range(len(states)))
        control, zeta = self.tick.control, self.record.zeta
        err = np.linalg.norm(np.asarray(zeta[-1], float), axis=1) if control is not None and zeta else None
        return Snapshot(self.m, now, self.sup.phase.value, self.done.is_set() or self.sup.phase == Phase.DONE,
                        now - self.tick.t_formation if control is not None else None,
                        control.progress_m() if control is not None else None, tuple(self.record.tables),
                        tuple(v.id for v in self.m.vehicles), self.leader, frozen(pos), frozen(vel),
                        None if err is None else frozen(err),
                        tuple("-" if s.custom_mode is None else px4.mode_name(s.custom_mode) for s in states)
                        or ("-",) * n, tuple(s.armed for s in states) or (False,) * n, link or ("lost",) * n,
                        frozen(age))

    def print_through(self, log) -> None:
        """Print the flight's log lines through `log` (a live view's console) from now on."""
        self.log = log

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
                    tg.create_task(live_status(self.snapshot, self.done, self.print_through))
                if self.web is not None:
                    from gcs.ui.web.live import serve_flight

                    tg.create_task(serve_flight(self.web, self.snapshot, self.done, self.event))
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
        self.links = list(self.fl.links)
        if self.fl.forwarders:
            self.event("forwarding every vehicle's frames to " + ", ".join(self.forward_urls))
        self.clock.restart()
        await asyncio.gather(*(link.wait_heartbeat(self.m.flight.connect_timeout_s) for link in self.links))
        self.event("connected: " + ", ".join(f"{lk.name} sysid {lk.state.sysid}" for lk in self.links)
                   + (" (MAVLink 2 signed)" if self.fl.signed else ""))

    async def _heartbeats(self) -> None:
        """1 Hz GCS heartbeat and TIMESYNC (the round trip gives each link's latency)."""
        while not self.done.is_set():
            for link in self.links:
                link.heartbeat()
                link.timesync()
            await self._sleep_mission(1.0)

    async def _sleep_mission(self, seconds: float) -> None:
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.done.wait(), seconds / self.k)

    async def _wait_for(self, pred: Callable[[], bool], mission_s: float, what: str | Callable[[], str]) -> None:
        """Until pred() holds, at most mission_s; then GcsError(what), what said at that moment."""
        end = self.now() + mission_s
        while not pred():
            if self.now() > end:
                raise GcsError(what() if callable(what) else what)
            await asyncio.sleep(0.01 / self.k)

    # -------------------------------------------------------------- sequence
    async def _sequence(self) -> None:
        m, links = self.m, self.links
        def ready(lk: Link) -> bool:
            return lk.state.pos_ned_m is not None and lk.state.prearm_ok

        await self._wait_for(lambda: all(ready(lk) for lk in links), 20.0,
                             lambda: "preflight: " + ", ".join(lk.name for lk in links if not ready(lk))
                             + " never reported a valid position")
        # the position at the control rate (a faster stream only feeds the backlog), needed at a fifth of it
        pos_id = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
        rates, need = {pos_id: self.rate, **STREAMS_HZ}, {pos_id: self.rate / 5, **STREAMS_NEED_HZ}
        await asyncio.gather(*(lk.request_streams(rates, need) for lk in links))
        await asyncio.gather(*(vehicle_actions.offboard_loss_action(lk, m.flight.offboard_loss, self.event)
                               for lk in links))
        # planned in the worker thread that re-plans in flight (so its start-up is paid now,
        # not inside the setpoint stream); an infeasible mission stops here, nothing armed
        tables = await asyncio.get_running_loop().run_in_executor(None, plan_and_warm, m, self.offsets, self.gains)
        self.rec.plan(self.now(), tables)
        report = safety.check_plan(m, tables)
        for w in report.warnings:
            self.event(f"pre-arm warning: {w}")
        if report.errors:
            raise GcsError(f"pre-arm: mission refused, nothing armed: {'; '.join(report.errors)}")
        self.event("pre-arm: plan checked (geofence, obstacles, turn radius, altitudes, separation)")
        self.sup.phase = Phase.STREAM                    # setpoints first (docs/px4-behaviour.md)
        await self._sleep_mission(1.2)
        await vehicle_actions.arm_and_offboard_all(links, 5.0, self.event)
        self.sup.phase = Phase.CLIMB
        def at_alt() -> list[bool]:
            return [lk.state.pos_ned_m is not None and abs(lk.state.pos_ned_m[2] + a) < 0.5
                    for lk, a in zip(links, self.alt, strict=True)]

        try:
            await self._wait_for(lambda: all(at_alt()), 30.0, "")
        except GcsError:
            low = [lk.name + ("" if lk.state.armed else " (disarmed)")
                   for lk, ok in zip(links, at_alt(), strict=True) if not ok]
            raise GcsError(f"climb: {', '.join(low)} did not reach the mission altitude within 30 s") from None
        self.tick.start_formation(tables)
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
            # all at once, as in _abort: on a lossy link one vehicle's retries must not hold up the rest.
            # The floor of the altitude band goes first: at 60 % loss and 250 ms one vehicle was
            # descending in LAND while another's command was still being retried, and the monitor,
            # still on, judged the first below the band
            self.tick.watch.landing[[i for i in range(len(self.links)) if sup.live(i)]] = True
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
    async def _control_loop(self) -> None:
        """Stream a setpoint to every vehicle every control period (never paused)."""
        period = 1.0 / (self.rate * self.k)
        next_t = time.monotonic()
        self.rec.open_series()
        while not self.done.is_set():
            if self.sup.phase.streaming:
                self.lateness_s.append(time.monotonic() - next_t)
                self._drain_notices()
                self.tick.tick()
                for i, (lk, v) in enumerate(zip(self.links, self.tick.v_cmd, strict=True)):
                    if self.sup.commanded(i):
                        lk.velocity(v)
            next_t += period
            # the tick before the telemetry: asyncio runs every ready datagram callback before a
            # due timer, and at 100 vehicles a burst of them made ticks late by 5-25 ms. So the
            # loop wakes `early` before the tick and sleeps the rest blocking; what arrives
            # meanwhile waits in the socket buffers, and its age is measured (docs/performance.md)
            early = min(TICK_EARLY_S, period / 4)
            await asyncio.sleep(max(0.0, next_t - early - time.monotonic()))
            rest = next_t - time.monotonic()
            if rest > 0:
                time.sleep(rest)

    def _drain_notices(self) -> None:
        """Every link's notices (what a vehicle said, traffic ignored) into the event log."""
        for lk in self.links:
            while lk.notices:
                self.event(lk.notices.pop(0))

    async def _vehicle_back(self, i: int) -> None:
        """Vehicle i is heard again after being lost (gcs.flight.vehicle_actions.rejoin)."""
        await vehicle_actions.rejoin(i, self.links[i], self.sup, self.watch, self._sleep_mission, self._apply)

    # -------------------------------------------------------------- outputs
    def _write_outputs(self) -> None:
        self._drain_notices()                      # what the vehicles said after the last tick
        summary = run_summary(self.m, self.sup, self.tick, self.lateness_s, self.out, self.rate * self.k)
        lag = ReceiveLag()
        for lk in self.links:
            lag.merge(lk.lag)
        summary["receive_lag_ms"] = lag.summary_ms()
        summary.update(gcs_cpu_s=round(time.process_time() - self._cpu0, 3),     # this process only
                       wall_s=round(time.monotonic() - self._wall0, 3))
        self.summary = self.rec.finish(summary, self.tick.t_formation, self.plots)


def run_summary(mission: Mission, sup: Supervisor, tick: FlightTick, lateness_s: list[float], out: Path,
                ticks_per_s: float) -> dict:
    """The run's summary.json fields that the flight's state gives (names, not indices)."""
    names = [v.id for v in mission.vehicles]
    return {"completed": sup.phase == Phase.DONE, "arrived": tick.arrived_s is not None,
            "arrival_s": None if tick.arrived_s is None else round(tick.arrived_s, 2), "run_dir": str(out),
            "lost": [names[i] for i in sorted(sup.lost)], "landed_by_safety": [names[i] for i in sorted(sup.grounded)],
            "safety_violations": tick.violations, "safety_warnings": tick.warnings,
            "tick_lateness_ms": lateness_summary_ms(lateness_s, ticks_per_s),
            "velocity_response_s": tick.response.summary(),
            "formation_start_s": round(tick.t_formation, 4) if tick.control is not None else None}


def lateness_summary_ms(lateness_s: list[float], ticks_per_s: float = 50.0) -> dict:
    """p50, p99 and max of the control ticks' lateness, ms, and how many ticks there were;
    with a minute of ticks or more, the p99 of the first and of the last 30 s (real) too,
    so a flight that falls behind as it goes shows it."""
    late = np.array(lateness_s or [0.0]) * 1e3
    out = {"p50": round(float(np.percentile(late, 50)), 3), "p99": round(float(np.percentile(late, 99)), 3),
           "max": round(float(late.max()), 3), "ticks": int(len(late))}
    span = int(30 * ticks_per_s)
    if len(late) >= 2 * span > 0:
        out["first_30s_p99"] = round(float(np.percentile(late[:span], 99)), 3)
        out["last_30s_p99"] = round(float(np.percentile(late[-span:], 99)), 3)
    return out


def _unwrap(e: BaseException) -> BaseException:
    """The first real error inside a TaskGroup's ExceptionGroup."""
    while isinstance(e, BaseExceptionGroup):
        inner = [x for x in e.exceptions if not isinstance(x, asyncio.CancelledError)]
        e = (inner or list(e.exceptions))[0]
    return e
