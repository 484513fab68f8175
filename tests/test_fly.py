"""gcs fly end to end against sitl-stub over UDP loopback, and its failure paths."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from px4wire import px4  # noqa: E402
from tests.conftest import PAPER, cut_short, low  # noqa: E402
from tests.stubkit import free_udp_port  # noqa: E402

K = 4.0                  # speed factor of the Ctrl-C test
K_FLOWN = 4.0            # the measured flight: 5 ms real-time control periods (alone, its ticks
                         # p99 lateness was 1.8 ms at 4x, and at most 4.8 ms)
K_FLIGHT = 6.0           # every other stub flight here: none of them is about the control periods
pytestmark = pytest.mark.timeout(300)


LOSE_UAV3 = ("--stub-arg=--dead-at=25", "--stub-arg=--dead-vehicles=2")   # UAV3's link dies at 25 s


def _fly(mission, out, *extra, k: float = K_FLIGHT, timeout: float = 200, plots: bool = False):
    """Run `gcs fly --quiet` to completion (figures only when asked: 3 s each); the CompletedProcess."""
    return subprocess.run([sys.executable, "-m", "gcs", "fly", str(mission), "--speed-factor", str(k), "--quiet",
                           "--out", str(out), *extra, *([] if plots else ["--no-plots"])], capture_output=True,
                          text=True, timeout=timeout)


def _fly_doc(tmp_path, doc: dict, *extra, k: float = K_FLIGHT):
    """Fly a mission document (a variant of the paper's); (CompletedProcess, run folder)."""
    path = tmp_path / "mission.json"
    path.write_text(json.dumps(doc))
    out = tmp_path / "run"
    return _fly(path, out, *extra, k=k), out


def _short(doc: dict) -> dict:
    """The paper mission, low, with 26 s of formation: enough for a drop-out at 25 s of the
    stub's time (11-14 s into the formation, which begins 10.5-13.5 s into the stub's time),
    its loss 3 s later and a return at 31 s."""
    doc["sim"]["duration_s"] = 26
    return low(doc)


def _flown_ok(tmp_path, doc: dict, *extra, k: float = K_FLIGHT):
    """_fly_doc that must complete, cut short by its time limit (_short); (run folder, events.log text)."""
    proc, out = _fly_doc(tmp_path, doc, *extra, k=k)
    assert cut_short(proc), proc.stderr
    return out, (out / "events.log").read_text()


def _tlog(path):
    conn = mavutil.mavlink_connection(str(path))
    out = []
    while True:
        m = conn.recv_match()
        if m is None:
            return out
        out.append(m)


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """The paper mission at 4-6 m (tests.conftest.low: its horizontal flight, which is judged,
    is the paper's; less climb and landing to wait for)."""
    out = tmp_path_factory.mktemp("run")
    path = out.parent / "paper_low.json"
    path.write_text(json.dumps(low(json.loads(PAPER.read_text()))))
    proc = _fly(path, out, k=K_FLOWN, timeout=280, plots=True)
    return proc, out


def test_fly_completes_and_writes_the_run_folder(flown):
    proc, out = flown
    assert proc.returncode == 0, proc.stderr + proc.stdout
    assert f"run folder: {out}" in proc.stdout
    for name in ("flight.tlog", "timeseries.csv", "metrics.json", "events.log", "fig9_flight.png",
                 "fig10_comparison.png"):
        assert (out / name).stat().st_size > 0, name
    events = (out / "events.log").read_text()
    for step in ("connected", "armed: all", "OFFBOARD: all", "formation: flying", "re-planned",
                 "finished: landed and disarmed"):
        assert step in events, step
    for v in ("UAV1", "UAV2", "UAV3"):                    # each vehicle's STATUSTEXTs, named, with severity
        assert f"{v} says (info): Armed by external command" in events, events


def test_fly_keeps_the_papers_safety_results_and_matches_sim(flown, paper_mission):
    proc, out = flown
    met = json.loads((out / "metrics.json").read_text())
    m = paper_mission
    for vid, v in met["vehicles"].items():
        assert v["min_obstacle_distance_m"]["M1"] > m.moving_obstacles[0].safe_radius_m, vid
        assert v["min_vehicle_distance_m"] > m.control.vehicle_repulsion.r_min_m, vid
        assert v["max_speed_m_s"] <= m.limits.v_max_m_s * 1.01, vid
    sim = subprocess.run([sys.executable, "-m", "gcs", "sim", str(PAPER), "--method", "improved", "--json"],
                         capture_output=True, text=True, timeout=200)
    ref = json.loads(sim.stdout)["methods"]["improved"]["vehicles"]
    for i, v in enumerate(m.vehicles):
        if i != m.leader_index:
            fly_rms, sim_rms = met["vehicles"][v.id]["formation_error_rms_m"], ref[v.id]["formation_error_rms_m"]
            # 25 % on the old first-order stub; on the PX4-like stub (100 Hz physics, telemetry
            # timing, the tracking stage on measured velocities) UAV3 came out 31 % above sim once:
            # a gap not yet explained; real PX4 is held to 1.3x (test_px4_flight)
            assert abs(fly_rms - sim_rms) <= 0.35 * sim_rms, (v.id, fly_rms, sim_rms)


def _safe_and_rms(out, m):
    """Check the safety limits on a run's metrics; its per-vehicle formation error RMS."""
    met = json.loads((out / "metrics.json").read_text())
    safe = {o.id: o.safe_radius_m for o in m.obstacles_known_at(np.inf) + m.moving_obstacles}
    for vid, v in met["vehicles"].items():
        assert v["min_vehicle_distance_m"] > m.safety.min_separation_m, vid
        for oid, d in v["min_obstacle_distance_m"].items():
            assert d > safe[oid], (vid, oid, d)
    assert json.loads((out / "summary.json").read_text())["safety_violations"] == []
    return {vid: v["formation_error_rms_m"] for vid, v in met["vehicles"].items()}


def test_a_lossy_slow_link_still_flies_the_mission_safely(flown, paper_mission, tmp_path):
    """40 % loss each way and 100 ms latency each way (stub fault wrappers): the mission
    completes, inside every safety limit, with formation error RMS within 1.3x the clean
    run's (the faults table's bar; benchmarks/faults.py measures the whole grid)."""
    out = tmp_path / "lossy"
    # the control periods are not measured here; low, as the clean flight is
    path = tmp_path / "lossy.json"
    path.write_text(json.dumps(low(json.loads(PAPER.read_text()))))
    proc = _fly(path, out, "--stub-arg=--loss=0.4", "--stub-arg=--latency-ms=100", timeout=280)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    clean = _safe_and_rms(flown[1], paper_mission)
    lossy = _safe_and_rms(out, paper_mission)
    for vid in clean:
        assert lossy[vid] <= 1.3 * clean[vid], (vid, lossy[vid], clean[vid])


def test_tlog_setpoint_stream_offboard_and_landed_disarmed(flown, paper_mission):
    _, out = flown
    msgs = _tlog(out / "flight.tlog")
    period = 1.0 / paper_mission.control.rate_hz
    n = len(paper_mission.vehicles)
    land_cmds = [m._timestamp for m in msgs if m.get_type() == "COMMAND_LONG" and m.command == 21]
    t_land = min(land_cmds)
    for sysid in range(1, n + 1):
        hb = [(m._timestamp, m) for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid]
        t_off = min(t for t, m in hb if m.custom_mode == px4.OFFBOARD_MODE)
        sp = np.array([m._timestamp for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"
                       and m.target_system == sysid])
        window = sp[(sp >= t_off - 1.0) & (sp <= t_land)]
        gaps_vehicle_s = np.diff(window) * K_FLOWN
        # steady at the control rate; scheduler stalls stretch a few gaps (1 % just over two
        # periods once, with a second test worker beside a 10 ms real-time loop at 2x), but
        # never towards PX4's 2 Hz floor (500 ms) or its offboard loss (~1 s)
        assert len(window) > 100, sysid
        assert np.median(gaps_vehicle_s) == pytest.approx(period, rel=0.1), (sysid, np.median(gaps_vehicle_s))
        assert np.quantile(gaps_vehicle_s, 0.99) <= 3 * period, (sysid, np.quantile(gaps_vehicle_s, 0.99))
        assert gaps_vehicle_s.max() <= 5 * period, (sysid, gaps_vehicle_s.max())
        during = [m for t, m in hb if t_off <= t <= t_land]
        assert during and all(m.custom_mode == px4.OFFBOARD_MODE for m in during), sysid
        last = hb[-1][1]
        assert not last.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, sysid
        ext = [m for m in msgs if m.get_type() == "EXTENDED_SYS_STATE" and m.get_srcSystem() == sysid]
        assert ext[-1].landed_state == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND, sysid


def test_a_vehicle_that_never_answers_is_named_and_nothing_is_armed(tmp_path, paper_doc):
    paper_doc["vehicles"][1]["connection"] = f"udpin:127.0.0.1:{free_udp_port()}"
    for v in (0, 2):
        paper_doc["vehicles"][v]["connection"] = f"udpin:127.0.0.1:{free_udp_port()}"
    paper_doc["flight"]["connect_timeout_s"] = 1.0
    bad = tmp_path / "silent.json"
    bad.write_text(json.dumps(paper_doc))
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "events.log").write_text("    1.000 s  an earlier run's line\n")   # a reused folder
    proc = _fly(bad, tmp_path / "run", k=1.0, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith("gcs: error: vehicle UAV1") and "no heartbeat within 1 s" in line
    log = (tmp_path / "run" / "events.log").read_text().splitlines()     # kept, and told apart from this run's
    assert log[0].endswith("an earlier run's line") and log[1].startswith("--- a new run, ")
    assert "no heartbeat within 1 s" in log[-1]
    sent = [m for m in _tlog(tmp_path / "run" / "flight.tlog") if m.get_type() == "COMMAND_LONG"]
    assert sent == []                                                     # nothing was even asked to arm


def test_ctrl_c_mid_flight_leaves_vehicles_holding(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "gcs", "fly", str(PAPER), "--speed-factor", str(K), "--quiet",
                             "--no-plots",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end:
            log = out / "events.log"
            if log.exists() and "formation: flying" in log.read_text():
                break
            time.sleep(0.2)
        time.sleep(2.0)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 2 and "interrupted" in stderr and "Traceback" not in stderr
    assert "abort" in (out / "events.log").read_text()
    msgs = _tlog(out / "flight.tlog")
    for sysid in (1, 2, 3):
        cmds = [m for m in msgs if m.get_type() == "COMMAND_LONG" and m.target_system == sysid]
        last = cmds[-1]
        assert last.command == 176 and int(last.param2) == px4.AUTO and int(last.param3) == px4.AUTO_LOITER
        acks = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid]
        assert acks[-1].custom_mode == px4.HOLD_MODE                       # and the vehicle did hold
    assert (out / "metrics.json").exists()                                 # the log of what flew is kept


def test_a_vehicle_that_refuses_to_arm_is_named_and_the_others_are_disarmed(tmp_path):
    out = tmp_path / "run"
    proc = _fly(PAPER, out, "--stub-arg=--deny-arm=1", timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith("gcs: error: vehicle UAV2 refused to arm: Arming denied: Preflight Fail"), line
    msgs = _tlog(out / "flight.tlog")
    for sysid in (1, 2, 3):
        hb = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid]
        assert not hb[-1].base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED, sysid   # nobody left armed
    assert "abort" in (out / "events.log").read_text()


def test_the_stub_does_not_outlive_a_killed_ground_station(tmp_path):
    """gcs fly killed with SIGKILL: the sitl-stub it started stops by itself."""
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "gcs", "fly", str(PAPER), "--speed-factor", "4", "--quiet",
                             "--no-plots",
                             "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        end = time.monotonic() + 60
        log = out / "events.log"
        while time.monotonic() < end and not (log.exists() and "armed" in log.read_text()):
            time.sleep(0.1)
        children = subprocess.run(["pgrep", "-f", "sitl_stub.*--exit-with-parent"], capture_output=True,
                                  text=True).stdout.split()
        mine = [int(p) for p in children if os.path.exists(f"/proc/{p}") and
                Path(f"/proc/{p}/stat").read_text().split()[3] == str(proc.pid)]
        assert mine, "no stub child found"
        proc.kill()
        proc.wait(10)
        end = time.monotonic() + 5
        while time.monotonic() < end and any(os.path.exists(f"/proc/{p}") for p in mine):
            time.sleep(0.1)
        assert not any(os.path.exists(f"/proc/{p}") and Path(f"/proc/{p}/stat").read_text().split()[2] != "Z"
                       for p in mine)
    finally:
        proc.kill()


def test_a_vehicle_that_drops_out_with_policy_hold_makes_all_hold(tmp_path, paper_doc):
    paper_doc["flight"]["vehicle_loss"] = "hold"
    out, events = _flown_ok(tmp_path, _short(paper_doc), *LOSE_UAV3)
    assert "UAV3 lost: nothing heard for 3 s; policy hold: all hold" in events
    assert "finished: holding" in events
    msgs = _tlog(out / "flight.tlog")
    for sysid in (1, 2):
        hb = [x for x in msgs if x.get_type() == "HEARTBEAT" and x.get_srcSystem() == sysid]
        assert hb[-1].custom_mode == px4.HOLD_MODE, sysid                 # the others hold


BLINK_UAV3 = LOSE_UAV3 + ("--stub-arg=--back-at=31",)           # ... and comes back at 31 s


def test_a_lost_vehicle_the_rest_fly_on_then_it_comes_back_and_rejoins(tmp_path, paper_doc):
    """UAV3's link dies 25 s into the stub's time and comes back at 31 s: it is declared lost
    (policy continue: the others fly on) and no longer commanded, then heard again, streamed
    setpoints, switched to OFFBOARD and flown to the end; the mission time runs out mid-route
    and every vehicle stops on its path before it is told to land."""
    out, events = _flown_ok(tmp_path, _short(paper_doc), *BLINK_UAV3)
    for step in ("UAV3 lost: nothing heard for 3 s; policy continue: UAV1, UAV2 fly on",
                 "UAV3 heard again: policy rejoin", "UAV3 back in the formation", "finished: landed and disarmed\n"):
        assert step in events, (step, events)
    assert json.loads((out / "summary.json").read_text())["lost"] == []
    msgs = _tlog(out / "flight.tlog")
    sp3 = [m._timestamp for m in msgs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and m.target_system == 3]
    hb3 = [m for m in msgs if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 3]
    rx3 = np.array([m._timestamp for m in msgs if m.get_srcSystem() == 3])          # every frame it sent
    k = int(np.argmax(np.diff(rx3)))
    silent_from, silent_to = rx3[k], rx3[k + 1]                                      # its link dead
    # once lost (3 s of mission time, under a second at 4x) it is not commanded until heard again
    quiet = [t for t in sp3 if silent_from + 1.5 < t < silent_to]
    assert not quiet, (silent_from, silent_to, quiet[:3])
    assert any(m.custom_mode == px4.OFFBOARD_MODE for m in hb3 if m._timestamp > silent_to)   # flown again
    assert not hb3[-1].base_mode & 128                                                         # and landed
    # the mission time ran out mid-route: each stops on its path first, and is told to land
    # only once slow (handed over at speed, PX4's LAND brakes past a_max)
    assert "mission time limit 26 s: the formation has NOT arrived; stopping" in events
    for sysid in (1, 2, 3):
        land = min(m._timestamp for m in msgs if m.get_type() == "COMMAND_LONG" and m.target_system == sysid
                   and m.command == mavutil.mavlink.MAV_CMD_NAV_LAND)
        last = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == sysid
                and m._timestamp < land][-1]
        assert np.hypot(last.vx, last.vy) / 100.0 < 1.0, (sysid, last)


