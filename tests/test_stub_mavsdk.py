"""The stub flown by a client nobody here wrote: MAVSDK (mavsdk.asyncio, C++ core)."""

import asyncio
import math

import numpy as np
import pytest

from sitl_stub.server import StubConfig, StubServer
from tests.stubkit import free_udp_port

mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.component_type import ComponentType  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState  # noqa: E402

K = 2.0          # speed factor; MAVSDK's own timeouts stay in real time
pytestmark = pytest.mark.timeout(120)


async def until(fn, timeout_s: float, step_s: float = 0.1):
    """Await fn() until it returns something true; that value, or None at timeout."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while loop.time() < end:
        v = await fn()
        if v:
            return v
        await asyncio.sleep(step_s)
    return None


async def fly_one(port: int, north_m_s: float, east_m_s: float) -> dict:
    """Connect, wait healthy, arm, take off, offboard velocity, stop, land, disarm."""
    out = {}
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=10)
        assert system is not None, "no autopilot discovered"
        tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)

        async def healthy():
            h = await tel.health()
            return h.is_global_position_ok and h.is_home_position_ok and h.is_armable
        assert await until(healthy, 10), "never healthy"
        await act.set_takeoff_altitude(3.0)
        await act.arm()
        assert await until(tel.armed, 3)
        await act.takeoff()

        async def at_altitude():
            return (await tel.position()).relative_altitude_m > 2.7
        assert await until(at_altitude, 15), "take-off did not reach altitude"
        await asyncio.sleep(1.0 / K + 0.5)
        p0 = await tel.position()
        await off.set_velocity_ned(VelocityNedYaw(north_m_s, east_m_s, 0.0, 0.0))
        await off.start()                     # one setpoint is enough, as on PX4 1.16 (no warm-up)
        out["offboard_active"] = await off.is_active()
        await asyncio.sleep(3.0)
        p1 = await tel.position()
        out["mode_in_offboard"] = FlightMode(await tel.flight_mode()).name
        await off.stop()
        lat0 = math.radians(p0.latitude_deg)
        out["moved_ne_m"] = ((p1.latitude_deg - p0.latitude_deg) * 111_132.0,
                             (p1.longitude_deg - p0.longitude_deg) * 111_320.0 * math.cos(lat0))
        await act.land()

        async def disarmed():
            return not await tel.armed()
        out["disarmed"] = bool(await until(disarmed, 30))
        out["landed"] = LandedState(await tel.landed_state()).name
    return out


async def _run(n: int, vels):
    ports = [free_udp_port() for _ in range(n)]
    server = StubServer(StubConfig(spawns_ned_m=np.stack([np.zeros(n), 10.0 * np.arange(n)], axis=1),
                                   in_ports=[0] * n, out_ports=ports, speed_factor=K))
    await server.start()
    task = asyncio.create_task(server.run())
    try:
        return await asyncio.gather(*(fly_one(p, *v) for p, v in zip(ports, vels, strict=True)))
    finally:
        server.stop()
        await task
        server.close()


def _check(r: dict, north: float, east: float):
    assert r["offboard_active"]
    assert r["mode_in_offboard"] == "OFFBOARD"
    dn, de = r["moved_ne_m"]
    moved = np.array([dn, de])
    want = np.array([north, east]) / np.hypot(north, east)
    assert np.linalg.norm(moved) > 3.0                              # it really moved
    assert moved @ want / np.linalg.norm(moved) > 0.95              # the commanded way
    assert r["disarmed"] and r["landed"] == "ON_GROUND"


def test_mavsdk_flies_two_vehicles_at_once_on_their_own_ports():
    """Each one flies fly_one's whole sequence (a one-vehicle run would repeat it alone)."""
    r1, r2 = asyncio.run(_run(2, [(2.0, 0.0), (0.0, -2.0)]))
    _check(r1, 2.0, 0.0)
    _check(r2, 0.0, -2.0)
