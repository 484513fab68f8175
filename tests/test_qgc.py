"""QGroundControl plans in and out (docs/zones.md §5): a round trip through a .plan keeps
every zone, and a plan in QGC's own layout imports into a valid mission or is refused
with one line naming the item."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pymap3d
import pytest

from gcs import mission
from gcs.errors import MissionError
from gcs.io import qgc
from tests.conftest import ROOT

WRITTEN = ROOT / "tests" / "data" / "qgc_written.plan"


def _gcs(*args):
    return subprocess.run([sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=120)


def _ll(m, p):
    """NED (north, east) of mission m -> (lat, lon)."""
    lat, lon, _ = pymap3d.ned2geodetic(p[0], p[1], 0.0, m.geodetic_origin.lat_deg, m.geodetic_origin.lon_deg,
                                       m.geodetic_origin.alt_m)
    return np.array([float(lat), float(lon)])


def _metres(a, b):
    """Distance in metres between two (lat, lon) points."""
    n, e, _ = pymap3d.geodetic2ned(a[0], a[1], 0.0, b[0], b[1], 0.0)
    return float(np.hypot(n, e))


@pytest.mark.parametrize("source", ["paper", "city_block"])
def test_a_mission_round_trips_through_a_qgc_plan(tmp_path, source):
    """mission -> gcs export --qgc -> gcs import: every zone where it was on the Earth, to
    a centimetre: circles (centre, safe radius), polygons (every vertex), the fence (the
    mission's polygons, or the area's rectangle); the route's ends; the plan is QGC's
    format (Plan v1, a takeoff, then waypoints at the leader's altitude)."""
    path = mission.resolve(source)
    m = mission.load(path)
    plan_f, back_f = tmp_path / "m.plan", tmp_path / "back.json"
    out = _gcs("export", str(path), "--qgc", str(plan_f))
    assert out.returncode == 0, out.stderr
    plan = json.loads(plan_f.read_text())
    assert plan["fileType"] == "Plan" and plan["version"] == 1 and plan["mission"]["version"] == 2
    items = plan["mission"]["items"]
    assert items[0]["command"] == qgc.MAV_CMD_NAV_TAKEOFF
    assert {i["command"] for i in items[1:]} == {qgc.MAV_CMD_NAV_WAYPOINT}
    assert {i["Altitude"] for i in items} == {m.vehicles[m.leader_index].altitude_m}
    out = _gcs("import", str(plan_f), "--out", str(back_f), "--template", str(path))
    assert out.returncode == 0, out.stderr
    back = mission.load(back_f)
    fence_before = [list(f) for f in m.fence_m] or [[(0, 0), (m.area.size_m[0], 0), m.area.size_m,
                                                     (0, m.area.size_m[1])]]
    assert len(back.fence_m) == len(fence_before)
    for f0, f1 in zip(fence_before, back.fence_m, strict=True):
        for a, b in zip(f0, f1, strict=True):
            assert _metres(_ll(m, a), _ll(back, b)) < 0.01
    before = list(m.obstacles) + list(m.popup_obstacles)
    assert len(back.obstacles) == len(before)
    for a, b in zip(before, back.obstacles, strict=True):
        assert bool(a.polygon_m) == bool(b.polygon_m)
        if a.polygon_m:
            assert len(a.polygon_m) == len(b.polygon_m)
            assert max(_metres(_ll(m, p), _ll(back, q)) for p, q in zip(a.polygon_m, b.polygon_m, strict=True)) < 0.01
        else:
            assert _metres(_ll(m, a.center_m), _ll(back, b.center_m)) < 0.01 and b.safe_radius_m == a.safe_radius_m
    assert _metres(_ll(m, m.start_m), _ll(back, back.start_m)) < 0.01
    assert _metres(_ll(m, m.goal_m), _ll(back, back.goal_m)) < 0.01
    assert [v.id for v in back.vehicles] == [v.id for v in m.vehicles]


SLOW = {"vehicles": [{"id": "UAV1", "role": "follower", "altitude_m": -2, "offset_m": [0, -8, 0]},
                     {"id": "UAV2", "role": "leader", "altitude_m": 0, "offset_m": [0, 0, 0]},
                     {"id": "UAV3", "role": "follower", "altitude_m": 2, "offset_m": [0, 8, 0]}],
        "limits": {"desired_speed_m_s": 2.5, "v_min_m_s": 0, "v_max_m_s": 6, "a_max_m_s2": 4, "delta_v_m_s": 1},
        "safety": {"min_separation_m": 4}, "control": {"vehicle_repulsion": {"r_min_m": 4, "r_max_m": 7}}}


def test_a_plan_as_qgc_writes_it_imports_into_a_valid_mission(tmp_path):
    """The exclusion circles are the obstacles; the fence is the inclusion polygon and the
    inclusion circle (as its inscribed polygon); the route runs from the takeoff through
    the three waypoints and back to the start (the return to launch); the speed change and
    the rally point are listed as not taken; the template's formation starts at the
    takeoff. The default template's 20 m formation at 5 m/s cannot turn back at the last
    waypoint: refused, naming that item."""
    refused = _gcs("import", str(WRITTEN), "--out", str(tmp_path / "no.json"))
    assert refused.returncode == 2 and "mission.items[4]: " in refused.stderr and "turns" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1 and not (tmp_path / "no.json").exists()
    template, out_f = tmp_path / "slow.json", tmp_path / "q.json"
    template.write_text(json.dumps(SLOW))
    out = _gcs("import", str(WRITTEN), "--out", str(out_f), "--template", str(template))
    assert out.returncode == 0, out.stderr
    assert "not taken: mission.items[1]: command 178" in out.stdout and "not taken: rallyPoints.points[0]" in out.stdout
    m = mission.load(out_f)
    plan = json.loads(WRITTEN.read_text())
    o = m.geodetic_origin

    def ne(lat, lon):
        return np.array(pymap3d.geodetic2ned(lat, lon, o.alt_m, o.lat_deg, o.lon_deg, o.alt_m)[:2])

    circles = [c for c in plan["geoFence"]["circles"] if not c["inclusion"]]
    assert len(m.obstacles) == len(circles) == 2
    for ob, c in zip(m.obstacles, circles, strict=True):
        np.testing.assert_allclose(ob.center_m, ne(*c["circle"]["center"]), atol=0.01)
        assert ob.safe_radius_m == c["circle"]["radius"]
    assert len(m.fence_m) == 2
    for lat, lon in plan["geoFence"]["polygons"][0]["polygon"]:
        assert min(np.linalg.norm(ne(lat, lon) - np.array(v)) for v in m.fence_m[0]) < 0.01
    inclusion = next(c for c in plan["geoFence"]["circles"] if c["inclusion"])["circle"]
    assert np.allclose(np.linalg.norm(np.array(m.fence_m[1]) - ne(*inclusion["center"]), axis=1),
                       inclusion["radius"], atol=0.01)
    items = plan["mission"]["items"]
    np.testing.assert_allclose(m.start_m, ne(*items[0]["params"][4:6]), atol=0.01)
    np.testing.assert_allclose(m.goal_m, m.start_m, atol=0.01)                     # back to launch
    np.testing.assert_allclose(m.waypoints_m, [ne(*items[k]["params"][4:6]) for k in (2, 3, 4)], atol=0.01)
    lead = m.vehicles[m.leader_index]
    np.testing.assert_allclose(lead.position_m, m.start_m, atol=0.01)
    assert lead.altitude_m == 15
    for v in m.vehicles:
        if v is not lead:
            assert np.linalg.norm(np.subtract(v.position_m, lead.position_m)) == pytest.approx(8.0, abs=0.01)


@pytest.mark.parametrize("change, message", [
    (lambda p: p.update(fileType="Mission"), "fileType: not a QGroundControl plan"),
    (lambda p: p["geoFence"]["polygons"][0].update(polygon=[[47.3976, 8.5453], [47.3995, 8.5452]]),
     "geoFence.polygons[0].polygon: 2 vertices"),
    (lambda p: p["geoFence"]["polygons"][0].update(polygon=[[47.3976, 8.5453], [47.3995, 8.5482], [47.3995, 8.5452],
                                                            [47.3976, 8.5482]]),
     "geoFence.polygons[0]: the polygon crosses itself"),
    (lambda p: p["mission"].update(items=p["mission"]["items"][:2]), "mission.items: need at least two"),
    (lambda p: p["geoFence"]["circles"][0]["circle"].update(radius="big"), "geoFence.circles[0].circle.radius"),
    (lambda p: p["mission"]["items"][2]["params"].__setitem__(4, 123.0), "mission.items[2].params"),
    (lambda p: p["mission"]["items"][3]["params"].__setitem__(4, 47.3987712),    # into an exclusion circle
     "mission.items[3]: at 47.3987712"),
    (lambda p: p["mission"]["items"].append({"type": "ComplexItem", "complexItemType": "spiral"}),
     "mission.items[6]: a complex item of type 'spiral' cannot be taken"),
])
def test_a_plan_that_cannot_make_a_mission_is_one_line_naming_the_field(tmp_path, change, message):
    plan = json.loads(WRITTEN.read_text())
    if "47.3987712" in message:
        plan["mission"]["items"][3]["params"][5] = 8.5472105
    change(plan)
    bad = tmp_path / "bad.plan"
    bad.write_text(json.dumps(plan))
    out = _gcs("import", str(bad), "--out", str(tmp_path / "x.json"))
    assert out.returncode == 2 and message in out.stderr and str(bad) in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and not (tmp_path / "x.json").exists()
    with pytest.raises(MissionError):
        qgc.from_plan(plan)
