"""The stub's MAVLink face: N vehicles in one process on PX4's SITL ports, a fixed-rate
physics loop on a simulated clock (PX4_SIM_SPEED_FACTOR-like), asyncio UDP sockets."""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field, replace
from typing import cast

import numpy as np

from px4wire import physics
from sitl_stub.faults import Faults, FaultyPipe
from sitl_stub.link import Link
from sitl_stub.params import ParamTable
from sitl_stub.vehicle import Px4Vehicle
from sitl_stub.world import TelemetryFrame, World, homes_from_spawns


@dataclass(kw_only=True)
class StubConfig:
    spawns_ned_m: np.ndarray                       # (n, 2 or 3) spawn points in one common NED frame
    origin_lla: tuple[float, ...] = (47.397742, 8.545594, 488.0)      # lat deg, lon deg, alt m
    bind: str = "127.0.0.1"
    target_host: str = "127.0.0.1"
    in_ports: list[int] | None = None               # default 14580 + i (0: ephemeral)
    out_ports: list[int] | None = None              # default 14540 + i
    gcs_link: bool = False                          # PX4's second link: listen 18570 + i, send to 14550
    gcs_in_base: int = 18570                        # 0: ephemeral listen ports for every GCS link
    gcs_out_port: int = 14550
    speed_factor: float = 1.0
    physics_hz: float = 100.0                       # simulated time (the PX4 model: 10 ms is ample for its 0.25 s lag)
    logic_hz: float = 50.0                          # simulated time
    io_hz: float = 100.0                            # real time: wake-ups that run the due ticks and send
    vehicle: physics.VehicleParams = field(default_factory=physics.VehicleParams)
    pos_sigma_m: float = 0.0
    vel_sigma_m_s: float = 0.0
    wind_ned_m_s: tuple[float, ...] | None = None                      # (3,) NED m/s
    seed: int = 0
    faults: Faults = field(default_factory=Faults)
    muted: tuple[int, ...] = ()                     # vehicle indices that never answer
    deny_arm: tuple[int, ...] = ()                  # vehicle indices whose preflight check fails
    dead_vehicles: tuple[int, ...] | None = None    # faults.dead_at_s applies to these only (None: all)
    ekf_ready_s: float = 3.0
    params: dict[str, float] = field(default_factory=dict)
    flyaway: dict[int, tuple[float, float, float]] = field(default_factory=dict)   # index: (from s, vn, ve)
    mode_switch: dict[int, tuple[float, int]] = field(default_factory=dict)      # index: (at s, custom mode)
    signing_key: bytes | None = None                # MAVLink 2 signing on every link (px4wire.signing)
    shared_port: bool = False                       # every offboard link on one socket (in_ports[0], out_ports[0])


class _Endpoint(asyncio.DatagramProtocol):
    """One UDP socket of one link. Replies go to the configured peer until the first
    datagram arrives, then to that datagram's sender for good: PX4 1.16 latches its UDP
    partner once (mavlink_receiver: client source initialised) and never moves it, so a
    later sender, even of garbage, cannot take the telemetry away. Messages from any
    sender are still handled, as PX4 handles them."""

    def __init__(self, server: StubServer, vehicles: list[Px4Vehicle], peer: tuple[str, int], faults: Faults, rng):
        """vehicles: one, or several on one socket (StubConfig.shared_port: one radio
        carrying several vehicles, each answering what is addressed to it)."""
        self.server, self.vehicles, self.peer = server, vehicles, peer
        self.partner_latched = False
        self.transport: asyncio.DatagramTransport | None = None
        k = server.cfg.speed_factor
        self.send_pipe = FaultyPipe(self._sendto, faults, server.now, k, rng) if faults.active else self._sendto
        self.recv_pipe = FaultyPipe(self._deliver, faults, server.now, k, rng) if faults.active else self._deliver
        self.links = [Link(v.sysid, self.send_pipe) for v in vehicles]
        for v, link in zip(vehicles, self.links, strict=True):
            v.links.append(link)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)   # a datagram endpoint's

    def _sendto(self, data: bytes) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(data, self.peer)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if not self.partner_latched:
            self.peer, self.partner_latched = addr, True
        self.recv_pipe(data)

    def _deliver(self, data: bytes) -> None:
        now = self.server.now()
        for vehicle, link in zip(self.vehicles, self.links, strict=True):   # each takes what is for it (target_system)
            for msg in link.feed(data):
                try:
                    vehicle.on_message(msg, link, now)
                except Exception as e:              # one bad message never takes the stub down
                    self.server.errors.append(f"vehicle {vehicle.sysid}: {type(e).__name__}: {e}")
        self.server.flush()

    def error_received(self, exc: Exception) -> None:
        pass                                        # ICMP port unreachable while nobody listens


