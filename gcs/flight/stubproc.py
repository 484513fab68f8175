"""Start and stop the bundled sitl-stub for the mission's "stub" vehicles (loopback only)."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

from gcs.errors import GcsError


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class StubProcess:
    """`sitl-stub` for vehicles at spawn points (n, 2), sending to ports this side listens on."""

    def __init__(self, spawns_m, origin_lla, speed_factor: float, extra_args: list[str] | None = None,
                 out_ports: list[int] | None = None):
        """out_ports: where the vehicles send, ports the caller already holds bound (so
        nothing can take them between choosing and binding)."""
        self.spawns, self.origin, self.k = spawns_m, origin_lla, speed_factor
        self.extra = extra_args or []
        self.out_ports = out_ports or [free_udp_port() for _ in spawns_m]
        self.proc: subprocess.Popen | None = None
        self._dir = tempfile.TemporaryDirectory(prefix="gcs-stub-")
        self.log_path = Path(self._dir.name) / "stub.log"

    async def start(self, timeout_s: float = 20.0) -> None:
        ready = Path(self._dir.name) / "ready.json"
        spawn = ";".join(f"{n},{e}" for n, e in self.spawns)
        cmd = [sys.executable, "-m", "sitl_stub", "--spawn", spawn, "--home", ",".join(map(str, self.origin)),
               "--in-ports", ",".join("0" * len(self.spawns)), "--out-ports", ",".join(map(str, self.out_ports)),
               "--speed-factor", str(self.k), "--ready-file", str(ready), "--exit-with-parent", *self.extra]
        self._log = open(self.log_path, "w")   # noqa: SIM115 - the stub's output for its whole life, closed in stop()
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, start_new_session=True)
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while not ready.exists():
            if self.proc.poll() is not None:
                raise GcsError(f"sitl-stub exited at start (code {self.proc.returncode}): "
                               f"{self.log_path.read_text().strip().splitlines()[-1:]}")
            if loop.time() > end:
                raise GcsError(f"sitl-stub did not start within {timeout_s:g} s")
            await asyncio.sleep(0.05)
        self.info = json.loads(ready.read_text())

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        if getattr(self, "_log", None):
            self._log.close()
        self._dir.cleanup()
