"""`gcs fly`: the formation flown over MAVLink, on the bundled stub or real PX4 vehicles.

Structure (DESIGN.md lesson 4): one TaskGroup with the links' heartbeat, the control loop
(which streams setpoints to every vehicle at the control rate, whatever else is being
awaited), and the status display; the flight sequence awaits commands beside them. Any
failure, or Ctrl-C, leaves every airborne vehicle in hold or landing before exit.
The control step is gcs.control.step.control_step, the very one `gcs sim` runs.
"""

from __future__ import annotations

import asyncio
import csv
import gc
import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mav

from gcs import geo, metrics, px4, safety, safety_response
from gcs.control.response import GuardResponse
from gcs.control.step import Gains, Obstacles, control_step, guard, initial_state, resync
from gcs.control.track import track
from gcs.errors import GcsError
from gcs.formation import plan_tables, replan_tables
from gcs.link.forward import Forwarder
from gcs.link.tlog import TlogWriter
from gcs.link.urls import Endpoint, parse
from gcs.link.vehicle import VehicleLink, to_ned
from gcs.safety_watch import SafetyWatch
from gcs.stubproc import StubProcess

_CLIMB_GAIN_1_S, _CLIMB_MAX_UP, _CLIMB_MAX_DOWN = 1.0, 2.0, 1.0
TRACK_FRESH_S = 0.1       # mission seconds: an older velocity sample gets no tracking correction
STOPPED_M_S = 0.5         # horizontal speed under which a vehicle counts as stopped before it is told to land or hold
LOST_AFTER_S = 3.0        # mission seconds without a frame (HEARTBEAT, position, ...) before a vehicle is lost
# what the ground station uses from each vehicle, Hz (<= 0: stop); the rest of PX4's
# default telemetry (ATTITUDE at 100 Hz above all) is turned down on this link
STREAMS_HZ = {mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0, mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
              mav.MAVLINK_MSG_ID_SYS_STATUS: 2.0, mav.MAVLINK_MSG_ID_ATTITUDE: 5.0,
              mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.0, mav.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0}


@dataclass
class FlightRecord:
    """What was flown, shaped like gcs.sim.SimResult so metrics and plots serve both."""
    control_rate_hz: float
    seed: None = None
    t: list = field(default_factory=list)
    pos: list = field(default_factory=list)
    vel: list = field(default_factory=list)
    cmd: list = field(default_factory=list)
    zeta: list = field(default_factory=list)
    cross: list = field(default_factory=list)
    moving: list = field(default_factory=list)
    avoid: list = field(default_factory=list)
    tables: list = field(default_factory=list)
    events: list = field(default_factory=list)

    def arrays(self):
        self.t_s, self.pos_m, self.vel_m_s = np.array(self.t), np.array(self.pos), np.array(self.vel)
        self.cmd_m_s, self.zeta_m, self.cross_m = np.array(self.cmd), np.array(self.zeta), np.array(self.cross)
        self.moving_m, self.avoid_m_s = np.array(self.moving), np.array(self.avoid)
        # telemetry arrives asynchronously (50 Hz GLOBAL_POSITION_INT, cm/s): difference it
        # over spans of at least 0.1 s, not tick by tick, or sample timing reads as acceleration
        keep = [0]
        for k in range(1, len(self.t_s)):
            if self.t_s[k] - self.t_s[keep[-1]] >= 0.1:
                keep.append(k)
        t, v = self.t_s[keep], self.vel_m_s[keep]
        dv = np.linalg.norm(np.diff(v, axis=0), axis=2) / np.maximum(np.diff(t), 1e-6)[:, None]
        self.max_accel_m_s2 = dv.max(axis=0) if len(dv) else np.zeros(self.pos_m.shape[1])
        return self


