"""gcs sitl's launcher without PX4: a stand-in px4 executable that reports ready (or dies),
so homes, ports, the written mission, stopping by pid and the one-line errors are checked
anywhere; tests/test_px4_flight.py flies the real thing."""

import json
import os
import signal
import subprocess
import sys
import time

import pymap3d
import pytest

from gcs.errors import GcsError
from gcs.flight.sitl import Px4Swarm, find_px4, homes_lla
from tests.conftest import PAPER


def _fake_build(tmp_path, body: str):
    root = tmp_path / "build"
    (root / "bin").mkdir(parents=True)
    (root / "etc" / "init.d-posix").mkdir(parents=True)
    px4 = root / "bin" / "px4"
    px4.write_text("#!/usr/bin/env bash\n" + body)
    px4.chmod(0o755)
    return root


READY = 'echo "home $PX4_HOME_LAT $PX4_HOME_LON $PX4_HOME_ALT instance $5"; echo "Ready for takeoff!"; exec sleep 300\n'


def test_find_px4_accepts_a_build_folder_or_its_binary_and_names_what_is_missing(tmp_path, monkeypatch):
    root = _fake_build(tmp_path, READY)
    assert find_px4(str(root)).binary == root / "bin" / "px4"
    assert find_px4(str(root / "bin" / "px4")).etc == root / "etc"
    monkeypatch.delenv("PX4_SITL", raising=False)
    with pytest.raises(GcsError, match="no build given"):
        find_px4(None)
    with pytest.raises(GcsError, match="no px4 binary"):
        find_px4(str(tmp_path / "nowhere"))


def test_swarm_homes_ports_mission_and_stop(tmp_path, paper_mission, paper_doc):
    root = _fake_build(tmp_path, READY)
    with Px4Swarm(paper_mission, find_px4(str(root)), first_instance=3, work_dir=tmp_path / "w") as swarm:
        pids = [p.pid for p in swarm.procs]
        doc = swarm.mission_json(paper_doc)
        assert [v["connection"] for v in doc["vehicles"]] == [f"udpin:127.0.0.1:{14543 + i}" for i in range(3)]
        assert [v["sysid"] for v in doc["vehicles"]] == [4, 5, 6]
        logs = [log.read_text() for log in swarm.logs]
    for pid in pids:                                        # stopped by pid on exit
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    o = paper_mission.geodetic_origin
    for text, v, (lat, lon, alt) in zip(logs, paper_mission.vehicles, homes_lla(paper_mission), strict=True):
        got = [float(x) for x in text.split()[1:4]]
        assert got[:2] == pytest.approx([lat, lon], abs=1e-9) and got[2] == pytest.approx(alt, abs=1e-3)  # alt in mm
        n, e, _ = pymap3d.geodetic2ned(got[0], got[1], got[2], o.lat_deg, o.lon_deg, o.alt_m)
        assert (n, e) == pytest.approx(tuple(v.position_m), abs=0.01)   # each at its mission position


def test_an_instance_that_dies_at_start_is_one_error_and_the_rest_are_stopped(tmp_path, paper_mission):
    root = _fake_build(tmp_path, 'if [ "$5" = "1" ]; then echo "boom"; exit 3; fi\nexec sleep 300\n')
    swarm = Px4Swarm(paper_mission, find_px4(str(root)), work_dir=tmp_path / "w", ready_timeout_s=10)
    with pytest.raises(GcsError, match=r"instance 1 \(UAV2\) died at start \(code 3\): boom"), swarm:
        pass
    assert not swarm.procs


def test_cli_writes_the_mission_and_stops_everything_on_sigint(tmp_path):
    root = _fake_build(tmp_path, READY)
    out = tmp_path / "m_px4.json"
    proc = subprocess.Popen([sys.executable, "-m", "gcs", "sitl", str(PAPER), "--px4", str(root), "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 30
    while not out.exists() and time.monotonic() < end:
        time.sleep(0.1)
    doc = json.loads(out.read_text())
    assert doc["vehicles"][1]["connection"] == "udpin:127.0.0.1:14541" and doc["vehicles"][1]["sysid"] == 2
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 0 and "SIGINT: stopping 3 PX4 instances" in stdout, stderr
    gone = subprocess.run(["pgrep", "-f", str(root / "bin" / "px4")], capture_output=True, text=True)
    assert gone.stdout.strip() == ""


def test_cli_without_px4_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "gcs", "sitl", str(PAPER), "--px4", str(tmp_path / "none")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("gcs: error: PX4 SITL:"), proc.stderr
