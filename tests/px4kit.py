"""Real PX4 SITL for the tests: where the build is, and a plain UDP MAVLink client that
talks to a stub vehicle or a PX4 instance the same way (loopback, bounded waits)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from pymavlink import mavutil

from gcs.flight.stubproc import free_udp_port
from px4wire import px4
from tests.conftest import ROOT

SHARED_LAUNCHER = ROOT.parent / "shared" / "px4-sitl" / "px4-sitl"


def px4_path() -> str | None:
    """$PX4_SITL, else the shared build beside the repository, else None."""
    env = os.environ.get("PX4_SITL")
    if env:
        return env
    return str(SHARED_LAUNCHER) if SHARED_LAUNCHER.is_file() else None


def require_px4():
    """The PX4 build (gcs.flight.sitl.Px4Build), or skip the test with the reason."""
    from gcs.errors import GcsError
    from gcs.flight.sitl import find_px4

    path = px4_path()
    if path is None:
        pytest.skip("no PX4 SITL: set PX4_SITL to a PX4 build (bin/px4 + etc/) or put shared/px4-sitl beside the repo")
    try:
        return find_px4(path)
    except GcsError as e:
        pytest.skip(f"PX4 SITL unusable: {e}")


ORIGIN = SimpleNamespace(lat_deg=47.397742, lon_deg=8.545594, alt_m=488.0)


def one_vehicle_mission(north_m: float = 0.0, east_m: float = 0.0):
    """The smallest thing gcs.flight.sitl.Px4Swarm needs: one vehicle and an origin."""
    return SimpleNamespace(geodetic_origin=ORIGIN, vehicles=[SimpleNamespace(id="V1", position_m=(north_m, east_m))])


class Target:
    """One vehicle to test against: `url` for a client, `vehicle_port` where it listens,
    `sysid`; stop() ends it."""

    def __init__(self, kind: str, url: str, vehicle_port: int, sysid: int, stop):
        self.kind, self.url, self.vehicle_port, self.sysid, self._stop = kind, url, vehicle_port, sysid, stop

    def stop(self) -> None:
        self._stop()


def start_stub() -> Target:
    """A one-vehicle sitl-stub process in real time, sending to a free loopback port."""
    out_port = free_udp_port()
    d = tempfile.TemporaryDirectory(prefix="px4kit-stub-")
    ready = Path(d.name) / "ready.json"
    proc = subprocess.Popen([sys.executable, "-m", "sitl_stub", "--spawn", "0,0", "--in-ports", "0",
                             "--out-ports", str(out_port), "--ready-file", str(ready)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 20
    while not ready.exists():
        if proc.poll() is not None or time.monotonic() > end:
            proc.kill()
            raise RuntimeError("sitl-stub did not start")
        time.sleep(0.05)
    info = json.loads(ready.read_text())
    in_port = info["vehicles"][0]["offboard_listen"]

    def stop():
        proc.terminate()
        proc.wait(10)
        d.cleanup()

    return Target("stub", f"udpin:127.0.0.1:{out_port}", in_port, 1, stop)


def start_px4(instance: int) -> Target:
    from gcs.flight.sitl import Px4Swarm

    swarm = Px4Swarm(one_vehicle_mission(), require_px4(), first_instance=instance)
    swarm.start()
    return Target("px4", swarm.connections()[0][0], 14580 + instance, instance + 1, swarm.stop)


class Client:
    """pymavlink over UDP with a reader thread: the newest message of each type, every
    message counted, a 1 Hz GCS heartbeat."""

    def __init__(self, target: Target):
        self.t = target
        self.c = mavutil.mavlink_connection(target.url, source_system=255, source_component=190)
        self.lock = threading.RLock()                  # wait() holds it while its predicate reads
        self.last: dict[str, object] = {}
        self.count: dict[str, int] = {}
        self.log: list = []
        self._run = True
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._hb = threading.Thread(target=self._heartbeat, daemon=True)
        self._hb.start()

    def _read(self) -> None:
        while self._run:
            m = self.c.recv_match(blocking=True, timeout=0.1)
            if m is None or m.get_type() == "BAD_DATA" or m.get_srcSystem() != self.t.sysid:
                continue
            with self.lock:
                self.last[m.get_type()] = m
                self.count[m.get_type()] = self.count.get(m.get_type(), 0) + 1
                self.log.append((time.monotonic(), m))

    def _heartbeat(self) -> None:
        while self._run:
            self.c.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            time.sleep(1.0)

    def wait(self, pred, timeout_s: float, step_s: float = 0.02) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self.lock:
                if pred(self):
                    return True
            time.sleep(step_s)
        return False

    def msg(self, type_: str):
        with self.lock:
            return self.last.get(type_)

    def vehicle_s_at(self, t0: float, pred, kind: str) -> tuple[float, float] | None:
        """(receive time, the vehicle's own clock in s) at the first message of this kind
        received after t0 that satisfies pred; the clock is the time_boot_ms of the message
        before it, so immune to this reader's lag."""
        boot_ms = None
        with self.lock:
            for t, m in self.log:
                if m.get_type() == kind:
                    if t >= t0 and pred(m) and boot_ms is not None:
                        return t, boot_ms / 1e3
                elif hasattr(m, "time_boot_ms"):
                    boot_ms = m.time_boot_ms
        return None

    def since(self, t0: float, type_: str) -> list:
        with self.lock:
            return [m for t, m in self.log if t >= t0 and m.get_type() == type_]

    @property
    def mode(self) -> int | None:
        hb = self.msg("HEARTBEAT")
        return None if hb is None else hb.custom_mode

    @property
    def armed(self) -> bool:
        hb = self.msg("HEARTBEAT")
        return bool(hb and hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def command(self, cmd: int, *p: float, timeout_s: float = 3.0) -> int | None:
        """The last COMMAND_ACK result for cmd within a short window (PX4 may answer twice)."""
        t0 = time.monotonic()
        p = list(p) + [0.0] * (7 - len(p))
        self.c.mav.command_long_send(self.t.sysid, 1, cmd, 0, *p)
        if not self.wait(lambda s: any(a.command == cmd for a in s.since(t0, "COMMAND_ACK")), timeout_s):
            return None
        time.sleep(0.3)
        acks = [a for a in self.since(t0, "COMMAND_ACK") if a.command == cmd]
        return acks[-1].result

    def velocity(self, vn: float, ve: float, vd: float) -> None:
        self.c.mav.set_position_target_local_ned_send(0, self.t.sysid, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, 0x0DC7,
                                                      0, 0, 0, vn, ve, vd, 0, 0, 0, 0, 0)

    def set_offboard(self) -> int | None:
        return self.command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, px4.OFFBOARD, 0)

    def close(self) -> None:
        self._run = False
        self._reader.join(1)
        self._hb.join(2)
        self.c.close()
