"""The safety monitor (gcs.safety) on constructed states, the pre-arm plan check, and both
in flight: a vehicle that flies away (stub fault) under each policy."""

import json
import re
from dataclasses import replace

import numpy as np
import pytest

from gcs import mission, safety
from gcs.planning.formation import plan_tables
from px4wire import px4
from tests.conftest import cut_short, low
from tests.test_fly import _fly_doc as _fly
from tests.test_fly import _tlog

pytestmark = pytest.mark.timeout(200)


def _lim(paper_mission, **kw):
    return replace(safety.Limits.of(paper_mission), **kw)


def _state(pos_ne, vel_ne=None, cmd_ne=None, alt=10.0):
    pos = np.column_stack([np.asarray(pos_ne, float), np.full(len(pos_ne), -alt)])
    vel = np.zeros_like(pos) if vel_ne is None else np.column_stack([np.asarray(vel_ne, float), np.zeros(len(pos_ne))])
    cmd = vel if cmd_ne is None else np.column_stack([np.asarray(cmd_ne, float), np.zeros(len(pos_ne))])
    return pos, vel, cmd


def _kinds(found):
    return sorted((v.kind, v.vehicles, v.predicted, v.what) for v in found)


def test_a_clear_state_has_no_violation(paper_mission):
    pos, vel, cmd = _state([[20, 100], [40, 100]], [[3, 0], [3, 0]])
    assert safety.check(0.0, pos, vel, cmd, np.array([1.0, 1.0]), _lim(paper_mission)) == []


def test_each_limit_actual_and_predicted(paper_mission):
    lim = _lim(paper_mission, moving_start_m=np.zeros((0, 2)), moving_vel_m_s=np.zeros((0, 2)),
               moving_safe_m=np.zeros(0), moving_ids=())
    # two vehicles 4 m apart (actual); two 8 m apart closing at 6 m/s (predicted within 1 s)
    pos, vel, cmd = _state([[20, 100], [24, 100], [150, 20], [158, 20]], [[0, 0], [0, 0], [3, 0], [-3, 0]])
    found = _kinds(safety.check(0.0, pos, vel, cmd, None, lim))
    assert ("separation", (0, 1), False, "") in found and ("separation", (2, 3), True, "") in found
    assert ("separation", (2, 3), False, "") not in found
    # inside O1's safe radius; heading into O2's at 8 m/s
    pos, vel, cmd = _state([[55, 57], [92, 100]], [[0, 0], [0, -8]])
    found = _kinds(safety.check(0.0, pos, vel, cmd, None, lim))
    assert ("obstacle", (0,), False, "O1") in found and ("obstacle", (1,), True, "O2") in found
    # beyond the west fence; about to cross the north one; too high; below the floor
    pos, vel, cmd = _state([[100, -12], [207, 100]], [[0, 0], [4, 0]])
    found = _kinds(safety.check(0.0, pos, vel, cmd, None, lim))
    assert ("geofence", (0,), False, "west") in found and ("geofence", (1,), True, "north") in found
    pos, vel, cmd = _state([[100, 100]], alt=70.0)
    assert ("altitude", (0,), False, "") in _kinds(safety.check(0.0, pos, vel, cmd, None, lim))
    pos, vel, cmd = _state([[100, 100]], alt=1.0)
    assert safety.check(0.0, pos, vel, cmd, None, lim, at_altitude=np.array([False])) == []   # still climbing
    assert ("altitude", (0,), False, "") in _kinds(safety.check(0.0, pos, vel, cmd, None, lim))
    # too fast, commanded too fast, accelerating too hard
    pos, vel, cmd = _state([[100, 100], [100, 140]], [[11.5, 0], [0, 0]], [[11.5, 0], [0, 12]])
    found = _kinds(safety.check(0.0, pos, vel, cmd, np.array([0.0, 6.0]), lim))
    assert ("speed", (0,), False, "") in found and ("speed", (1,), True, "commanded") in found
    assert ("accel", (1,), False, "") in found
    # an inactive vehicle (lost, or landed by policy) is not judged
    pos, vel, cmd = _state([[100, -12], [100, 100]])
    assert safety.check(0.0, pos, vel, cmd, None, lim, active=np.array([False, True])) == []


def test_the_moving_obstacle_is_judged_where_it_will_be(paper_mission):
    lim = _lim(paper_mission)
    mo = paper_mission.moving_obstacles[0]
    t = 10.0
    centre = np.asarray(mo.start_m) + t * mo.velocity_ne_m_s
    pos, vel, cmd = _state([centre + [0, 24.0]])
    found = safety.check(t, pos, vel, cmd, None, lim)
    assert any(v.kind == "obstacle" and v.what == "M1" and not v.predicted for v in found)
    text = found[0].text(["UAV1"])
    assert text.startswith("safety: actual obstacle violation: UAV1") and "M1" in text