class Flight:
    def __init__(self, mission, out_dir: Path, speed_factor: float = 1.0, on_finish: str | None = None,
                 quiet: bool = False, log=print, stub_args: list[str] | None = None, plots: bool = True,
                 forward: list[str] | tuple = ()):
        self.m, self.out, self.k = mission, out_dir, speed_factor
        self.forward_urls = list(forward)      # gcs.link.forward: other ground stations watching
        self.forwarders: list = []
        self.plots = plots                     # the run folder's figures (about 3 s of CPU at the end)
        self.on_finish = on_finish or mission.flight.on_finish
        self.quiet, self.log = quiet, log
        self.n = len(mission.vehicles)
        self.leader = mission.leader_index
        self.rate = mission.control.rate_hz
        self.offsets = np.array([v.offset_m[:2] for v in mission.vehicles])
        self.alt = np.array([v.altitude_m for v in mission.vehicles])
        self.phase = "connect"
        self.v_cmd = np.zeros((self.n, 3))
        self.record = FlightRecord(self.rate)
        self.links: list[VehicleLink] = []
        self.stub: StubProcess | None = None
        self.stub_args = stub_args or []
        self.t_start = time.monotonic()
        self.done = asyncio.Event()
        self.lost: set[int] = set()
        self._vt0 = None
        self.adjacency = mission.adjacency.copy()
        self.gains = Gains.of(mission)
        self.watch = SafetyWatch(mission)
        self.response = GuardResponse([v.id for v in mission.vehicles], self.gains.response_s, self.rate)
        self.grounded: set[int] = set()        # landed by the safety policy land_offender
        self.abort_mode: str | None = None     # the safety policy's choice over flight.on_abort
        self.violations: list[str] = []
        self.warnings: list[str] = []          # predicted violations corrected (gcs.safety_response)
        self.sp: np.ndarray | None = None      # the last horizontal setpoint sent in formation (n, 2)
        self.speed_scale = 1.0                 # the formation's speed, ramped to zero once it has arrived
        self.track_i = np.zeros(self.n)        # gcs.control.track's integral
        self.ages_s = np.zeros(self.n)
        self._returning: set[int] = set()      # lost vehicles heard again, being brought back
        self.left_offboard: dict[int, int] = {}   # vehicles switched out of OFFBOARD by others: their mode
        self._streaming_to: set[int] = set()   # lost ones that get setpoints again (before OFFBOARD)
        self._stale = np.zeros(self.n, bool)
        self._side_tasks: list[asyncio.Task] = []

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
        self.record.events.append((self.now(), text))
        with open(self.out / "events.log", "a") as f:
            f.write(f"{self.now():9.3f} s  {text}\n")
        if not self.quiet:
            self.log(f"[{self.now():7.2f} s] {text}")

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
        self.out.mkdir(parents=True, exist_ok=True)
        log = self.out / "events.log"
        if log.exists() and log.stat().st_size:    # a reused run folder: the log is kept, the rest rewritten
            with open(log, "a") as f:
                f.write(f"--- a new run, {time.strftime('%Y-%m-%d %H:%M:%S')}: the lines above are an "
                        f"earlier run's ---\n")
        self.tlog = TlogWriter(self.out / "flight.tlog")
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
            for link in self.links:
                link.close()
            for fw in self.forwarders:
                fw.close()
            self.tlog.close()
            if self.stub is not None:
                self.stub.stop()
            self._write_outputs()
        return self.summary

    async def _connect(self) -> None:
        m = self.m
        origin = (m.geodetic_origin.lat_deg, m.geodetic_origin.lon_deg, m.geodetic_origin.alt_m)
        stub_idx = [i for i, v in enumerate(m.vehicles) if v.connection == "stub"]
        expect = [v.sysid for v in m.vehicles]
        for j, i in enumerate(stub_idx):
            expect[i] = j + 1                             # the stub's instance j has sysid j + 1
        key_file = m.flight.signing_key_file
        key = None
        if key_file is not None:
            from gcs import signing

            key = signing.load_key(key_file)
        # stub vehicles: our sockets are bound first (ephemeral loopback ports) and the stub is
        # told to send there, so no other socket can take a port between choice and bind
        endpoints = [Endpoint("udpin", "127.0.0.1", 0) if v.connection == "stub" else parse(v.connection)
                     for v in m.vehicles]
        self.links = [VehicleLink(v.id, ep, origin, self.tlog, expect[i], key, link_id=i) for i, (v, ep) in
                      enumerate(zip(m.vehicles, endpoints))]
        shared: dict[str, list] = {}               # one transport per connection: several vehicles on one radio or port
        for i, (v, link) in enumerate(zip(m.vehicles, self.links)):
            link.time_scale = self.k
            shared.setdefault(v.connection if v.connection != "stub" else f"stub {i}", []).append(link)
        for links in shared.values():
            await links[0].open(links)
        for url in self.forward_urls:
            fw = Forwarder(url, self.links)
            await fw.open()
            self.forwarders.append(fw)
            for link in self.links:
                link.forwards.append(fw)
        if self.forwarders:
            self.event("forwarding every vehicle's frames to " + ", ".join(self.forward_urls))
        if stub_idx:
            extra = self.stub_args + (["--signing-key", str(key_file)] if key is not None else [])
            if any(m.sim.wind_m_s) and not any(a.startswith("--wind") for a in self.stub_args):
                extra += [f"--wind={m.sim.wind_m_s[0]:g},{m.sim.wind_m_s[1]:g},0"]     # the mission's weather
            self.stub = StubProcess([m.vehicles[i].position_m for i in stub_idx], origin, self.k, extra,
                                    out_ports=[self.links[i].local_port for i in stub_idx])
            await self.stub.start()
        self.t_start = time.monotonic()
        await asyncio.gather(*(link.wait_heartbeat(m.flight.connect_timeout_s) for link in self.links))
        self.event("connected: " + ", ".join(f"{lk.name} sysid {lk.state.sysid}" for lk in self.links)
                   + (" (MAVLink 2 signed)" if key is not None else ""))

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
        await self._wait_for(lambda: all(lk.state.pos_ned_m is not None and lk.state.prearm_ok for lk in links), 20.0,
                             "preflight: " + ", ".join(lk.name for lk in links if not lk.state.prearm_ok
                                                       or lk.state.pos_ned_m is None) + " never reported a valid position")
        await asyncio.gather(*(lk.request_streams(STREAMS_HZ) for lk in links))
        await asyncio.gather(*(self._offboard_loss_action(lk) for lk in links))
        # planned in the worker thread that re-plans in flight (so its start-up is paid now,
        # not inside the setpoint stream); an infeasible mission stops here, nothing armed
        self.tables = await asyncio.get_running_loop().run_in_executor(None, _plan_and_warm, m, self.offsets,
                                                                       self.gains)
        self.record.tables.append((self.now(), self.tables))
        report = safety.check_plan(m, self.tables)
        for w in report.warnings:
            self.event(f"pre-arm warning: {w}")
        if report.errors:
            raise GcsError(f"pre-arm: mission refused, nothing armed: {'; '.join(report.errors)}")
        self.event("pre-arm: plan checked (geofence, obstacles, turn radius, altitudes, separation)")
        self.phase = "stream"                            # setpoints first (PX4-OFFBOARD.md)
        await self._sleep_mission(1.2)
        # all at once: one after the other, the first would sit armed on the ground past
        # COM_DISARM_PRFLT in a large swarm and PX4 would disarm them again
        results = await asyncio.gather(*(lk.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) for lk in links))
        for lk, result in zip(links, results):
            if result != mav.MAV_RESULT_ACCEPTED:
                raise GcsError(f"vehicle {lk.name} refused to arm: {lk.last_text() or f'result {result}'}")
        self.event("armed: all")
        await asyncio.gather(*(lk.set_mode(px4.OFFBOARD_MODE, 5.0) for lk in links))
        self.event("OFFBOARD: all")
        self.phase = "climb"
        at_alt = lambda: [abs(lk.state.pos_ned_m[2] + a) < 0.5 for lk, a in zip(links, self.alt)]  # noqa: E731
        try:
            await self._wait_for(lambda: all(at_alt()), 30.0, "")
        except GcsError:
            low = [lk.name + ("" if lk.state.armed else " (disarmed)") for lk, ok in zip(links, at_alt()) if not ok]
            raise GcsError(f"climb: {', '.join(low)} did not reach the mission altitude within 30 s") from None
        pos, vel = self._state()
        self.cst = initial_state(self.tables, pos[:, :2], vel[:, :2], self.gains.l1_m)
        self.obs = Obstacles.of(m.obstacles, m.moving_obstacles, m.control.clearance_m)
        self.track_i, self.sp = np.zeros(self.n), vel[:, :2].copy()
        self.pending = sorted(m.popup_obstacles, key=lambda o: o.known_at_s)
        self.t_formation = self.now()
        self.event("formation: flying")
        self.phase = "formation"
        await self._wait_for(lambda: self.phase == "arrived", m.sim.duration_s + 5.0, "formation: did not finish")
        await self._stop()
        await self._finish()

    async def _stop(self) -> None:
        """Let the arrival ramp bring every live vehicle to a stop before it is told to land
        or hold: handed over at speed (the mission time ran out with a follower at 8 m/s),
        PX4's LAND or HOLD brakes at its tilt limit, past a_max."""
        def moving() -> list[str]:
            return [lk.name for i, lk in enumerate(self.links) if self._live(i)
                    and lk.state.vel_ned_m_s is not None and np.hypot(*lk.state.vel_ned_m_s[:2]) >= STOPPED_M_S]
        within_s = self.m.limits.v_max_m_s / self.gains.track_slew_m_s2 + 5.0
        try:
            await self._wait_for(lambda: not moving(), within_s, "")
        except GcsError:
            self.event(f"warning: {', '.join(moving())} still moving {within_s:.0f} s after the formation ended")

    def _live(self, i: int) -> bool:
        """Vehicle i is still flown by us: neither lost nor grounded by the safety policy."""
        return i not in self.lost and i not in self.grounded

    async def _try_land(self, lk: VehicleLink) -> None:
        try:
            await lk.command(mav.MAV_CMD_NAV_LAND, retries=2)
            self.event(f"{lk.name} (lost) told to land")
        except GcsError:
            self.event(f"{lk.name} (lost) does not answer: left to its failsafe "
                       f"(COM_OBL_RC_ACT: {self.m.flight.offboard_loss}, then PX4's data link loss action)")

    async def _offboard_loss_action(self, lk: VehicleLink) -> None:
        """What the vehicle does when our setpoints stop (this process killed, the link cut):
        COM_OBL_RC_ACT set to the mission's flight.offboard_loss (hold or land), or, with
        "vehicle", left as it is with a warning unless it already holds or lands."""
        want = {"hold": px4.OBL_HOLD, "land": px4.OBL_LAND}.get(self.m.flight.offboard_loss)
        loss_t, act = await lk.param("COM_OF_LOSS_T"), await lk.param("COM_OBL_RC_ACT")
        if want is not None and (act is None or int(act) != want):
            await lk.param_set("COM_OBL_RC_ACT", want)
            self.event(f"{lk.name}: COM_OBL_RC_ACT set to {want} ({self.m.flight.offboard_loss} on offboard loss)")
        elif want is None and act is not None and int(act) not in (px4.OBL_LAND, px4.OBL_HOLD):
            self.event(f"warning: {lk.name} COM_OBL_RC_ACT = {int(act)}: on offboard loss it will not hold "
                       f"or land (4 land, 5 hold are safe for a formation)")
        if loss_t is not None and loss_t > 2.0:
            self.event(f"warning: {lk.name} COM_OF_LOSS_T = {loss_t:g} s is long for a formation")

    async def _finish(self) -> None:
        live = [lk for i, lk in enumerate(self.links) if self._live(i)]
        if self.lost:                              # if one can still hear us, it lands; else its own failsafe
            await asyncio.gather(*(self._try_land(self.links[i]) for i in sorted(self.lost)))
        if self.on_finish == "hold":
            await asyncio.gather(*(lk.set_mode(px4.HOLD_MODE, 5.0) for lk in live))
            self.event("finished: holding")
        else:
            # all at once, as in _abort: on a lossy link one vehicle's retries must not hold up the rest
            await asyncio.gather(*(lk.command(mav.MAV_CMD_NAV_LAND) for lk in live))
            self.phase = "landing"
            down = live + [self.links[i] for i in self.grounded]
            await self._wait_for(lambda: all(not lk.state.armed for lk in down), 60.0,
                                 "landing: not every vehicle disarmed")
            self.event("finished: landed and disarmed" + (f" (lost: {', '.join(self.links[i].name for i in sorted(self.lost))})"
                                                          if self.lost else ""))
        self.phase = "done"
        self.done.set()

    async def _abort(self, why: BaseException) -> None:
        """Leave every vehicle safe: airborne ones hold or land, armed ones on the ground disarm."""
        self.done.set()
        self.event(f"abort: {type(_unwrap(why)).__name__}: {_unwrap(why)}")
        wanted = {}

        async def make_safe(i: int, lk: VehicleLink) -> None:
            if not lk.state.armed or (i in self.grounded and lk.state.custom_mode == px4.LAND_MODE):
                return                                       # disarmed, or already landing by the safety policy
            if i in self.left_offboard:
                self.event(f"abort: {lk.name} left in {px4.mode_name(lk.state.custom_mode)}, as it was put")
                return
            try:
                if lk.state.landed_state == mav.MAV_LANDED_STATE_ON_GROUND:
                    wanted[lk.name] = (lk, lambda st: not st.armed, "disarmed")
                    await lk.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, timeout_s=0.5)
                elif (self.abort_mode or self.m.flight.on_abort) == "land":
                    wanted[lk.name] = (lk, lambda st: st.custom_mode == px4.LAND_MODE, "landing")
                    await lk.command(mav.MAV_CMD_NAV_LAND, timeout_s=0.5)
                else:
                    wanted[lk.name] = (lk, lambda st: st.custom_mode == px4.HOLD_MODE, "holding")
                    await lk.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4.AUTO,
                                     px4.AUTO_LOITER, timeout_s=0.5)
            except GcsError as e:
                self.event(f"abort: {lk.name}: {e}")

        # all at once: on lossy links each command may take several tries
        await asyncio.gather(*(make_safe(i, lk) for i, lk in enumerate(self.links)))
        end = time.monotonic() + 3.0                # confirm from HEARTBEAT, not the ACK alone
        while wanted and time.monotonic() < end:
            for name, (lk, ok, what) in list(wanted.items()):
                if ok(lk.state):
                    self.event(f"abort: {name} {what}")
                    del wanted[name]
            await asyncio.sleep(0.02)
        for name, (_, _, what) in wanted.items():
            self.event(f"abort: {name} NOT confirmed {what}")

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
        csv_f = open(self.out / "timeseries.csv", "w", newline="")
        writer = csv.writer(csv_f)
        writer.writerow(["t_s", "phase"] + [f"{v.id}_{q}" for v in self.m.vehicles for q in
                                            ("n_m", "e_m", "d_m", "vn_m_s", "ve_m_s", "cmd_n_m_s", "cmd_e_m_s",
                                             "cmd_d_m_s", "zeta_along_m", "zeta_right_m", "lat_deg", "lon_deg")])
        self.lateness_s = []
        try:
            while not self.done.is_set():
                if self.phase in ("stream", "climb", "formation", "arrived"):
                    self.lateness_s.append(time.monotonic() - next_t)
                    self._tick(writer)
                    for i, (lk, v) in enumerate(zip(self.links, self.v_cmd)):
                        if (i not in self.lost or i in self._streaming_to) and i not in self.grounded:
                            lk.velocity(v)
                    csv_f.flush()
                next_t += period
                await asyncio.sleep(max(0.0, next_t - time.monotonic()))
        finally:
            csv_f.close()

    def _drain_notices(self) -> None:
        """Every link's notices (what a vehicle said, traffic ignored) into the event log."""
        for lk in self.links:
            while lk.notices:
                self.event(lk.notices.pop(0))

    def _tick(self, writer) -> None:
        t = self.now()
        self._drain_notices()
        pos, vel = self._state()
        vz = np.clip(_CLIMB_GAIN_1_S * (-self.alt - pos[:, 2]), -_CLIMB_MAX_UP, _CLIMB_MAX_DOWN)
        zeta = np.zeros((self.n, 2))
        if self.phase == "stream":
            self.v_cmd = np.zeros((self.n, 3))
        elif self.phase == "climb":
            self.v_cmd = np.column_stack([np.zeros((self.n, 2)), vz])
        elif self.phase in ("formation", "arrived"):
            tm = t - self.t_formation
            gains = self.gains
            if self.phase == "formation":
                self._watch_links()
                self._watch_modes()
                self._replan_step(pos, tm)
            else:
                # stop on the paths with avoidance still on: the formation's speed ramps to
                # zero at the setpoint's slew rate (a straight-line stop from a turn near an
                # obstacle ran UAV1 inside O2's safe radius)
                self.speed_scale = max(0.0, self.speed_scale - gains.track_slew_m_s2 / gains.v_des / self.rate)
                gains = replace(gains, speed_scale=self.speed_scale)
            v_out, self.cst, diag = control_step(tm, pos[:, :2], vel[:, :2], self.cst, self.tables, self.obs,
                                                 gains, self._fresh_adjacency(), self.offsets, self.leader,
                                                 1.0 / self.rate)
            self.sp, self.track_i = track(v_out, vel[:, :2], self.track_i, self.sp, gains, 1.0 / self.rate,
                                          self._fresh_velocity())
            # again, after tracking; a vehicle fitted slower than the model is braked earlier
            self.sp = guard(tm, self.sp, pos[:, :2], vel[:, :2], self.obs, gains, response_s=self.response.response_s)
            for note in self.response.step(self.sp, vel[:, :2], 1.0 / self.rate, self._fresh_velocity()):
                self.event(note)
            self.v_cmd = np.column_stack([self.sp, vz])
            zeta = diag.zeta_sf_m
            if self.phase == "formation":
                r = self.record
                r.t.append(tm)
                r.pos.append(pos[:, :2].copy())
                r.vel.append(vel[:, :2].copy())
                r.cmd.append(v_out.copy())
                r.zeta.append(zeta)
                r.cross.append(diag.cross_track_m.copy())
                r.moving.append(self.obs.moving_at(tm))
                r.avoid.append(np.linalg.norm(self.cst.w_avoid_m_s, axis=1))
                li = self.cst.idx[self.leader]
                done = self.tables.s_m[-1] - self.tables.s_m[li] < 1.0 and np.linalg.norm(vel[self.leader, :2]) < 0.5
                if done or tm > self.m.sim.duration_s:
                    self.phase = "arrived"
                    self.event("goal reached" if done else f"mission time {self.m.sim.duration_s:g} s over: stopping")
        if self.phase in ("climb", "formation", "arrived"):
            self._monitor(t, pos, vel)
        lat, lon, _ = geo.ned_to_geodetic(self.m.geodetic_origin, pos)
        writer.writerow([f"{t:.4f}", self.phase] + [y for i in range(self.n) for y in
                                                    [f"{x:.4f}" for x in (*pos[i], *vel[i, :2], *self.v_cmd[i], *zeta[i])]
                                                    + [f"{lat[i]:.8f}", f"{lon[i]:.8f}"]])

    def _monitor(self, t: float, pos: np.ndarray, vel: np.ndarray) -> None:
        """The safety monitor on this tick's state and commands (gcs.safety_response): a
        predicted violation the vehicle can still avoid is a warning and a correction of
        this tick's setpoints; an actual one, or a predicted one inside the stopping
        distance, triggers the mission's policy: hold_all or land_all end the flight
        (raised, so every task stops and _abort acts), land_offender lands the offender
        and the rest fly on."""
        active = np.array([self._live(i) for i in range(self.n)])
        tob = t - self.t_formation if self.phase != "climb" else None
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
            policy = self.m.safety.policy
            if policy == "land_offender" and self.leader not in v.vehicles:
                fresh = [i for i in v.vehicles if i not in self.grounded]
                self.event(f"{text}; policy land_offender: {', '.join(names[i] for i in fresh)} landing, "
                           f"the rest fly on")
                for i in fresh:
                    self._ground(i)
                continue
            self.abort_mode = "hold" if policy == "hold_all" else "land"
            why = " (the leader is the offender)" if policy == "land_offender" else ""
            raise GcsError(f"{text}; policy {policy}{why}: all {'holding' if self.abort_mode == 'hold' else 'landing'}")

    def _ground(self, i: int) -> None:
        """Land vehicle i and take it out of the formation (as a lost one)."""
        self.grounded.add(i)
        self._drop_edges(i)
        self._side_tasks.append(asyncio.ensure_future(self.links[i].command(mav.MAV_CMD_NAV_LAND)))

    def _drop_edges(self, i: int) -> None:
        """Vehicle i leaves the graph: nobody hears it or is repelled by its position."""
        self.adjacency[i, :] = 0.0
        self.adjacency[:, i] = 0.0

    def _fresh_velocity(self) -> np.ndarray:
        """(n,) bool: whose velocity sample is young enough for the tracking stage to act
        on (three control periods, at least TRACK_FRESH_S)."""
        return self.ages_s <= max(TRACK_FRESH_S, 3.0 / self.rate)

    def _fresh_adjacency(self) -> np.ndarray:
        """The graph for this tick: a follower whose state is older than flight.stale_state_s
        leaves the consensus (nobody steers by it) until a fresh sample comes; the leader is
        kept, extrapolated, as every follower's reference."""
        stale = self.ages_s > self.m.flight.stale_state_s
        stale[self.leader] = False
        for i in np.flatnonzero(stale != self._stale):
            if i not in self.lost:
                self.event(f"{self.links[i].name} state {self.ages_s[i]:.2f} s old: out of the consensus"
                           if stale[i] else f"{self.links[i].name} state fresh again: back in the consensus")
        self._stale = stale
        if not stale.any():
            return self.adjacency
        a = self.adjacency.copy()
        a[stale, :] = 0.0
        a[:, stale] = 0.0
        return a

    def _watch_links(self) -> None:
        """A vehicle silent for LOST_AFTER_S is lost: it leaves the graph (nobody hears it
        or is repelled by its stale position) and is no longer commanded; the rest carry on
        or hold by flight.vehicle_loss; without the leader the formation ends. A lost one
        heard again is brought back in or landed, by flight.vehicle_return."""
        now = time.monotonic()
        for i, lk in enumerate(self.links):
            silent_s = (now - lk.state.rx_s) * self.k
            if i in self.lost:
                if silent_s < 1.0 and i not in self._returning and i != self.leader:
                    self._returning.add(i)
                    self._side_tasks.append(asyncio.ensure_future(self._vehicle_back(i)))
                continue
            if silent_s < LOST_AFTER_S:
                continue
            self.lost.add(i)
            self._drop_edges(i)
            policy = self.m.flight.vehicle_loss
            if i == self.leader:
                self.event(f"{lk.name} (the leader) lost: nothing heard for {LOST_AFTER_S:g} s; the formation ends")
                self.phase = "arrived"
            elif policy == "hold":
                self.event(f"{lk.name} lost: nothing heard for {LOST_AFTER_S:g} s; policy hold: all hold")
                self.on_finish, self.phase = "hold", "arrived"
            else:
                self.event(f"{lk.name} lost: nothing heard for {LOST_AFTER_S:g} s; policy continue: "
                           f"{', '.join(l.name for j, l in enumerate(self.links) if j not in self.lost)} fly on")

    def _watch_modes(self) -> None:
        """A live vehicle out of OFFBOARD mid-formation (PX4's own failsafe, a pilot's RC
        switch, another ground station) no longer flies its setpoints, and the rest would
        fly into it: the flight ends under flight.on_abort, raised like the safety policy,
        and that vehicle is left in the mode it was put in (not ours to override)."""
        for i, lk in enumerate(self.links):
            mode = lk.state.custom_mode
            if self._live(i) and mode is not None and mode != px4.OFFBOARD_MODE:   # a returning one is still lost
                self.left_offboard[i] = mode
        if self.left_offboard:
            who = ", ".join(f"{self.links[i].name} (now {px4.mode_name(mode)})" for i, mode in self.left_offboard.items())
            raise GcsError(f"{who} left OFFBOARD mid-formation: its own failsafe, a pilot or another ground "
                           f"station; flight.on_abort ({self.m.flight.on_abort}) for the rest")

    async def _vehicle_back(self, i: int) -> None:
        """Vehicle i is heard again after being lost. Policy rejoin: if it is armed and in
        the air (holding, or still high while landing, in its own failsafe), stream it setpoints, switch it to OFFBOARD
        and give it back its edges; policy land, or a vehicle already down: land it, or
        leave it where it is, out of the formation."""
        lk, policy = self.links[i], self.m.flight.vehicle_return
        try:
            airborne = lk.state.armed and lk.state.landed_state in (mav.MAV_LANDED_STATE_IN_AIR,
                                                                    mav.MAV_LANDED_STATE_LANDING) \
                and -lk.state.pos_ned_m[2] > 2.0
            if self.phase != "formation" or policy == "land" or not airborne:
                why = f"policy {policy}" if policy == "land" or self.phase != "formation" else "not in the air"
                self.event(f"{lk.name} heard again ({why}): landing it, it stays out of the formation")
                self.grounded.add(i)
                self.lost.discard(i)
                if lk.state.armed:
                    await lk.command(mav.MAV_CMD_NAV_LAND)
                return
            self.event(f"{lk.name} heard again: policy rejoin: streaming setpoints, then OFFBOARD")
            self._streaming_to.add(i)
            await self._sleep_mission(1.2)                    # PX4 wants the stream first
            await lk.set_mode(px4.OFFBOARD_MODE, 5.0)
            full = self.m.adjacency
            back = [j for j in range(self.n) if j not in self.lost and j not in self.grounded] + [i]
            self.adjacency[i, back] = full[i, back]
            self.adjacency[back, i] = full[back, i]
            self.lost.discard(i)
            # it may have come back low (PX4's land failsafe): the floor holds again once it
            # has climbed clear of it, as at the start (UAV3 rejoined at 1.9 m, floor 2 m)
            self.watch.at_altitude[i] = False
            self.event(f"{lk.name} back in the formation")
        except GcsError as e:
            self.event(f"{lk.name} could not rejoin ({e}); it stays out")
        finally:
            self._streaming_to.discard(i)
            self._returning.discard(i)

    def _replan_step(self, pos, tm) -> None:
        """Start a re-plan in a worker thread when a pop-up obstacle becomes known (the
        stream must never wait on planning), and swap the paths in when it is done."""
        job = getattr(self, "_replan_job", None)
        if job is None and self.pending and self.pending[0].known_at_s <= tm:
            pop = self.pending.pop(0)
            known = self.m.obstacles_known_at(tm)
            self.obs = Obstacles.of(known, self.m.moving_obstacles, self.m.control.clearance_m)  # avoid it at once
            fut = asyncio.get_running_loop().run_in_executor(
                None, replan_tables, self.m, self.tables.leader, pos[self.leader, :2].copy(), known, self.offsets)
            self._replan_job = (pop, fut)
        elif job is not None and job[1].done():
            pop, fut = job
            self._replan_job = None
            try:
                tables = fut.result()
            except GcsError as e:
                self.event(f"re-plan for {pop.id} failed, keeping the old path: {e}")
                return
            self.tables = tables
            self.cst = resync(self.tables, pos[:, :2], self.cst)
            self.record.tables.append((tm, self.tables))
            self.event(f"{pop.id} known: re-planned, {tables.leader.length_m:.0f} m to go")

    # -------------------------------------------------------------- outputs
    def _write_outputs(self) -> None:
        self._drain_notices()                      # what the vehicles said after the last tick
        r = self.record
        self.summary = {"completed": self.phase == "done", "run_dir": str(self.out),
                        "lost": [self.links[i].name for i in sorted(self.lost)],
                        "landed_by_safety": [self.links[i].name for i in sorted(self.grounded)],
                        "safety_violations": self.violations, "safety_warnings": self.warnings}
        late = np.array(getattr(self, "lateness_s", []) or [0.0]) * 1e3
        self.summary["tick_lateness_ms"] = {"p50": round(float(np.percentile(late, 50)), 3),
                                            "p99": round(float(np.percentile(late, 99)), 3),
                                            "max": round(float(late.max()), 3), "ticks": int(len(late))}
        self.summary["gcs_cpu_s"] = round(time.process_time() - self._cpu0, 3)   # this process only
        self.summary["wall_s"] = round(time.monotonic() - self._wall0, 3)
        self.summary["velocity_response_s"] = self.response.summary()
        try:
            geo.write_tracks(self.out, self.m)
        except Exception as e:                      # a map file never costs the flight's data
            self.summary["tracks_error"] = str(e)
        (self.out / "summary.json").write_text(json.dumps(self.summary, indent=2))
        if len(r.t) >= 2:
            r.arrays()
            # the series runs on formation time; so do its events (events.log keeps mission time)
            t0 = getattr(self, "t_formation", 0.0)
            r.events = [(t - t0, e) for t, e in r.events if 0.0 <= t - t0 <= r.t_s[-1]]
            self.summary["metrics"] = metrics.method_metrics(r, self.m, min(10.0, float(r.t_s[-1]) / 2))
            (self.out / "metrics.json").write_text(json.dumps(self.summary["metrics"], indent=2))
            try:
                from gcs import plot

                if self.plots:
                    plot.sim_figures(self.m, {"flight": r}, self.out)
            except Exception as e:                  # a picture never costs the flight's data
                self.summary["plot_error"] = str(e)


def _plan_and_warm(mission, offsets: np.ndarray, gains: Gains):
    """The plan, and one control step and guard on it, so the compiled kernels are loaded
    (or built, the first time on a machine) here, in the worker thread, not in the first
    formation tick (a guard built there stalled the setpoints past COM_OF_LOSS_T)."""
    tables = plan_tables(mission, offsets)
    n = len(offsets)
    pos = tables.points_m[:, 0]
    st = initial_state(tables, pos, np.zeros((n, 2)))
    obs = Obstacles.of(mission.obstacles, mission.moving_obstacles)
    v, _, _ = control_step(0.0, pos, np.zeros((n, 2)), st, tables, obs, gains, mission.adjacency, offsets,
                           mission.leader_index, 1.0 / mission.control.rate_hz)
    guard(0.0, v, pos, np.zeros((n, 2)), obs, gains)
    return tables


def _unwrap(e: BaseException) -> BaseException:
    """The first real error inside a TaskGroup's ExceptionGroup."""
    while isinstance(e, BaseExceptionGroup):
        inner = [x for x in e.exceptions if not isinstance(x, asyncio.CancelledError)]
        e = (inner or list(e.exceptions))[0]
    return e
