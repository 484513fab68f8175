"""`sitl-stub`: run N PX4-like vehicles on PX4's SITL ports."""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import sys
import time
from pathlib import Path

import numpy as np

from px4wire import physics, px4, signing
from px4wire.errors import WireError
from sitl_stub.faults import Faults
from sitl_stub.server import StubConfig, StubServer

SWITCH_MODES = {"hold": px4.HOLD_MODE, "land": px4.LAND_MODE, "position": px4.custom_mode(px4.POSCTL)}


def _vehicle_at(spec: str, flag: str, form: str, n: int) -> tuple[int, float, str]:
    """A fault's 'I@T:WHAT' (vehicle index, simulated time s, the rest), I in 0..n-1; a
    one-line SystemExit naming flag and form otherwise."""
    who, _, rest = spec.partition("@")
    when, _, what = rest.partition(":")
    try:
        i, t = int(who), float(when)
    except ValueError:
        raise SystemExit(f"sitl-stub: error: {flag} {spec!r}: expected {form}") from None
    if not 0 <= i < n:
        raise SystemExit(f"sitl-stub: error: {flag} {spec!r}: no vehicle {i} (0..{n - 1})")
    return i, t, what


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise SystemExit(f"sitl-stub: error: {what}: expected {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n:
        raise SystemExit(f"sitl-stub: error: {what}: expected {n} comma-separated numbers, got {text!r}")
    return vals


def _ports(text: str | None, n: int, what: str) -> list[int] | None:
    if text is None:
        return None
    try:
        ports = [int(x) for x in text.split(",")]
    except ValueError:
        raise SystemExit(f"sitl-stub: error: {what}: expected comma-separated port numbers, got {text!r}") from None
    if len(ports) != n or not all(0 <= p <= 65535 for p in ports):
        raise SystemExit(f"sitl-stub: error: {what}: expected {n} ports in 0..65535, got {text!r}")
    return ports


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sitl-stub", description="PX4-like MAVLink vehicles for software-in-the-loop "
                                "tests. Instance i: sysid i+1, listens on 14580+i, sends to 14540+i.")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--count", type=int, help="number of vehicles, spawned 5 m apart along east (default 1)")
    src.add_argument("--mission", help="spawn the mission's vehicles where it puts them, at its geodetic origin")
    src.add_argument("--spawn", help="spawn points 'n,e;n,e;...' in metres from the home")
    p.add_argument("--home", help="lat,lon,alt of the common reference point (default PX4's Zurich SITL home)")
    p.add_argument("--bind", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--target-host", default="127.0.0.1", help="where telemetry goes (default 127.0.0.1)")
    p.add_argument("--base-in-port", type=int, default=14580, help="vehicle i listens on this + i (default 14580)")
    p.add_argument("--base-out-port", type=int, default=14540, help="vehicle i sends to this + i (default 14540)")
    p.add_argument("--in-ports",
                   help="comma-separated listen ports, one per vehicle (0 = ephemeral); overrides the base")
    p.add_argument("--out-ports", help="comma-separated target ports, one per vehicle; overrides the base")
    p.add_argument("--shared-port", action="store_true",
                   help="every vehicle on one UDP port (the first listen and target port), as one telemetry radio "
                        "carries several vehicles; each answers what is addressed to its system id")
    p.add_argument("--gcs-port", type=int, default=14550,
                   help="with --gcs-link: where the GCS link sends (default 14550)")
    p.add_argument("--gcs-link", action="store_true", help="also open PX4's GCS link (18570+i -> 14550)")
    p.add_argument("--gcs-in-base", type=int, default=18570, help="with --gcs-link: vehicle i's GCS link listens on "
                   "this + i (0: ephemeral ports)")
    p.add_argument("--speed-factor", type=float, default=1.0, help="simulated seconds per real second")
    p.add_argument("--physics-hz", type=float, default=100.0)
    p.add_argument("--duration", type=float, help="exit after this many simulated seconds")
    p.add_argument("--noise", action="store_true", help="the paper's sensor noise (0.2 m, 0.1 m/s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--wind", help="constant wind n,e,d in m/s")
    p.add_argument("--vehicle", choices=("px4", "paper"), default="px4",
                   help="vehicle model: PX4's velocity control over SIH's quadrotor (default), or the paper's "
                        "limits (eq. 2) on a first-order velocity response (--tau)")
    p.add_argument("--tau", type=float, default=physics.VehicleParams.tau_s,
                   help="--vehicle paper: velocity response time constant, s")
    p.add_argument("--loss", type=float, default=0.0, help="fault: datagram loss probability, each direction")
    p.add_argument("--latency-ms", type=float, default=0.0, help="fault: one-way latency")
    p.add_argument("--jitter-ms", type=float, default=0.0, help="fault: extra uniform latency")
    p.add_argument("--dead-at", type=float, help="fault: every link goes dead at this simulated time, s")
    p.add_argument("--back-at", type=float, help="with --dead-at: the links come back at this simulated time, s")
    p.add_argument("--mute", help="fault: comma-separated vehicle indices that never answer")
    p.add_argument("--deny-arm", help="fault: comma-separated vehicle indices whose preflight check fails")
    p.add_argument("--mode-switch", action="append", default=[], metavar="I@T:MODE",
                   help="fault: from T s on, the first time vehicle I is in OFFBOARD, it is switched to MODE "
                        "(hold, land or position), as a pilot's RC switch or another ground station would "
                        "(e.g. 2@20:hold)")
    p.add_argument("--flyaway", action="append", default=[], metavar="I@T:VN,VE",
                   help="fault: from simulated time T, vehicle I flies (VN, VE) m/s while in OFFBOARD, whatever "
                        "it is sent (other modes still work)")
    p.add_argument("--dead-vehicles", help="with --dead-at: only these comma-separated vehicle indices go dead")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="override a PX4 parameter")
    p.add_argument("--signing-key", metavar="FILE", help="MAVLink 2 signing: key file (64 hex digits or a "
                   "passphrase; mode 600); then only correctly signed frames are obeyed")
    p.add_argument("--ready-file", help="write the bound ports as JSON here once listening")
    p.add_argument("--exit-with-parent", action="store_true",
                   help="stop when the process that started this one is gone (how gcs fly runs it)")
    return p


