"""`gcs sitl`: real PX4 SITL (SIH quadrotor, no Gazebo) for a mission, one instance per
vehicle, each with its home at the vehicle's mission position.

PX4 is the user's build (`PX4-Autopilot/build/px4_sitl_default`: `bin/px4` and `etc/`),
or its `bin/px4`, or a launcher script that prints the binary's path when called with
`bin`; from `--px4` or the PX4_SITL environment variable. Instance i runs as PX4's own
SITL scripts run it (`px4 -d -w WORK -i i ETC` with the SIH airframe 10040), so it has
system id i + 1 and sends its offboard link to 127.0.0.1:14540 + i (docs/px4-behaviour.md).
Every instance is stopped by its process id when the launcher ends, whatever the cause.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import pymap3d

from gcs.errors import GcsError

if TYPE_CHECKING:
    from gcs.mission import Mission

READY_TEXT = "Ready for takeoff"
AIRFRAME_SIH_QUADX = "10040"
OFFBOARD_PORT_BASE = 14540            # instance i sends its offboard link to 14540 + i


@dataclass(frozen=True)
class Px4Build:
    binary: Path
    etc: Path


def find_px4(path: str | None = None) -> Px4Build:
    """The PX4 build from `path` or $PX4_SITL: a build folder, its bin/px4, or a launcher
    script answering `bin` with the binary's path. One-line GcsError when none is usable."""
    given = path or os.environ.get("PX4_SITL")
    if not given:
        raise GcsError("PX4 SITL: no build given (--px4 PATH or PX4_SITL=PATH: a PX4 build folder "
                       "such as PX4-Autopilot/build/px4_sitl_default, or its bin/px4)")
    p = Path(given).expanduser()
    if p.is_dir():
        binary = p / "bin" / "px4"
    elif p.is_file() and p.name != "px4":                        # a launcher script: ask it
        try:
            out = subprocess.run([str(p), "bin"], capture_output=True, text=True, timeout=300)
        except OSError as e:
            raise GcsError(f"PX4 SITL: {p}: cannot run it: {e.strerror or e}") from None
        if out.returncode != 0 or not out.stdout.strip():
            raise GcsError(f"PX4 SITL: {p} bin: no binary path ({(out.stderr or out.stdout).strip()[:200]})")
        binary = Path(out.stdout.strip().splitlines()[-1])
    else:
        binary = p
    etc = binary.parent.parent / "etc"
    if not (binary.is_file() and os.access(binary, os.X_OK)):
        raise GcsError(f"PX4 SITL: {binary}: no px4 binary there")
    if not (etc / "init.d-posix").is_dir():
        raise GcsError(f"PX4 SITL: {etc}: no PX4 etc/init.d-posix beside the binary")
    return Px4Build(binary, etc)


def homes_lla(mission: Mission) -> list[tuple[float, float, float]]:
    """Each vehicle's home: the mission's geodetic origin plus its position_m (on the ground)."""
    o = mission.geodetic_origin
    out = []
    for v in mission.vehicles:
        lat, lon, alt = pymap3d.ned2geodetic(v.position_m[0], v.position_m[1], 0.0, o.lat_deg, o.lon_deg, o.alt_m)
        out.append((float(lat), float(lon), float(alt)))
    return out