def test_prediction_is_the_first_order_response():
    pos, vel, cmd = np.zeros((1, 3)), np.array([[2.0, 0, 0]]), np.array([[6.0, 0, 0]])
    p, v = pos.copy(), vel.copy()
    for _ in range(1000):
        v += (cmd - v) / 0.8 * 1e-3
        p += v * 1e-3
    assert np.allclose(safety.predict(pos, vel, cmd, 1.0, 0.8), p, atol=1e-2)


def test_pre_arm_passes_the_paper_plan_and_refuses_infeasible_ones(paper_doc):
    m = mission.parse(paper_doc)
    offsets = np.array([v.offset_m[:2] for v in m.vehicles])
    tables = plan_tables(m, offsets)
    report = safety.check_plan(m, tables)
    assert report.errors == []
    paper_doc["safety"]["altitude_band_m"] = [2, 13]
    paper_doc["safety"]["min_separation_m"] = 25
    bad = mission.parse(paper_doc)
    errors = " | ".join(safety.check_plan(bad, tables).errors)
    assert "UAV3's altitude 14 m is outside the safety band 2-13 m" in errors
    assert "formation slots of UAV1 and UAV2 are 20.0 m apart" in errors
    # a follower's path 20 m beyond the fence: the right slot moved to 45 m
    far = offsets.copy()
    far[2, 1] = 45.0
    errors = " | ".join(safety.check_plan(m, plan_tables(m, far)).errors)
    assert "UAV3's path leaves the geofence" in errors


def test_pre_arm_refusal_in_gcs_fly_arms_nothing(tmp_path, paper_doc):
    paper_doc["safety"]["altitude_band_m"] = [2, 13]
    proc, out = _fly(tmp_path, paper_doc)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith("gcs: error: pre-arm: mission refused, nothing armed:") and "UAV3's altitude" in line
    arms = [m for m in _tlog(out / "flight.tlog") if m.get_type() == "COMMAND_LONG" and m.command == 400]
    assert arms == []


# land_all: the same path to the supervisor's Abort; what _abort then sends (land, not hold)
# is tests/test_flight_policies.py's, without a flight
@pytest.mark.parametrize("policy, doing", [("hold_all", "holding")])
def test_a_vehicle_flying_away_stops_the_flight_under_hold_all_or_land_all(tmp_path, paper_doc, policy, doing):
    """UAV1 flies west at 8 m/s from 22 s whatever it is sent: the monitor predicts it
    crossing the fence, and the policy holds everybody, confirmed from HEARTBEAT."""
    low(paper_doc)
    paper_doc["sim"]["duration_s"] = 26
    paper_doc["safety"]["policy"] = policy
    # the PX4-like vehicle turns round at its tilt limit (8.6 m/s2): the acceleration check
    # may catch it first, which is right but not what this test is about; that one is
    # allowed 2 a_max here so that the geofence prediction is what stops the flight
    paper_doc["safety"]["tolerance"] = 1.0
    # flying west it may also head for M1 (where depends on when the formation began in the
    # stub's time): a predicted M1 violation stopped the flight first once, also right, also
    # not this test's subject
    paper_doc["moving_obstacles"] = []
    # the stub's clock starts before the ground station has planned and climbed (14-17 s on a
    # loaded machine): the fault starts at 22 s, well into the formation
    proc, out = _fly(tmp_path, paper_doc, "--stub-arg=--flyaway=0@22:0,-8")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert "safety: predicted geofence violation: UAV1" in line and f"policy {policy}: all {doing}" in line
    events = (out / "events.log").read_text()
    for name in ("UAV1", "UAV2", "UAV3"):
        assert f"abort: {name} {doing}" in events, events
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] is False and summary["safety_violations"]
    # it was caught before it got there: no recorded position beyond the fence
    ts = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True, dtype=None, encoding=None)
    assert ts["UAV1_e_m"].min() > -paper_doc["safety"].get("geofence_margin_m", 5.0)


def test_a_vehicle_switched_out_of_offboard_ends_the_flight_and_keeps_its_mode(tmp_path, paper_doc):
    """UAV3 is switched to AUTO.LOITER at 22 s by someone else (a pilot's RC switch,
    another ground station; the stub's --mode-switch): it no longer flies its setpoints,
    so the flight ends under flight.on_abort (hold) for the rest with one line naming it,
    and UAV3 is left in the mode it was put in."""
    low(paper_doc)
    paper_doc["sim"]["duration_s"] = 26
    proc, out = _fly(tmp_path, paper_doc, "--stub-arg=--mode-switch=2@22:hold")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert "UAV3 (now AUTO.LOITER) left OFFBOARD mid-formation" in line and "flight.on_abort (hold)" in line, line
    events = (out / "events.log").read_text()
    assert "abort: UAV3 left in AUTO.LOITER, as it was put" in events, events
    for name in ("UAV1", "UAV2"):
        assert f"abort: {name} holding" in events, events
    assert "abort: UAV3 holding" not in events
    # nothing but the start's OFFBOARD was asked of UAV3: no hold (DO_SET_MODE to AUTO), no NAV_LAND
    asked = [(m.command, int(m.param2)) for m in _tlog(out / "flight.tlog")
             if m.get_type() == "COMMAND_LONG" and m.target_system == 3 and m.command in (176, 21)]
    assert asked == [(176, px4.OFFBOARD)], asked


