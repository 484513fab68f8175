"""Stub cost and telemetry rates for N = 1, 10, 100 vehicles in one process at PX4's
default stream rates, in real time (speed factor 1). Prints a table; asserts nothing.

    .venv/bin/python benchmarks/stub.py [--seconds S] [--counts 1,10,100]

The stub runs as its own process (`sitl-stub`) and reports its CPU; this script receives
every vehicle's telemetry on loopback and counts each message id from the MAVLink 2
header, so the receiver's cost is not the stub's.
"""

from __future__ import annotations

import argparse
import re
import selectors
import socket
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from sitl_stub.link import DEFAULT_RATES_HZ  # noqa: E402

NAMES = {0: "HEARTBEAT", 1: "SYS_STATUS", 245: "EXT_SYS_STATE", 32: "LOCAL_POS", 33: "GLOBAL_POS",
         30: "ATTITUDE", 242: "HOME_POS", 24: "GPS_RAW"}


def run(n: int, seconds: float) -> dict:
    socks = []
    sel = selectors.DefaultSelector()
    for i in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ, i)
        socks.append(s)
    ports = ",".join(str(s.getsockname()[1]) for s in socks)
    exe = ROOT / ".venv" / "bin" / "sitl-stub"
    warm = 2.0
    proc = subprocess.Popen([str(exe) if exe.exists() else "sitl-stub", "--count", str(n), "--in-ports",
                             ",".join("0" * n), "--out-ports", ports, "--duration", str(seconds + warm)],
                            stdout=subprocess.PIPE, text=True)
    counts = [Counter() for _ in range(n)]
    first, last = [dict() for _ in range(n)], [dict() for _ in range(n)]
    t_start = None
    while True:
        for key, _ in sel.select(timeout=0.2):
            s = key.fileobj
            while True:
                try:
                    data = s.recv(2048)
                except BlockingIOError:
                    break
                now = time.monotonic()
                if t_start is None:
                    t_start = now
                if warm <= now - t_start <= warm + seconds:
                    i = 0                                   # PX4 packs several frames in a datagram
                    while i + 12 <= len(data) and data[i] == 0xFD:
                        mid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
                        counts[key.data][mid] += 1
                        first[key.data].setdefault(mid, now)
                        last[key.data][mid] = now
                        i += 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        if proc.poll() is not None:
            break
    out = proc.stdout.read()
    m = re.search(r"stopped: ([\d.]+) simulated s in ([\d.]+) real s, CPU ([\d.]+) s", out)
    sim_s, wall_s, cpu_s = (float(x) for x in m.groups())
    for s in socks:
        s.close()
    def rate(v: int, mid: int) -> float:
        c = counts[v][mid]
        span = last[v].get(mid, 0) - first[v].get(mid, 0)
        return (c - 1) / span if c > 2 and span > 0 else c / seconds

    rates = {mid: [rate(v, mid) for v in range(n)] for mid in DEFAULT_RATES_HZ}
    return {"n": n, "cpu_per_sim_s": cpu_s / sim_s, "core_share": cpu_s / wall_s, "rates": rates}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0, help="measured window, real seconds")
    ap.add_argument("--counts", default="1,10,100")
    a = ap.parse_args()
    print("## sitl-stub at PX4's default rates, speed factor 1")
    print(f"{'N':>4} {'CPU s per sim s':>16} {'share of a core':>16}   worst stream vs its rate (min over vehicles)")
    for n in (int(x) for x in a.counts.split(",")):
        r = run(n, a.seconds)
        worst = []
        for mid, hz in DEFAULT_RATES_HZ.items():
            lo = min(r["rates"][mid])
            worst.append(f"{NAMES[mid]} {lo:.1f}/{hz:g} Hz ({100 * (lo / hz - 1):+.0f} %)")
        print(f"{n:>4} {r['cpu_per_sim_s']:>16.3f} {100 * r['core_share']:>15.0f}%   " + ", ".join(worst[:4]))
        print(f"{'':>38}   " + ", ".join(worst[4:]))
    print("(target: 100 vehicles under half a core, every stream within 5 % of its rate; a rate is"
          " (count - 1) / span of arrival times on the receiving socket)")


if __name__ == "__main__":
    main()