class StubServer:
    def __init__(self, cfg: StubConfig):
        self.cfg = cfg
        spawns = np.asarray(cfg.spawns_ned_m, float)
        if spawns.shape[1] == 2:
            spawns = np.hstack([spawns, np.zeros((len(spawns), 1))])
        self.n = len(spawns)
        self.world = World(homes_from_spawns(cfg.origin_lla, spawns), cfg.vehicle, cfg.seed,
                           cfg.wind_ned_m_s, cfg.pos_sigma_m, cfg.vel_sigma_m_s)
        self.vehicles = []
        for i in range(self.n):
            params = dict(cfg.params)
            params["MAV_SYS_ID"] = i + 1
            v = Px4Vehicle(i, i + 1, self.world, ParamTable(params), cfg.ekf_ready_s)
            v.muted = i in cfg.muted
            v.deny_arm = i in cfg.deny_arm
            v.flyaway = cfg.flyaway.get(i)
            v.mode_switch = cfg.mode_switch.get(i)
            self.vehicles.append(v)
        self.dt = 1.0 / cfg.physics_hz
        self.ticks = 0
        self.logic_every = max(1, int(round(cfg.physics_hz / cfg.logic_hz)))
        self.endpoints: list[_Endpoint] = []
        self.errors: list[str] = []
        self.ports: list[dict] = []
        self._stop = asyncio.Event()

    def now(self) -> float:
        """Simulated seconds since start."""
        return self.ticks * self.dt

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        cfg = self.cfg
        rng = np.random.default_rng(cfg.seed + 1)
        shared = None
        if cfg.shared_port:                         # one socket for every vehicle's offboard link
            port = cfg.in_ports[0] if cfg.in_ports else 14580
            peer = (cfg.target_host, cfg.out_ports[0] if cfg.out_ports else 14540)
            tr, shared = await loop.create_datagram_endpoint(
                lambda: _Endpoint(self, self.vehicles, peer, cfg.faults, rng), local_addr=(cfg.bind, port))
            for k, link in enumerate(shared.links):
                link.name = "offboard"
                if cfg.signing_key is not None:
                    link.enable_signing(cfg.signing_key, k)
            self.endpoints.append(shared)
        for i, v in enumerate(self.vehicles):
            in_port = cfg.in_ports[i] if cfg.in_ports else 14580 + i
            out_port = cfg.out_ports[i] if cfg.out_ports else 14540 + i
            links = [] if shared else [(in_port, (cfg.target_host, out_port), "offboard")]
            if cfg.gcs_link:
                links.append((cfg.gcs_in_base + i if cfg.gcs_in_base else 0, (cfg.target_host, cfg.gcs_out_port),
                              "gcs"))
            entry = {"sysid": v.sysid}
            if shared is not None and shared.transport is not None:
                entry["offboard_listen"] = shared.transport.get_extra_info("sockname")[1]
                entry["offboard_target"] = shared.peer[1]
            faults = cfg.faults
            if cfg.dead_vehicles is not None and i not in cfg.dead_vehicles:
                faults = replace(faults, dead_at_s=None, back_at_s=None)
            for port, peer, name in links:
                tr, ep = await loop.create_datagram_endpoint(
                    lambda v=v, peer=peer, f=faults: _Endpoint(self, [v], peer, f, rng),  # type: ignore[misc]
                    local_addr=(cfg.bind, port))
                ep.links[0].name = name
                if cfg.signing_key is not None:
                    ep.links[0].enable_signing(cfg.signing_key, len(self.endpoints))
                self.endpoints.append(ep)
                entry[f"{name}_listen"] = tr.get_extra_info("sockname")[1]
                entry[f"{name}_target"] = peer[1]
            self.ports.append(entry)

    def stop(self) -> None:
        self._stop.set()

    def tick(self) -> None:
        """One physics step of every vehicle, their logic when due, and due telemetry
        (queued on the links; flush() sends it)."""
        self.world.step(self.dt)
        self.ticks += 1
        now = self.now()
        if self.ticks % self.logic_every == 0:
            for v in self.vehicles:
                v.update(now)
        frame = TelemetryFrame(self.world, self.world.estimate())
        for v in self.vehicles:
            v.telemetry(now, frame)

    def flush(self) -> None:
        """Send what every link has queued (one datagram per link per tick, as PX4)."""
        for v in self.vehicles:
            for link in v.links:
                link.flush()

    async def run(self, duration_s: float | None = None) -> None:
        """Run until stop() or duration_s of simulated time, paced to the speed factor.

        The loop wakes io_hz times a real second and runs every physics tick due since
        the last wake-up, then sends: each message carries its own simulated time, and
        wake-ups (costly system calls) do not grow with the physics rate or speed factor.
        """
        k = self.cfg.speed_factor
        period = 1.0 / self.cfg.io_hz
        t0 = time.monotonic() - self.now() / k
        max_burst = max(1, int(round(4 * period * k / self.dt)))
        while not self._stop.is_set():
            if duration_s is not None and self.now() >= duration_s - 1e-9:
                break
            due = int((time.monotonic() - t0) * k / self.dt + 1e-9) - self.ticks
            if duration_s is not None:
                due = min(due, int(round((duration_s - self.now()) / self.dt)))
            for _ in range(min(max(due, 0), max_burst)):
                self.tick()
            self.flush()
            if due > max_burst:                    # far behind (a stall): drop the backlog, keep going
                t0 = time.monotonic() - self.now() / k
            wake = t0 + (self.now() / k) + period
            await asyncio.sleep(max(0.0, min(period, wake - time.monotonic())))

    def close(self) -> None:
        for ep in self.endpoints:
            if ep.transport is not None:
                ep.transport.close()
