"""Plans as other tools write them (tests/data/plans: QGroundControl's, MAVSDK's, an
ArduPilot user's; KML and GeoJSON written here by simplekml and the geojson package):
each imports into a mission whose planned paths keep inside every inclusion zone and
outside every exclusion zone of the file's own coordinates, or is refused with one line
naming the item that cannot be taken (docs/zones.md §5)."""

from __future__ import annotations

import json
import subprocess
import sys

import geojson
import numpy as np
import pymap3d
import pytest
import simplekml
from matplotlib.path import Path as MplPath

from gcs import mission
from gcs.mission import frames
from gcs.planning.formation import plan_tables
from tests.conftest import ROOT

PLANS = ROOT / "tests" / "data" / "plans"
SLOW = {"vehicles": [{"id": "UAV1", "role": "follower", "altitude_m": -2, "offset_m": [0, -8, 0]},
                     {"id": "UAV2", "role": "leader", "altitude_m": 0, "offset_m": [0, 0, 0]},
                     {"id": "UAV3", "role": "follower", "altitude_m": 2, "offset_m": [0, 8, 0]}],
        "limits": {"desired_speed_m_s": 2.5, "v_min_m_s": 0, "v_max_m_s": 6, "a_max_m_s2": 4, "delta_v_m_s": 1},
        "safety": {"min_separation_m": 4}, "control": {"vehicle_repulsion": {"r_min_m": 4, "r_max_m": 7}}}
SOLO = {"vehicles": [{"id": "UAV1", "role": "leader", "altitude_m": 0, "offset_m": [0, 0, 0]}],
        "limits": {"desired_speed_m_s": 1.0, "v_min_m_s": 0, "v_max_m_s": 4, "a_max_m_s2": 4, "delta_v_m_s": 0.5}}
# the polygon QGroundControl's KML test file draws (Redmond, WA), as (lat, lon)
QGC_KML_RING = [(47.65965281788451, -122.1059149362712), (47.66002598220988, -122.1044593196253),
                (47.66034166158975, -122.1047336695092), (47.6599810708829, -122.1061470943783)]