def test_land_offender_lands_the_one_that_flies_away_and_the_rest_finish(tmp_path, paper_doc):
    low(paper_doc)
    paper_doc["sim"]["duration_s"] = 26
    paper_doc["safety"]["policy"] = "land_offender"
    proc, out = _fly(tmp_path, paper_doc, "--stub-arg=--flyaway=2@22:0,10")   # well into the formation
    assert cut_short(proc), proc.stderr + proc.stdout
    events = (out / "events.log").read_text()
    # flying east at 10 m/s it is predicted to cross the fence or, depending on where it was
    # when the fault began (the stub's clock against the formation's), O5's safe radius first
    assert re.search(r"safety: predicted (geofence|obstacle) violation: UAV3 .*UAV3 landing, the rest fly on", events)
    assert "finished: landed and disarmed" in events
    summary = json.loads((out / "summary.json").read_text())
    assert summary["landed_by_safety"] == ["UAV3"]
    ext = {}
    for m in _tlog(out / "flight.tlog"):
        if m.get_type() == "HEARTBEAT" and m.get_srcSystem() in (1, 2, 3):
            ext[m.get_srcSystem()] = m
    assert all(not (hb.base_mode & 128) for hb in ext.values())        # all disarmed at the end


def test_acceleration_is_measured_on_the_vehicles_own_sample_times(paper_mission):
    """2 m/s^2 along north, samples arriving late or not at all (the same sample seen on
    several ticks): the estimate stays 2, where ticks' times would read up to 3."""
    from gcs.safety.watch import SafetyWatch

    w = SafetyWatch(paper_mission)
    rng = np.random.default_rng(3)
    t_sample, got = 0.0, []
    for tick in range(200):
        if rng.random() > 0.3:                             # a fresh sample this tick, else the old one again
            t_sample = tick * 0.02 - rng.uniform(0, 0.01)
        vel = np.tile([2.0 * t_sample, 0.0, 0.0], (3, 1))
        got.append(w.accel(np.full(3, t_sample), vel))
    got = np.array(got[50:])
    assert np.allclose(got, 2.0, atol=0.05), (got.min(), got.max())


def test_the_watch_judges_a_pop_up_obstacle_from_when_it_is_known(paper_mission):
    """A vehicle parked inside P1's safe radius: no obstacle violation while P1 is unknown
    (climb, then formation time before known_at_s), one naming P1 once it is known."""
    from gcs.safety.watch import SafetyWatch

    p1 = paper_mission.popup_obstacles[0]
    w = SafetyWatch(paper_mission)
    pos = np.array([[30.0, 30.0, -10.0], [60.0, 30.0, -10.0], [*p1.center_m, -10.0]])
    zero = np.zeros((3, 3))

    def p1_violations(t_s, t_obstacles_s):
        return [v for v in w.step(t_s, t_obstacles_s, pos, zero, zero, np.ones(3, bool))
                if v.kind == "obstacle" and v.what == p1.id]

    assert p1_violations(1.0, None) == []
    assert p1_violations(10.0, p1.known_at_s - 1.0) == []
    hits = p1_violations(30.0, p1.known_at_s + 1.0)
    assert hits and all(v.vehicles == (2,) for v in hits)


def test_a_vehicle_told_to_land_is_not_judged_below_the_altitude_band(paper_mission):
    """The band's floor holds for a vehicle once it is above it, until the flight tells it
    to land (SafetyWatch.landing): then its descent through the floor is no violation,
    while the others' still are. At 60 % loss and 250 ms one vehicle was in LAND while
    another's land command was still being retried, and the flight aborted on its descent."""
    from gcs.safety.watch import SafetyWatch

    w = SafetyWatch(paper_mission)
    zero = np.zeros((3, 3))
    up = np.array([[30.0, 30.0, -10.0], [60.0, 30.0, -12.0], [90.0, 30.0, -14.0]])
    assert [v for v in w.step(1.0, None, up, zero, zero, np.ones(3, bool)) if v.kind == "altitude"] == []
    low = up.copy()
    low[:, 2] = -1.0                                            # all three under the 2 m floor
    w.landing[[0, 2]] = True
    hits = [v for v in w.step(2.0, None, low, zero, zero, np.ones(3, bool)) if v.kind == "altitude"]
    assert {v.vehicles for v in hits} == {(1,)}
