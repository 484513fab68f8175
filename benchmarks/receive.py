"""The receive path's cost per datagram: a vehicle link (gcs.link.vehicle.VehicleLink)
fed the telemetry one stub vehicle sends a flight (per second: 50 GLOBAL_POSITION_INT,
5 EXTENDED_SYS_STATE, 2 SYS_STATUS, 1 HEARTBEAT, 1 HOME_POSITION, 1 TIMESYNC), one frame
per datagram as PX4 sends them, through

- the fast path (gcs.link.wire: frames split with struct, CRC by fastcrc, only the
  frames the link reads decoded, GLOBAL_POSITION_INT read with struct), and
- the baseline, pymavlink's parser on every frame (the path signed links and TCP and
  serial streams take).

Prints microseconds per datagram and the ratio in the same process; asserts nothing.
pymavlink's C parser (mavnative) is not in its wheels, so it is not a candidate here.

    .venv/bin/python benchmarks/receive.py [--seconds 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from pymavlink.dialects.v20 import common as mav  # noqa: E402

from gcs.link.urls import Endpoint  # noqa: E402
from gcs.link.vehicle import VehicleLink  # noqa: E402

ORIGIN = (47.397742, 8.545594, 488.0)


def telemetry(seconds: float) -> list[bytes]:
    """What one vehicle sends in `seconds`, one frame per datagram, in time order."""
    enc = mav.MAVLink(None, 1, 1)
    out = []
    for k in range(int(seconds * 50)):
        t_ms = 20 * k
        out.append(mav.MAVLink_global_position_int_message(t_ms, 473977420 + k, 85455940, 500000, 10000, 150, -20, 3,
                                                           9000).pack(enc))
        if k % 10 == 0:
            out.append(mav.MAVLink_extended_sys_state_message(0, 2).pack(enc))
        if k % 25 == 0:
            out.append(mav.MAVLink_sys_status_message(0, 0, 0x10000000, 500, 12000, -1, -1, 0, 0, 0, 0, 0, 0).pack(enc))
        if k % 50 == 0:
            out.append(mav.MAVLink_heartbeat_message(2, 12, 157, 393216, 4, 3).pack(enc))
            out.append(mav.MAVLink_home_position_message(473977420, 85455940, 488000, 0, 0, 0, [1, 0, 0, 0],
                                                         0, 0, 0).pack(enc))
            out.append(mav.MAVLink_timesync_message(0, t_ms * 1_000_000).pack(enc))
    return out


def per_datagram_us(datagrams: list[bytes], fast: bool) -> float:
    async def go() -> float:
        link = VehicleLink("UAV1", Endpoint("udpin", "127.0.0.1", 0), ORIGIN, None, expect_sysid=1)
        link.signed = not fast                       # the signed links' path: pymavlink's parser on every frame
        link.send = lambda msg: None                 # no transport: TIMESYNC answers go nowhere
        t0 = time.perf_counter()
        for d in datagrams:
            link._on_bytes(d, addr=("127.0.0.1", 14540))
        dt = time.perf_counter() - t0
        assert link.state.pos_ned_m is not None and link.state.armed
        return dt
    return 1e6 * asyncio.run(go()) / len(datagrams)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="seconds of one vehicle's telemetry")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    data = telemetry(a.seconds)
    print(f"## receive path: {len(data)} datagrams ({a.seconds:g} s of one vehicle's telemetry), best of {a.repeats}")
    base = min(per_datagram_us(data, fast=False) for _ in range(a.repeats))
    fast = min(per_datagram_us(data, fast=True) for _ in range(a.repeats))
    print(f"{'path':<44} {'us per datagram':>16} {'vs baseline':>12}")
    print(f"{'baseline: pymavlink parser, every frame':<44} {base:>16.2f} {1.0:>11.2f}x")
    print(f"{'gcs.link.wire: split, decode what is read':<44} {fast:>16.2f} {base / fast:>11.2f}x")
    print(f"(at 100 vehicles, 60 datagrams a second each: {6000 * fast / 1e4:.1f} % of a core against"
          f" {6000 * base / 1e4:.1f} %, before the socket reads)")


if __name__ == "__main__":
    main()
