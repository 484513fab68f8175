"""Helpers to run the stub inside a test: a StubServer on its own thread and event loop,
on ephemeral loopback ports, and a pymavlink client for each vehicle."""

from __future__ import annotations

import asyncio
import contextlib
import os
import threading
import time

import numpy as np

os.environ.setdefault("MAVLINK20", "1")              # pymavlink's mavutil speaks MAVLink 1 otherwise
from pymavlink import mavutil  # noqa: E402

from gcs.flight.stubproc import free_udp_port  # noqa: E402,F401  (re-exported for the tests)
from sitl_stub.server import StubConfig, StubServer  # noqa: E402

ORIGIN = StubConfig.origin_lla                 # the stub's default geodetic origin (lat, lon, alt)


@contextlib.contextmanager
def running_stub(n: int = 1, out_ports: list[int] | None = None, **cfg):
    """Yield a started StubServer with n vehicles listening on ephemeral ports and sending
    to out_ports (fresh free ports by default); stopped and closed on exit."""
    out_ports = out_ports or [free_udp_port() for _ in range(n)]
    spawns = cfg.pop("spawns_ned_m", np.stack([np.zeros(n), 5.0 * np.arange(n)], axis=1))
    server = StubServer(StubConfig(spawns_ned_m=spawns, in_ports=[0] * n, out_ports=out_ports, **cfg))
    loop = asyncio.new_event_loop()
    started = threading.Event()

    def main():
        asyncio.set_event_loop(loop)

        async def go():
            await server.start()
            started.set()
            await server.run()
        loop.run_until_complete(go())
        server.close()

    thread = threading.Thread(target=main, daemon=True)
    thread.start()
    assert started.wait(10), "stub did not start"
    server.out_ports = out_ports
    try:
        yield server
    finally:
        loop.call_soon_threadsafe(server.stop)
        thread.join(10)
        loop.close()


class Client:
    """A pymavlink ground station for one stub vehicle (a client nobody here wrote)."""

    def __init__(self, server: StubServer, index: int = 0, sysid: int = 255, heartbeat: bool = True):
        self.server, self.index = server, index
        self.target = index + 1
        self.seen: list = []
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{server.out_ports[index]}", source_system=sysid,
                                               dialect="common")
        # the vehicle learns our address from our first packet (as PX4 does)
        self.conn.target_system, self.conn.target_component = self.target, 1
        addr = ("127.0.0.1", server.ports[index]["offboard_listen"])
        self.conn.clients.add(addr)                    # udpin replies to known clients only
        self.conn.clients_last_alive[addr] = time.time()
        if heartbeat:
            self.heartbeat()

    @property
    def mav(self):
        return self.conn.mav

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def mark(self) -> int:
        """A cursor: recv(since=mark) also sees what arrived after this point."""
        self._pump(0.0)
        return len(self.seen)

    def _pump(self, timeout: float) -> None:
        m = self.conn.recv_msg() if timeout == 0 else self.conn.recv_match(blocking=True, timeout=timeout)
        while m is not None:
            if m.get_type() != "BAD_DATA":
                self.seen.append((time.monotonic(), m))
            m = self.conn.recv_msg()

    def recv(self, type_, timeout: float = 5.0, cond=None, since: int | None = None):
        """The first message of type_ (a name or a list) satisfying cond that arrived after
        `since` (default: now), waiting up to timeout; None if none."""
        types = {type_} if isinstance(type_, str) else set(type_)
        k = self.mark() if since is None else since
        end = time.monotonic() + timeout
        while True:
            while k < len(self.seen):
                m = self.seen[k][1]
                k += 1
                if m.get_type() in types and (cond is None or cond(m)):
                    return m
            left = end - time.monotonic()
            if left <= 0:
                return None
            self._pump(min(left, 0.05))

    def pump_until(self, pred, timeout: float) -> bool:
        """Keep reading (so the socket buffer never overflows) until pred() or timeout."""
        end = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > end:
                return False
            self._pump(0.01)
        return True

    def all(self, type_, since: int = 0) -> list:
        self._pump(0.0)
        return [(t, m) for t, m in self.seen[since:] if m.get_type() == type_]

    def command(self, command: int, *params: float, timeout: float = 3.0, target: int | None = None):
        """Send COMMAND_LONG and return every COMMAND_ACK for it within a short window (PX4
        may answer twice); [] on timeout."""
        p = list(params) + [0.0] * (7 - len(params))
        k = self.mark()
        self.mav.command_long_send(target or self.target, 1, command, 0, *p)
        first = self.recv("COMMAND_ACK", timeout, cond=lambda m: m.command == command, since=k)
        if first is None:
            return []
        time.sleep(0.3)
        self._pump(0.0)
        return [m for _, m in self.seen[k:] if m.get_type() == "COMMAND_ACK" and m.command == command]

    def velocity(self, vn: float, ve: float, vd: float, frame: int = mavutil.mavlink.MAV_FRAME_LOCAL_NED) -> None:
        self.mav.set_position_target_local_ned_send(0, self.target, 1, frame, 0x0DC7, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0,
                                                    0)

    def close(self) -> None:
        self.conn.close()


def wait_for(pred, timeout: float, step: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return pred()


async def await_for(pred, timeout: float, step: float = 0.02) -> bool:
    """wait_for on the event loop: pred() true within timeout (real) seconds, the loop running meanwhile."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        await asyncio.sleep(step)
    return pred()


class Streamer:
    """Sends velocity setpoints from a thread at `hz` real-time until stopped; change
    .vel_ned to change the command."""

    def __init__(self, client: Client, vel_ned=(0.0, 0.0, 0.0), hz: float = 20.0, send=None):
        self.client, self.vel_ned, self.hz = client, tuple(vel_ned), hz
        self.send = send or (lambda: self.client.velocity(*self.vel_ned))
        self._stop = threading.Event()
        self.last_sent_sim_s = None
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            # read the clock before sending: read after, the stub's thread may have ticked
            # in between (at 5x a GIL hand-over is several ticks) and the setpoint would look
            # younger than it is: an offboard loss measured 0.95 s after a 1 s timeout
            t_sim_s = self.client.server.now()
            self.send()
            self.last_sent_sim_s = t_sim_s
            self._stop.wait(1.0 / self.hz)

    def __enter__(self):
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)

    def __exit__(self, *exc):
        self.stop()


def fuzzed_frames(rng, good: list[bytes], n: int = 1500) -> list[bytes]:
    """n datagrams for fuzzing a parser: random bytes, and valid frames from `good`
    truncated, with a bad checksum, with bytes changed, or repeated and glued to garbage."""
    out = []
    for _ in range(n):
        kind = rng.randrange(5)
        g = bytearray(rng.choice(good))
        if kind == 0:
            out.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
        elif kind == 1:
            out.append(bytes(g[: rng.randrange(1, len(g))]))                      # truncated
        elif kind == 2:
            g[-1] ^= 0xFF                                                         # bad checksum
            out.append(bytes(g))
        elif kind == 3:
            for _ in range(rng.randrange(1, 4)):
                g[rng.randrange(len(g))] = rng.randrange(256)                     # mutated
            out.append(bytes(g))
        else:
            out.append(bytes(g) * rng.randrange(1, 4) + bytes(rng.randrange(256) for _ in range(5)))
    return out