def _mission_spawns(path: str) -> tuple[np.ndarray, tuple[float, float, float]]:
    """(n, 2) NED spawn positions (m) and the geodetic home (lat deg, lon deg, alt m) of a
    gcs mission file: only the two things the stub needs (vehicles[].position_m and
    geodetic_origin); checking the rest of the mission is the ground station's job."""
    def fail(what: str) -> SystemExit:
        return SystemExit(f"sitl-stub: error: {path}: {what}")
    try:
        root = json.loads(Path(path).read_text())
    except OSError as e:
        raise fail(f"cannot read the mission ({e.strerror or e})") from None
    except ValueError as e:
        raise fail(f"not JSON ({e})") from None
    try:
        spawns = np.array([[float(x) for x in v["position_m"]] for v in root["vehicles"]], float)
        g = root["geodetic_origin"]
        home = (float(g["lat_deg"]), float(g["lon_deg"]), float(g.get("alt_m", 0.0)))
    except (KeyError, TypeError, ValueError) as e:
        raise fail(f"vehicles[].position_m and geodetic_origin are needed, and unreadable ({e!r})") from None
    if spawns.ndim != 2 or spawns.shape[1] != 2 or not len(spawns):
        raise fail("vehicles[].position_m: expected one (north, east) pair per vehicle")
    return spawns, home


def config_from_args(a: argparse.Namespace) -> StubConfig:
    spawns, home = _spawns_and_home(a)
    n = len(spawns)
    params = {}
    for item in a.param:
        name, _, value = item.partition("=")
        try:
            params[name] = float(value)
        except ValueError:
            raise SystemExit(f"sitl-stub: error: --param {item!r}: expected NAME=NUMBER") from None
    if a.speed_factor <= 0:
        raise SystemExit("sitl-stub: error: --speed-factor: must be > 0")
    if not 0 <= a.loss <= 1:
        raise SystemExit("sitl-stub: error: --loss: must be in [0, 1]")
    muted = tuple(int(x) for x in a.mute.split(",")) if a.mute else ()
    deny = tuple(int(x) for x in a.deny_arm.split(",")) if a.deny_arm else ()
    dead = tuple(int(x) for x in a.dead_vehicles.split(",")) if a.dead_vehicles else None
    flyaway, switch = _injected_faults(a, n)
    cfg = StubConfig(
        spawns_ned_m=spawns, bind=a.bind, target_host=a.target_host,
        in_ports=_ports(a.in_ports, n, "--in-ports") or [a.base_in_port + i for i in range(n)],
        out_ports=_ports(a.out_ports, n, "--out-ports") or [a.base_out_port + i for i in range(n)],
        gcs_link=a.gcs_link, gcs_in_base=a.gcs_in_base, gcs_out_port=a.gcs_port, speed_factor=a.speed_factor,
        physics_hz=a.physics_hz,
        vehicle=(physics.VehicleParams() if a.vehicle == "px4" else
                 physics.VehicleParams.paper(tau_s=a.tau, v_max_m_s=10.0, wind_drag_1_s=0.3 if a.wind else 0.0)),
        pos_sigma_m=0.2 if a.noise else 0.0, vel_sigma_m_s=0.1 if a.noise else 0.0,
        wind_ned_m_s=_floats(a.wind, 3, "--wind") if a.wind else None, seed=a.seed,
        faults=Faults(loss=a.loss, latency_s=a.latency_ms / 1e3, jitter_s=a.jitter_ms / 1e3, dead_at_s=a.dead_at,
                      back_at_s=a.back_at), muted=muted, deny_arm=deny,
        dead_vehicles=dead, params=params, flyaway=flyaway, mode_switch=switch, shared_port=a.shared_port)
    if home:
        cfg.origin_lla = home
    if a.signing_key:
        try:
            cfg.signing_key = signing.load_key(a.signing_key)
        except WireError as e:
            raise SystemExit(f"sitl-stub: error: {e}") from None
    return cfg


