"""The ground station killed with SIGKILL mid-flight, flying vehicles it did not start: every
vehicle leaves OFFBOARD within COM_OF_LOSS_T (plus a heartbeat period to see it) and lands
(flight.offboard_loss, set before arming) as PX4 would, and none comes near another."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from px4wire import px4  # noqa: E402
from tests.conftest import low  # noqa: E402
from tests.stubkit import free_udp_port, wait_for  # noqa: E402

pytestmark = pytest.mark.timeout(120)


def test_sigkill_mid_flight_every_vehicle_leaves_offboard_and_lands_apart(tmp_path, paper_doc):
    low(paper_doc)
    n = len(paper_doc["vehicles"])
    ports = [free_udp_port() for _ in range(n)]
    watch_port = free_udp_port()
    watch = mavutil.mavlink_connection(f"udpin:127.0.0.1:{watch_port}", dialect="common")
    for v, p in zip(paper_doc["vehicles"], ports, strict=True):
        v["connection"] = f"udpin:127.0.0.1:{p}"
    mission = tmp_path / "external.json"
    mission.write_text(json.dumps(paper_doc))
    ready = tmp_path / "ready.json"
    stub = subprocess.Popen([sys.executable, "-m", "sitl_stub", "--mission", str(mission), "--in-ports",
                             ",".join("0" * n), "--out-ports", ",".join(map(str, ports)), "--gcs-link",
                             "--gcs-in-base", "0", "--gcs-port", str(watch_port), "--ready-file", str(ready)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    gcs = None
    try:
        assert wait_for(ready.exists, 15.0)
        out = tmp_path / "run"
        gcs = subprocess.Popen([sys.executable, "-m", "gcs", "fly", str(mission), "--quiet", "--no-plots", "--out",
                                str(out)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        events = out / "events.log"
        assert wait_for(lambda: events.exists() and "formation: flying" in events.read_text(), 60.0), \
            events.read_text() if events.exists() else "no events"
        end = time.time() + 2.0
        while time.time() < end:                        # drain: what the watcher reads next is new
            watch.recv_match(blocking=True, timeout=0.05)
        while watch.recv_match() is not None:
            pass
        gcs.send_signal(signal.SIGKILL)
        gcs.wait(5)
        t_kill = time.time()
        hb, pos = {}, []                                # per sysid: first non-OFFBOARD heartbeat time, mode
        while time.time() < t_kill + 6.0:
            m = watch.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            sysid = m.get_srcSystem()
            if m.get_type() == "HEARTBEAT" and m.custom_mode != px4.OFFBOARD_MODE and sysid not in hb:
                hb[sysid] = (m._timestamp - t_kill, m.custom_mode)
            elif m.get_type() == "GLOBAL_POSITION_INT":
                pos.append((m._timestamp, sysid, m.lat * 1e-7, m.lon * 1e-7, m.relative_alt * 1e-3))
        loss_t = 1.0                                    # COM_OF_LOSS_T, the stub's default (PX4's)
        for sysid in range(1, n + 1):
            assert sysid in hb, f"vehicle {sysid} still in OFFBOARD 6 s after the kill"
            dt, mode = hb[sysid]
            assert dt < loss_t + 1.2, (sysid, dt)       # + one heartbeat period to see the change
            assert mode == px4.LAND_MODE, (sysid, px4.mode_name(mode), events.read_text())
        # nothing collides: horizontal distances at each instant stay above the minimum
        import pymap3d
        lat0, lon0 = paper_doc["geodetic_origin"]["lat_deg"], paper_doc["geodetic_origin"]["lon_deg"]
        last = {}
        closest = np.inf
        for _t, sysid, lat, lon, _alt in pos:
            last[sysid] = np.array(pymap3d.geodetic2ned(lat, lon, 0.0, lat0, lon0, 0.0)[:2])
            if len(last) == n:
                pts = np.array(list(last.values()))
                d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(n) * 1e9
                closest = min(closest, d.min())
        assert closest > paper_doc["safety"]["min_separation_m"], closest
        alts = {s: [a for _, s2, _, _, a in pos if s2 == s] for s in range(1, n + 1)}
        assert all(a[-1] < a[0] - 1.0 for a in alts.values()), {s: (a[0], a[-1]) for s, a in alts.items()}
    finally:
        if gcs is not None and gcs.poll() is None:
            gcs.kill()
        os.killpg(stub.pid, signal.SIGTERM)
        stub.wait(10)
        watch.close()
