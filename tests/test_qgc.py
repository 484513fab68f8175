"""QGroundControl plans in and out (#14 item 3): a round trip through a .plan keeps the
mission's geography, and a plan in QGC's own layout imports into a valid mission."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pymap3d
import pytest

from gcs import mission, qgc
from gcs.errors import MissionError
from tests.conftest import PAPER, ROOT

WRITTEN = ROOT / "tests" / "data" / "qgc_written.plan"


def _gcs(*args):
    return subprocess.run([sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=120)


def test_a_mission_round_trips_through_a_qgc_plan(tmp_path, paper_mission):
    """paper.json -> gcs export --qgc -> gcs import: the same origin, area, route ends,
    obstacle centres (1 cm) and safe radii; the plan is QGC's format (Plan v1, a takeoff,
    then waypoints at the leader's altitude, the area as an inclusion polygon)."""
    plan_f, back_f = tmp_path / "paper.plan", tmp_path / "back.json"
    out = _gcs("export", str(PAPER), "--qgc", str(plan_f))
    assert out.returncode == 0, out.stderr
    plan = json.loads(plan_f.read_text())
    assert plan["fileType"] == "Plan" and plan["version"] == 1 and plan["mission"]["version"] == 2
    items = plan["mission"]["items"]
    assert items[0]["command"] == qgc.MAV_CMD_NAV_TAKEOFF
    assert {i["command"] for i in items[1:]} == {qgc.MAV_CMD_NAV_WAYPOINT}
    leader = paper_mission.vehicles[paper_mission.leader_index]
    assert {i["Altitude"] for i in items} == {leader.altitude_m}
    assert plan["geoFence"]["polygons"][0]["inclusion"] is True
    assert all(c["inclusion"] is False for c in plan["geoFence"]["circles"])
    out = _gcs("import", str(plan_f), "--out", str(back_f), "--template", str(PAPER))
    assert out.returncode == 0, out.stderr
    m, back = paper_mission, mission.load(back_f)
    assert back.geodetic_origin == pytest.approx(m.geodetic_origin)
    assert back.area == m.area
    np.testing.assert_allclose(back.start_m, m.start_m, atol=0.01)
    np.testing.assert_allclose(back.goal_m, m.goal_m, atol=0.01)
    before = list(m.obstacles) + list(m.popup_obstacles)
    assert len(back.obstacles) == len(before)
    for a, b in zip(before, back.obstacles):
        np.testing.assert_allclose(b.center_m, a.center_m, atol=0.01)
        assert b.safe_radius_m == a.safe_radius_m
    assert [v.id for v in back.vehicles] == [v.id for v in m.vehicles]


def test_a_plan_as_qgc_writes_it_imports_into_a_valid_mission(tmp_path):
    """The exclusion circles are the obstacles (the inclusion circle is not), the area
    holds the fence polygon, the route runs from the takeoff to the last waypoint (the
    speed change and the return to launch have no place), and the default formation
    starts there: the leader at the takeoff, followers 20 m either side."""
    out_f = tmp_path / "q.json"
    out = _gcs("import", str(WRITTEN), "--out", str(out_f))
    assert out.returncode == 0, out.stderr
    m = mission.load(out_f)
    plan = json.loads(WRITTEN.read_text())
    o = m.geodetic_origin

    def ne(lat, lon):
        return np.array(pymap3d.geodetic2ned(lat, lon, o.alt_m, o.lat_deg, o.lon_deg, o.alt_m)[:2])

    circles = [c for c in plan["geoFence"]["circles"] if not c["inclusion"]]
    assert len(m.obstacles) == len(circles) == 2
    for ob, c in zip(m.obstacles, circles):
        np.testing.assert_allclose(ob.center_m, ne(*c["circle"]["center"]), atol=0.01)
        assert ob.safe_radius_m == c["circle"]["radius"]
    for lat, lon in plan["geoFence"]["polygons"][0]["polygon"]:               # inside, to 1 cm
        assert (ne(lat, lon) >= -0.01).all() and (ne(lat, lon) <= np.array(m.area.size_m) + 0.01).all()
    items = plan["mission"]["items"]
    np.testing.assert_allclose(m.start_m, ne(*items[0]["params"][4:6]), atol=0.01)
    np.testing.assert_allclose(m.goal_m, ne(*items[4]["params"][4:6]), atol=0.01)
    lead = m.vehicles[m.leader_index]
    np.testing.assert_allclose(lead.position_m, m.start_m, atol=0.01)
    assert lead.altitude_m == 15
    for v in m.vehicles:
        if v is not lead:
            assert np.linalg.norm(np.subtract(v.position_m, lead.position_m)) == pytest.approx(20.0, abs=0.01)


@pytest.mark.parametrize("change, message", [
    (lambda p: p.update(fileType="Mission"), "fileType: not a QGroundControl plan"),
    (lambda p: p["geoFence"].update(polygons=[]), "geoFence.polygons: no inclusion polygon"),
    (lambda p: p["mission"].update(items=p["mission"]["items"][:2]), "mission.items: need at least two"),
    (lambda p: p["geoFence"]["circles"][0]["circle"].update(radius="big"), "geoFence.circles[0].circle.radius"),
    (lambda p: p["mission"]["items"][2]["params"].__setitem__(4, 123.0), "mission.items[2].params"),
])
def test_a_plan_that_cannot_make_a_mission_is_one_line_naming_the_field(tmp_path, change, message):
    plan = json.loads(WRITTEN.read_text())
    change(plan)
    bad = tmp_path / "bad.plan"
    bad.write_text(json.dumps(plan))
    out = _gcs("import", str(bad), "--out", str(tmp_path / "x.json"))
    assert out.returncode == 2 and message in out.stderr and str(bad) in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and not (tmp_path / "x.json").exists()
    with pytest.raises(MissionError):
        qgc.from_plan(plan)