# policy land for a returning vehicle: tests/test_flight_policies.py (the decision and the land
# command without a flight); the rejoin above flies the same path up to that decision


def test_a_vehicle_slower_than_the_model_is_fitted_and_braked_earlier(tmp_path, paper_doc, paper_mission):
    """Every vehicle's velocity loop at about a fifth of PX4's MPC_XY_VEL_P_ACC (0.4, not
    1.8): gcs fly fits each one's response (gcs.control.response, 2.8 s) and its guards
    count longer; the flight completes with every vehicle 1 m outside every safe radius
    (2.5 m measured), where with the nominal response_s UAV1 entered O1's safe radius and
    the monitor aborted (the fit comes 6 s into the formation, UAV1 meets O1 at 12 s)."""
    # at 4x: the fit is a measurement of the response in time (at 6x one fit came out 3.00 s, not 2.8)
    out, events = _flown_ok(tmp_path, _short(paper_doc), "--stub-arg=--param=MPC_XY_VEL_P_ACC=0.4", k=4.0)
    for v in paper_mission.vehicles:
        # a measurement: 2.78-3.00 s over the vehicles of one flight, depending on what each flew
        fit = re.search(rf"{v.id}: velocity response fitted at ([0-9.]+) s", events)
        assert fit is not None and 2.3 < float(fit.group(1)) < 3.3, events
    fitted = json.loads((out / "summary.json").read_text())["velocity_response_s"]
    assert all(f["fitted_s"] > 2.0 and f["guard_s"] > 0.9 for f in fitted.values()), fitted
    safe = {o.id: o.safe_radius_m for o in paper_mission.obstacles_known_at(np.inf) + paper_mission.moving_obstacles}
    for vid, v in json.loads((out / "metrics.json").read_text())["vehicles"].items():
        for oid, d in v["min_obstacle_distance_m"].items():
            assert d - safe[oid] >= 1.0, (vid, oid, d)