class Px4Swarm:
    """PX4 SIH instances first_instance .. first_instance + n - 1 for a mission's vehicles,
    in a context: started and waited for on enter, stopped (SIGTERM, then SIGKILL) on exit."""

    def __init__(self, mission: Mission, build: Px4Build, first_instance: int = 0, work_dir: Path | None = None,
                 params: dict[str, float] | None = None, ready_timeout_s: float = 60.0):
        self.m, self.build, self.first = mission, build, first_instance
        self._tmp: tempfile.TemporaryDirectory | None = None
        if work_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="gcs-px4-")
            self.work = Path(self._tmp.name)
        else:
            self.work = Path(work_dir)
        self.params = params or {}
        self.ready_timeout_s = ready_timeout_s
        self.procs: list[subprocess.Popen] = []
        self.logs: list[Path] = []

    @property
    def instances(self) -> list[int]:
        return [self.first + i for i in range(len(self.m.vehicles))]

    def connections(self) -> list[tuple[str, int]]:
        """(MAVLink URL, system id) per vehicle, loopback only."""
        return [(f"udpin:127.0.0.1:{OFFBOARD_PORT_BASE + k}", k + 1) for k in self.instances]

    def mission_json(self, source: dict) -> dict:
        """The mission's JSON with every vehicle's connection and sysid filled in."""
        out = json.loads(json.dumps(source))
        for v, (url, sysid) in zip(out["vehicles"], self.connections(), strict=True):
            v["connection"], v["sysid"] = url, sysid
        return out

    def start(self) -> None:
        for k, (lat, lon, alt) in zip(self.instances, homes_lla(self.m), strict=True):
            root = self.work / f"instance{k}"
            root.mkdir(parents=True, exist_ok=True)
            env = dict(os.environ, PX4_SYS_AUTOSTART=AIRFRAME_SIH_QUADX, PX4_SIM_MODEL="sihsim_quadx",
                       PX4_SIMULATOR="sihsim", PX4_HOME_LAT=f"{lat:.9f}", PX4_HOME_LON=f"{lon:.9f}",
                       PX4_HOME_ALT=f"{alt:.3f}")
            env.update({f"PX4_PARAM_{name}": str(value) for name, value in self.params.items()})
            log = root / "px4.log"
            self.logs.append(log)
            with open(log, "w") as f:
                self.procs.append(subprocess.Popen(
                    [str(self.build.binary), "-d", "-w", str(root), "-i", str(k), str(self.build.etc)],
                    stdout=f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, start_new_session=True))
        self._wait_ready()

    def _wait_ready(self) -> None:
        end = time.monotonic() + self.ready_timeout_s
        pending = set(range(len(self.procs)))
        while pending:
            for j in sorted(pending):
                if READY_TEXT in self.logs[j].read_text(errors="replace"):
                    pending.discard(j)
                elif self.procs[j].poll() is not None:
                    tail = self.logs[j].read_text(errors="replace").strip().splitlines()[-1:]
                    raise GcsError(f"PX4 SITL instance {self.instances[j]} ({self.m.vehicles[j].id}) died at start "
                                   f"(code {self.procs[j].returncode}): {' '.join(tail)[:200]}; log {self.logs[j]}")
            if pending and time.monotonic() > end:
                names = ", ".join(self.m.vehicles[j].id for j in sorted(pending))
                raise GcsError(f"PX4 SITL: {names} not ready within {self.ready_timeout_s:g} s (no "
                               f"{READY_TEXT!r}); logs in {self.work}")
            time.sleep(0.1)

    def dead(self) -> list[str]:
        """Vehicles whose PX4 process has exited."""
        return [self.m.vehicles[j].id for j, p in enumerate(self.procs) if p.poll() is not None]

    def stop(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        end = time.monotonic() + 10.0
        for p in self.procs:
            try:
                p.wait(max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)
        self.procs.clear()
        if self._tmp is not None:
            self._tmp.cleanup()

    def __enter__(self) -> Px4Swarm:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def run(mission_path: str, px4: str | None, out: str | None, first_instance: int = 0,
        log: Callable[[str], None] = print) -> int:
    """`gcs sitl`: start the swarm, write the mission for it, wait for Ctrl-C or SIGTERM (or
    an instance dying), stop them all."""
    from gcs import mission

    m = mission.load(mission_path)
    build = find_px4(px4)
    src = json.loads(Path(mission_path).read_text())
    out_path = Path(out) if out else Path(mission_path).with_name(Path(mission_path).stem + "_px4.json")
    stop = {"why": None}

    def on_signal(signum, _frame):
        stop["why"] = signal.Signals(signum).name

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with Px4Swarm(m, build, first_instance) as swarm:
            out_path.write_text(json.dumps(swarm.mission_json(src), indent=2) + "\n")
            for v, (url, sysid), k in zip(m.vehicles, swarm.connections(), swarm.instances, strict=True):
                log(f"{v.id}: PX4 instance {k}, sysid {sysid}, {url}")
            log(f"mission for these vehicles: {out_path}  (gcs fly {out_path}); Ctrl-C stops them")
            while stop["why"] is None:
                dead = swarm.dead()
                if dead:
                    raise GcsError(f"PX4 SITL: {', '.join(dead)} exited; stopping the others")
                time.sleep(0.2)
            log(f"{stop['why']}: stopping {len(swarm.procs)} PX4 instances")
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    return 0