async def _watch_parent(server: StubServer) -> None:
    """Stop the stub once its parent has died (even by SIGKILL): the vehicles then stop
    with it instead of running on, orphaned."""
    import os

    parent = os.getppid()
    while True:
        await asyncio.sleep(0.5)
        if os.getppid() != parent:
            print("sitl-stub: parent process gone, stopping", file=sys.stderr, flush=True)
            server.stop()
            return


async def _main(cfg: StubConfig, duration: float | None, ready_file: str | None, exit_with_parent: bool = False) -> int:
    server = StubServer(cfg)
    try:
        await server.start()
    except OSError as e:
        print(f"sitl-stub: error: cannot open UDP port: {e.strerror or e}", file=sys.stderr)
        return 2
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, server.stop)
    info = json.dumps({"vehicles": server.ports, "speed_factor": cfg.speed_factor})
    if ready_file:
        with open(ready_file + ".tmp", "w") as f:
            f.write(info)
        import os

        os.replace(ready_file + ".tmp", ready_file)
    print(f"sitl-stub: {server.n} vehicle(s) ready {info}", flush=True)
    cpu0, wall0 = time.process_time(), time.monotonic()
    watcher = asyncio.create_task(_watch_parent(server)) if exit_with_parent else None
    try:
        await server.run(duration)
    finally:
        server.close()
        if watcher is not None:
            watcher.cancel()
    cpu, wall = time.process_time() - cpu0, time.monotonic() - wall0
    print(f"sitl-stub: stopped: {server.now():.2f} simulated s in {wall:.2f} real s, CPU {cpu:.2f} s "
          f"({100 * cpu / max(wall, 1e-9):.0f} % of one core)", flush=True)
    for err in server.errors[:5]:
        print(f"sitl-stub: {err}", file=sys.stderr)
    return 0


def _spawns_and_home(a) -> tuple[np.ndarray, tuple | None]:
    """(spawn positions (n, 2) NED m, home (lat, lon, alt) or None) from --mission, --spawn or --count."""
    home = _floats(a.home, 3, "--home") if a.home else None
    if a.mission:
        spawns, mission_home = _mission_spawns(a.mission)
        return spawns, home or mission_home
    if a.spawn:
        return np.array([_floats(s, 2, "--spawn") for s in a.spawn.split(";")]), home
    n = a.count or 1
    if n < 1:
        raise SystemExit("sitl-stub: error: --count: must be at least 1")
    return np.stack([np.zeros(n), 5.0 * np.arange(n)], axis=1), home


def _injected_faults(a, n: int) -> tuple[dict, dict]:
    """--flyaway and --mode-switch: {vehicle index: (from s, vn, ve)}, {vehicle index: (at s, custom mode)}."""
    flyaway = {}
    for spec in a.flyaway:
        i, t, vel = _vehicle_at(spec, "--flyaway", "I@T:VN,VE, e.g. 0@20:0,-8", n)
        try:
            vn, ve = (float(x) for x in vel.split(","))
        except ValueError:
            raise SystemExit(f"sitl-stub: error: --flyaway {spec!r}: expected I@T:VN,VE, e.g. 0@20:0,-8") from None
        flyaway[i] = (t, vn, ve)
    switch = {}
    for spec in a.mode_switch:
        i, t, mode = _vehicle_at(spec, "--mode-switch", "I@T:MODE, e.g. 2@20:hold", n)
        if mode not in SWITCH_MODES:
            raise SystemExit(f"sitl-stub: error: --mode-switch {spec!r}: MODE is one of {', '.join(SWITCH_MODES)}")
        switch[i] = (t, SWITCH_MODES[mode])
    return flyaway, switch


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    cfg = config_from_args(a)
    return asyncio.run(_main(cfg, a.duration, a.ready_file, a.exit_with_parent))


if __name__ == "__main__":
    sys.exit(main())