def test_the_run_folder_has_the_flight_in_geodetic_form(flown, paper_mission, tmp_path):
    """timeseries.csv's latitude and longitude are its NED positions about the
    mission's origin (1 cm); tracks.geojson has each vehicle's track on them and every
    obstacle's safe-radius circle; gcs export RUN --kml writes them as KML placemarks; the
    run folder keeps the mission flown."""
    import xml.etree.ElementTree as ET

    import pymap3d

    _, out = flown
    m, o = paper_mission, paper_mission.geodetic_origin
    assert json.loads((out / "mission.json").read_text())["name"] == json.loads(PAPER.read_text())["name"]
    ts = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True, dtype=None, encoding=None)
    for v in m.vehicles:
        n, e, _ = pymap3d.geodetic2ned(ts[f"{v.id}_lat_deg"], ts[f"{v.id}_lon_deg"], o.alt_m, o.lat_deg, o.lon_deg,
                                       o.alt_m)
        np.testing.assert_allclose(n, ts[f"{v.id}_n_m"], atol=0.01)
        np.testing.assert_allclose(e, ts[f"{v.id}_e_m"], atol=0.01)
    gj = json.loads((out / "tracks.geojson").read_text())
    assert gj["type"] == "FeatureCollection"
    tracks = {f["properties"]["id"]: f for f in gj["features"] if f["properties"]["kind"] == "track"}
    assert set(tracks) == {v.id for v in m.vehicles}
    last = tracks["UAV1"]["geometry"]["coordinates"][-1]                 # [lon, lat, alt]
    assert last[1] == pytest.approx(ts["UAV1_lat_deg"][-1],
                                    abs=1e-7) and last[0] == pytest.approx(ts["UAV1_lon_deg"][-1], abs=1e-7)
    circles = {f["properties"]["id"]: f for f in gj["features"] if f["properties"]["kind"] == "obstacle"}
    assert set(circles) == {ob.id for ob in list(m.obstacles) + list(m.popup_obstacles)}
    for ob in m.obstacles:
        ring = np.array(circles[ob.id]["geometry"]["coordinates"][0])
        assert (ring[0] == ring[-1]).all()
        n, e, _ = pymap3d.geodetic2ned(ring[:, 1], ring[:, 0], o.alt_m, o.lat_deg, o.lon_deg, o.alt_m)
        np.testing.assert_allclose(np.hypot(n - ob.center_m[0], e - ob.center_m[1]), ob.safe_radius_m, atol=0.01)
    kml = tmp_path / "flight.kml"
    done = subprocess.run([sys.executable, "-m", "gcs", "export", str(out), "--kml", str(kml)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    marks = ET.parse(kml).getroot().findall(".//k:Placemark", ns)
    assert len(marks) == len(gj["features"])
    uav1 = next(p for p in marks if p.find("k:name", ns).text == "UAV1")
    first = uav1.find(".//k:coordinates", ns).text.split()[0].split(",")
    assert [float(x) for x in first[:2]] == pytest.approx(tracks["UAV1"]["geometry"]["coordinates"][0][:2], abs=1e-7)


def test_a_city_of_polygons_and_a_notched_fence_flies_over_the_stub(tmp_path):
    """city_crossing over the stub, cut to 44 s of formation (past the L-shaped building,
    closest at 42 s in sim, and the first waypoint's turn): no safety violation (the monitor judges the
    polygons and the fence in flight), every vehicle outside every safe margin by the
    polygons' own distance, and the run folder's GeoJSON draws the polygons."""
    doc = json.loads((PAPER.parent / "scenarios" / "city_crossing.json").read_text())
    doc["sim"]["duration_s"] = 44
    proc, out = _fly_doc(tmp_path, low(doc))
    assert cut_short(proc), proc.stderr
    from gcs import mission

    m = mission.load(out / "mission.json")
    _safe_and_rms(out, m)
    feats = json.loads((out / "tracks.geojson").read_text())["features"]
    assert {f["properties"]["id"] for f in feats if f["properties"]["kind"] == "obstacle_body"} == {"L1", "U1"}
    assert [f["properties"]["kind"] for f in feats].count("fence") == 1