def _gcs(*args):
    return subprocess.run([sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=180)


def _zones(files):
    """(inclusion rings, exclusion rings, exclusion circles) in (lat, lon) from the files
    themselves, read here without gcs: what the planned paths are checked against."""
    inc, exc, circ = [], [], []
    for f in files:
        if f.suffix == ".plan":
            fence = json.loads(f.read_text()).get("geoFence", {})
            for p in fence.get("polygons", []):
                (inc if p.get("inclusion", True) else exc).append([tuple(v) for v in p["polygon"]])
            for c in fence.get("circles", []):
                if c["inclusion"]:
                    inc.append(("circle", tuple(c["circle"]["center"]), c["circle"]["radius"]))
                else:
                    circ.append((tuple(c["circle"]["center"]), c["circle"]["radius"]))
        elif f.suffix == ".kml" and "qgc_polygon_good" in f.name:
            exc.append(QGC_KML_RING)
    return inc, exc, circ


def _check_paths(m, files):
    """Every planned path sample: inside an inclusion zone (if any), outside every exclusion."""
    inc, exc, circ = _zones(files)
    tables = plan_tables(m, m.offsets_sf_m)
    pts = tables.points_m.reshape(-1, 2)
    lat, lon, _ = frames.ned_to_geodetic(m.geodetic_origin, np.column_stack([pts, np.zeros(len(pts))]))
    ll = np.column_stack([lat, lon])
    if inc:
        ok = np.zeros(len(ll), bool)
        for z in inc:
            if z[0] == "circle":
                n, e, _ = pymap3d.geodetic2ned(lat, lon, 0, z[1][0], z[1][1], 0)
                ok |= np.hypot(n, e) <= z[2]
            else:
                ok |= MplPath(np.array(z)).contains_points(ll)
        assert ok.all(), f"{(~ok).sum()} samples outside every inclusion zone"
    for ring in exc:
        inside = MplPath(np.array(ring)).contains_points(ll)
        assert not inside.any(), f"{inside.sum()} samples inside an exclusion polygon"
    for centre, r in circ:
        n, e, _ = pymap3d.geodetic2ned(lat, lon, 0, centre[0], centre[1], 0)
        assert np.hypot(n, e).min() >= r - 0.01


def _import(tmp_path, files, template=None):
    out = tmp_path / "m.json"
    args = ["import", *map(str, files), "--out", str(out)]
    if template is not None:
        t = tmp_path / "template.json"
        t.write_text(json.dumps(template))
        args += ["--template", str(t)]
    return _gcs(*args), out


# every real file: (files, template, None for "imports", or the item the refusal names)
CASES = [
    ("mavsdk_qgroundcontrol_sample.plan", None, "mission.items[4]: "),           # a 20 m box at 5 m/s
    ("mavsdk_qgroundcontrol_sample.plan", SLOW, None),
    ("mavsdk_qgroundcontrol_sample_with_survey.plan", SLOW, "mission.items[1] (survey point 0): "),
    ("mavsdk_qgroundcontrol_sample_with_survey.plan", SOLO, None),
    ("ardupilot_zigzag.plan", None, "mission.items[6]: "),
    ("ardupilot_zigzag.plan", SLOW, None),
    ("../qgc_written.plan", SLOW, None),
    ("air_router_sim_quad.plan", None, None),        # a concave fence, a no-fly polygon, 36 waypoints
    ("qgc_polygon_good.kml", None, "no route"),
]


@pytest.mark.parametrize("name, template, refusal", CASES,
                         ids=[f"{c[0]}-{'default' if c[1] is None else 'slow' if c[1] is SLOW else 'solo'}"
                              for c in CASES])
def test_every_real_file_imports_keeping_its_zones_or_is_refused_naming_the_item(tmp_path, name, template, refusal):
    f = (PLANS / name).resolve()
    out, m_f = _import(tmp_path, [f], template)
    if refusal is not None:
        assert out.returncode == 2 and refusal in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr
        assert not m_f.exists()
        return
    assert out.returncode == 0, out.stderr
    _check_paths(mission.load(m_f), [f])


def test_what_a_plan_has_that_a_formation_does_not_fly_is_listed(tmp_path):
    out, _ = _import(tmp_path, [PLANS / "mavsdk_qgroundcontrol_sample.plan"], SLOW)
    lines = [line for line in out.stdout.splitlines() if line.startswith("not taken: ")]
    assert [line.split(":")[1].strip() for line in lines] == ["mission.items[0]", "mission.items[2]",
                                                             "mission.items[3]", "mission.items[7]"]
    survey, _ = _import(tmp_path, [PLANS / "mavsdk_qgroundcontrol_sample_with_survey.plan"], SOLO)
    assert "its 8 transect points are flown as waypoints" in survey.stdout
    m = mission.load(tmp_path / "m.json")
    plan = json.loads((PLANS / "mavsdk_qgroundcontrol_sample_with_survey.plan").read_text())
    transects = plan["mission"]["items"][1]["TransectStyleComplexItem"]["VisualTransectPoints"]
    o = m.geodetic_origin
    ends = [m.start_m] + list(m.waypoints_m) + [m.goal_m]
    want = [pymap3d.geodetic2ned(a, b, o.alt_m, o.lat_deg, o.lon_deg, o.alt_m)[:2] for a, b in transects]
    np.testing.assert_allclose(ends[1:], want, atol=0.01)                 # after the home: every transect point


def test_a_plan_with_no_fence_gets_the_waypoints_bounds_plus_the_formations_width(tmp_path):
    out, m_f = _import(tmp_path, [PLANS / "ardupilot_zigzag.plan"], SLOW)
    assert out.returncode == 0, out.stderr
    m = mission.load(m_f)
    pts = np.array([m.start_m] + list(m.waypoints_m) + [m.goal_m])
    assert not m.fence_m
    assert pts.min() >= 15.0 + 8.0 - 1e-6 and (np.array(m.area.size_m) - pts.max(axis=0) >= 23.0 - 2.5).all()
    assert len(m.waypoints_m) == 16 and m.vehicles[m.leader_index].altitude_m == 100


def _kml_route(tmp_path):
    """A fence and a route round QGC's KML polygon, written by simplekml."""
    kml = simplekml.Kml()
    lat0, lon0 = 47.65995, -122.1053
    fence = [(lon0 - 0.004, lat0 - 0.0025), (lon0 + 0.004, lat0 - 0.0025), (lon0 + 0.004, lat0 + 0.0025),
             (lon0 + 0.0005, lat0 + 0.0025), (lon0 + 0.0005, lat0 + 0.0012), (lon0 - 0.004, lat0 + 0.0012)]
    kml.newpolygon(name="Geofence", outerboundaryis=fence + fence[:1])
    kml.newlinestring(name="route", coords=[(lon0 - 0.0033, lat0 - 0.0018), (lon0, lat0 - 0.0019),
                                            (lon0 + 0.0032, lat0 - 0.0012), (lon0 + 0.0033, lat0 + 0.0018)])
    kml.newpoint(name="pilot", coords=[(lon0, lat0)])
    f = tmp_path / "route.kml"
    kml.save(str(f))
    return f


def test_a_kml_fence_and_route_with_qgcs_kml_building_import_together(tmp_path):
    """Zones from two tools: the building from QGroundControl's KML, the fence (a notched
    polygon named Geofence) and the route from a file simplekml wrote."""
    route = _kml_route(tmp_path)
    out, m_f = _import(tmp_path, [route, PLANS / "qgc_polygon_good.kml"])
    assert out.returncode == 0, out.stderr
    assert "not taken: Placemark 2 (pilot): a point" in out.stdout
    m = mission.load(m_f)
    assert len(m.fence_m) == 1 and len(m.fence_m[0]) == 6 and [bool(o.polygon_m) for o in m.obstacles] == [True]
    assert len(m.waypoints_m) == 2
    _check_paths(m, [PLANS / "qgc_polygon_good.kml"])
    fence = MplPath(np.array(m.fence_m[0]))
    assert fence.contains_points(plan_tables(m, m.offsets_sf_m).points_m.reshape(-1, 2)).all()


def test_a_geojson_drawing_imports_with_its_holes_and_its_fence(tmp_path):
    """A FeatureCollection as the geojson package writes it: a fence polygon with a hole
    (a no-fly pond inside the field), a concave exclusion polygon, and a route line."""
    lat0, lon0 = 52.0, 5.0
    d = 0.001

    def ring(pts):
        return [(lon0 + e * d, lat0 + n * d) for n, e in pts] + [(lon0 + pts[0][1] * d, lat0 + pts[0][0] * d)]

    fence = geojson.Polygon([ring([(0, 0), (0, 6), (4, 6), (4, 0)]), ring([(2.8, 4.6), (2.8, 5.4), (3.6, 5.4),
                                                                          (3.6, 4.6)])])
    building = geojson.Polygon([ring([(1.2, 2.2), (1.2, 3.4), (2.0, 3.4), (2.0, 2.6), (2.8, 2.6), (2.8, 2.2)])])
    route = geojson.LineString([(lon0 + 0.8 * d, lat0 + 0.6 * d), (lon0 + 3.0 * d, lat0 + 0.6 * d),
                                (lon0 + 5.2 * d, lat0 + 1.6 * d), (lon0 + 5.0 * d, lat0 + 2.4 * d)])
    fc = geojson.FeatureCollection([geojson.Feature(geometry=fence, properties={"name": "field", "kind": "fence"}),
                                    geojson.Feature(geometry=building, properties={"name": "barn"}),
                                    geojson.Feature(geometry=route, properties={"name": "route"}),
                                    geojson.Feature(geometry=geojson.Point((lon0, lat0)), properties={})])
    f = tmp_path / "field.geojson"
    f.write_text(geojson.dumps(fc))
    out, m_f = _import(tmp_path, [f])
    assert out.returncode == 0, out.stderr
    m = mission.load(m_f)
    assert len(m.fence_m) == 1 and [o.id for o in m.obstacles] == ["Z1", "Z2"]       # the pond and the barn
    assert "features[3]: a Point, not taken" in out.stdout
    pts = plan_tables(m, m.offsets_sf_m).points_m.reshape(-1, 2)
    assert MplPath(np.array(m.fence_m[0])).contains_points(pts).all()
    for ob in m.obstacles:
        assert not MplPath(np.array(ob.polygon_m)).contains_points(pts).any(), ob.id


@pytest.mark.parametrize("text, message", [
    ("<kml><Document><Placemark><name>x</name><Polygon><outerBoundaryIs><LinearRing><coordinates>"
     "5,52 5.001,52</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark></Document></kml>",
     "Placemark 0 (x): a polygon with 2 vertices"),
    ("<kml><Document><Placemark><LineString><coordinates>5,52 a,b</coordinates></LineString></Placemark>"
     "</Document></kml>", "Placemark 0 (unnamed) LineString: coordinate 1 'a,b' is not lon,lat"),
    ("<kml><Document>", "not KML: "),
    ("<gpx/>", "not KML: the document's root is <gpx>"),
])
def test_a_kml_that_cannot_be_taken_is_one_line_naming_the_placemark(tmp_path, text, message):
    f = tmp_path / "bad.kml"
    f.write_text(text)
    out = _gcs("import", str(f), "--out", str(tmp_path / "x.json"))
    assert out.returncode == 2 and message in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_the_imported_zigzag_is_flown_to_its_goal_round_every_hairpin(tmp_path):
    """ArduPilot's zigzag (QGC-written, 16 waypoints, hairpins of 130-175 degrees) with a slow
    line abreast: the formation arrives, with no safety violation, within 1.25x the
    baseline's time. Before, the inside followers' fold bridges spanned the whole route and
    the formation waited on them for 900 s without arriving (gcs.planning.formation._smooth_folds;
    the lag and eq. 15 now measure against each path's own slot)."""
    from gcs.sim import metrics, simulate

    out, m_f = _import(tmp_path, [PLANS / "ardupilot_zigzag.plan"], SLOW)
    assert out.returncode == 0, out.stderr
    m = mission.load(m_f)
    assert len(m.waypoints_m) >= 10
    runs = {meth: simulate(m, meth, seed=0) for meth in ("improved", "traditional")}
    assert all(r.arrived_s is not None for r in runs.values()), {k: r.arrived_s for k, r in runs.items()}
    assert runs["improved"].arrived_s < 1.25 * runs["traditional"].arrived_s
    assert metrics.violations(runs["improved"], m) == []


def test_a_real_plan_with_a_no_fly_polygon_is_flown_round_it_inside_its_concave_fence(tmp_path):
    """KumarRobotics' QGC-written PX4 plan: a ten-vertex concave inclusion fence, a no-fly
    polygon in the middle of a 36-waypoint route. The import keeps both as polygons (the fence
    not as its box), every waypoint in order, and the flown formation arrives with no safety
    violation: no vehicle in the no-fly zone's safe margin or past the fence's."""
    from gcs.sim import metrics, simulate

    f = PLANS / "air_router_sim_quad.plan"
    out, m_f = _import(tmp_path, [f])
    assert out.returncode == 0, out.stderr
    m = mission.load(m_f)
    raw = json.loads(f.read_text())
    items = raw["mission"]["items"]
    assert len(m.waypoints_m) == len(items) - 2                       # the takeoff starts, the last item ends
    wp_lat, wp_lon, _ = frames.ned_to_geodetic(m.geodetic_origin,
                                               np.column_stack([m.waypoints_m, np.zeros(len(m.waypoints_m))]))
    assert np.allclose(np.column_stack([wp_lat, wp_lon]), [it["params"][4:6] for it in items[1:-1]], atol=1e-7)
    (fence,) = m.fence_m
    assert len(fence) == 10
    (zone,) = [o for o in m.obstacles if o.polygon_m]
    assert len(zone.polygon_m) == 4
    run = simulate(m, "improved", seed=0)
    assert run.arrived_s is not None
    assert metrics.violations(run, m) == []
