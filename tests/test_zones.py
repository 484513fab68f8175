"""Polygon obstacles and polygon fences in every layer (docs/zones.md): the mission format
and its one-line errors, the planner's grid and threat, the leader's and the followers'
paths, the controller's field, the safety monitor and the pre-arm check, the metrics,
the run folder's GeoJSON and the live map, each against a brute-force distance."""

import copy
import json
import math

import numpy as np
import pytest
from matplotlib.path import Path as MplPath

from gcs import mission, safety
from gcs.control import _kernel
from gcs.control.step import Gains, Obstacles
from gcs.errors import MissionError
from gcs.io import geo
from gcs.mission import frames
from gcs.planning import plan_leader_path
from gcs.planning.formation import plan_tables
from gcs.planning.grid import build_grid
from gcs.sim.metrics import clearances
from gcs.ui.web.scene import scene
from tests.conftest import ROOT
from tests.oracle import control as oracle
from tests.test_geometry import brute_distance, random_polygon

CITY = ROOT / "missions" / "scenarios" / "city_block.json"


@pytest.fixture(scope="module")
def city():
    return mission.load(CITY)


def _doc():
    return json.loads(CITY.read_text())


def _brute(points, poly):
    """(k,) signed distance of each point to the polygon, brute force."""
    out = []
    for p in np.asarray(points).reshape(-1, 2):
        d, inside, _ = brute_distance(tuple(p), [tuple(v) for v in poly])
        out.append(-d if inside else d)
    return np.array(out)


@pytest.mark.parametrize("change, message", [
    (lambda d: d["obstacles"][0].update(polygon_m=[[135, 70], [175, 70]]),
     "obstacles[0].polygon_m: obstacle 'L1' has 2 vertices; a polygon needs at least 3"),
    (lambda d: d["obstacles"][0].update(polygon_m=[[100, 100], [150, 150], [150, 100], [100, 150]]),
     "obstacles[0].polygon_m: obstacle 'L1' crosses itself (edges 0-1 and 2-3)"),
    (lambda d: d["obstacles"][0].update(polygon_m=[[100, 100], [350, 100], [150, 150]]),
     "obstacles[0].polygon_m[1]: obstacle 'L1''s vertex (350.0, 100.0) m is outside the area"),
    (lambda d: d["obstacles"][0].update(polygon_deg=[[47.0, 8.0], [47.0, 8.001], [47.001, 8.0]]),
     "obstacles[0].polygon_m: obstacle 'L1' gives both polygon_m and polygon_deg"),
    (lambda d: d["obstacles"][0].update(polygon_m=[[100, 100], [120, 120], [140, 140]]),
     "obstacles[0].polygon_m: obstacle 'L1' has no area"),
    (lambda d: d["obstacles"].append({"id": "X", "influence_m": 5}),
     "obstacles[3]: obstacle 'X' needs center_m and radius_m (a circle), or polygon_m or polygon_deg"),
    (lambda d: d["geofence"].update(polygons_m=[[[8, 8], [250, 8], [250, 250], [8, 250]]]),
     "route.goal_m: [270.0, 262.0] is outside every geofence polygon"),
    (lambda d: d["geofence"]["polygons_m"][0].__setitem__(0, [-5, -5]),
     "geofence.polygons_m[0][0]: geofence polygon 0's vertex (-5.0, -5.0) m is outside the area"),
])
def test_a_bad_polygon_is_one_line_naming_it(change, message):
    d = _doc()
    change(d)
    with pytest.raises(MissionError) as e:
        mission.parse(d)
    assert str(e.value).startswith(message) and "\n" not in str(e.value)


def test_a_polygon_in_degrees_is_the_same_polygon_in_metres(city):
    d = _doc()
    metres = np.array(d["obstacles"][0]["polygon_m"])
    lat, lon, _ = frames.ned_to_geodetic(city.geodetic_origin, np.column_stack([metres, np.zeros(len(metres))]))
    d["obstacles"][0] = {**{k: v for k, v in d["obstacles"][0].items() if k != "polygon_m"},
                         "polygon_deg": [[float(a), float(b)] for a, b in zip(lat, lon, strict=True)] + [[float(lat[0]),
                                                                                              float(lon[0])]]}
    back = mission.parse(d).obstacles[0]
    assert np.allclose(back.polygon_m, metres, atol=1e-3)                  # the closing vertex dropped
    assert back.radius_m == 0.0 and back.safe_radius_m == 3.0 and back.center_m == pytest.approx(metres.mean(0))


def test_the_grid_blocks_and_threatens_by_the_distance_to_the_boundary(city):
    rng = np.random.default_rng(5)
    poly = random_polygon(rng, concave=True, centre=(150.0, 150.0))
    ob = mission.Obstacle(id="S", center_m=(150.0, 150.0), radius_m=0.0, safe_radius_m=4.0, influence_m=20.0,
                          threat_weight=2.0, polygon_m=tuple(map(tuple, poly)))
    grid = build_grid(city.area, [ob])
    centres = grid.centres_m(np.argwhere(np.ones(grid.shape, bool))).reshape(grid.shape + (2,))
    near = np.abs(centres - 150.0).max(axis=-1) < 60.0                    # the cells the polygon can reach
    d = _brute(centres[near], poly)
    assert (grid.blocked[near] == (d - 4.0 < grid.cell_m * math.sqrt(0.5))).all()
    np.testing.assert_allclose(grid.threat[near], 2.0 * np.maximum(0.0, 20.0 - np.maximum(d, 0.0)), atol=1e-9)
    assert not grid.blocked[~near].any() and (grid.threat[~near] == 0).all()


def test_every_path_keeps_out_of_every_polygon_and_inside_the_fence(city):
    """The leader's curve and the followers' offset paths on city_block: outside each
    polygon's safe margin (brute force) and inside the notched fence."""
    tables = plan_tables(city, city.offsets_sf_m)
    fence = MplPath(np.array(city.fence_m[0]))
    for i, v in enumerate(city.vehicles):
        pts = tables.points_m[i]
        assert fence.contains_points(pts).all(), v.id
        for ob in city.obstacles:
            if ob.polygon_m:
                assert _brute(pts[::4], ob.polygon_m).min() >= ob.safe_radius_m - 1e-6, (v.id, ob.id)
            else:
                assert np.linalg.norm(pts - ob.center_m, axis=1).min() >= ob.safe_radius_m - 1e-6


def test_the_controller_feels_a_polygon_as_eq21_at_its_boundary_distance():
    poly = random_polygon(np.random.default_rng(9), concave=True)
    ob = mission.Obstacle(id="S", center_m=(0.0, 0.0), radius_m=0.0, safe_radius_m=2.0, influence_m=25.0,
                          threat_weight=1.0, polygon_m=tuple(map(tuple, poly)))
    obs = Obstacles.of([ob], [], clearance_m=2.0)
    pos = np.random.default_rng(1).uniform(-50, 50, (200, 2))
    g = Gains(v_des=5.0, v_min=0.0, v_max=10.0, a_max=5.0, delta_v=2.0, l1_m=15.0, rep_b=1.0, rep_c_m=5.0,
              rep_r_min_m=5.0, rep_r_max_m=15.0, obs_b=1.0, obs_c_m=10.0, mov_b=1.0, mov_c_m=10.0, leak_tau_s=1.0,
              mass_factor=1.0, kp_traditional=0.5)
    k = obs.contiguous()
    force = np.array([_kernel.obstacle_repulsion(float(p[0]), float(p[1]), k, g.record[0], np.inf) for p in pos])
    for p, f in zip(pos, force, strict=True):
        b, inside, q = brute_distance(tuple(p), [tuple(v) for v in poly])
        d = -b if inside else b
        way = (np.subtract(p, q) / max(b, 1e-12)) * (-1.0 if inside else 1.0)
        expect = oracle.field(way[None] * 100.0, 100.0 - d + 4.0, 100.0 - d + 25.0, 1.0, 10.0)[0]   # eq. 21
        np.testing.assert_allclose(f, expect, rtol=1e-6, atol=1e-9)
        if 4.0 < d < 25.0:
            assert f @ way > 0                                               # pushed out, the right way


def test_the_monitor_and_the_prearm_check_judge_polygons_and_the_fence(city):
    lim = safety.Limits.of(city)
    l1 = next(o for o in city.obstacles if o.id == "L1")
    inside_margin = np.array([[155.0, 88.0]])            # 2 m above the L's inner edge (north 86): inside its 3 m
    d = _brute(inside_margin, l1.polygon_m)[0]
    assert 0 < d < l1.safe_radius_m
    pos = np.zeros((3, 3))
    pos[:, :2] = [[155.0, 88.0], [100.0, 200.0], [200.0, 50.0]]   # in L1's margin, clear, past the fence's notch
    pos[:, 2] = -10.0
    found = safety.check(0.0, pos, np.zeros((3, 3)), np.zeros((3, 3)), None, lim)
    obstacle = [v for v in found if v.kind == "obstacle" and not v.predicted]
    assert [(v.vehicles, v.what) for v in obstacle] == [((0,), "L1")] and obstacle[0].value == pytest.approx(d)
    fence = [v for v in found if v.kind == "geofence" and not v.predicted]
    notch = _brute([[200.0, 50.0]], city.fence_m[0])[0] - city.safety.geofence_margin_m   # outside it, less the margin
    assert [(v.vehicles, v.what) for v in fence] == [((2,), "polygon")] and fence[0].value == pytest.approx(notch)
    assert "beyond the fence polygons" in fence[0].text([v.id for v in city.vehicles])
    # the pre-arm check: a path through L1 is refused, naming it
    tables = plan_tables(city, city.offsets_sf_m)
    bad = copy.deepcopy(tables)
    bad.points_m[1, 100] = [155.0, 80.0]
    report = safety.check_plan(city, bad)
    assert any("L1's boundary" in e for e in report.errors), report.errors
    assert safety.check_plan(city, tables).errors == []


def test_the_metrics_measure_a_polygon_from_its_boundary(city):
    from gcs.sim import simulate

    res = simulate(city, "improved", duration_s=20.0)
    clear = clearances(res, city)
    for ob in city.obstacles:
        if ob.polygon_m:
            brute = np.array([_brute(res.pos_m[::5, i], ob.polygon_m).min() for i in range(len(city.vehicles))])
            np.testing.assert_allclose(clear[ob.id], brute - ob.safe_radius_m, atol=0.3)   # every 5th sample


def test_the_run_folders_geojson_and_the_live_map_draw_the_polygons(city):
    collection = geo.tracks_geojson(city, np.zeros(0), np.zeros((0, 3, 3)), 0.0)
    bodies = {f["properties"]["id"]: f for f in collection["features"] if f["properties"]["kind"] == "obstacle_body"}
    assert set(bodies) == {"L1", "U1"}
    o = city.geodetic_origin
    for ob in city.obstacles:
        if not ob.polygon_m:
            continue
        ring = np.array(bodies[ob.id]["geometry"]["coordinates"][0])
        assert np.allclose(ring[0], ring[-1])                               # closed, as RFC 7946 asks
        back = frames.geodetic_to_ned(o, ring[:-1, ::-1])
        assert min(np.abs(np.roll(back, k, axis=0) - np.array(ob.polygon_m)).max()
                   for k in range(len(back))) < 0.01 or min(
            np.abs(np.roll(back[::-1], k, axis=0) - np.array(ob.polygon_m)).max() for k in range(len(back))) < 0.01
    fences = [f for f in collection["features"] if f["properties"]["kind"] == "fence"]
    assert len(fences) == 1
    kml = geo.geojson_to_kml(collection)
    assert kml.count("<Polygon>") == len([f for f in collection["features"] if f["geometry"]["type"] == "Polygon"])
    page = scene(city, [])
    shown = {o["id"]: o for o in page["obstacles"]}
    assert shown["L1"]["polygon_m"] == [list(v) for v in city.obstacles[0].polygon_m]
    outline = np.array(shown["L1"]["safe_outline_m"])
    assert np.abs(_brute(outline[::5], city.obstacles[0].polygon_m) - 3.0).max() < 0.3
    assert page["fence_m"] == [[list(v) for v in city.fence_m[0]]]


def test_circles_are_measured_exactly_as_before(city):
    """A circle is a point core: its planner clearance, threat and controller field are the
    plain circle formulas, bit for bit."""
    paper = mission.load(ROOT / "missions" / "paper.json")
    grid = build_grid(paper.area, paper.obstacles)
    c = np.array([o.center_m for o in paper.obstacles])
    r = np.linalg.norm(grid.centres_m(np.argwhere(np.ones(grid.shape, bool)))[:, None] - c, axis=-1)
    w = np.array([o.threat_weight for o in paper.obstacles])
    infl = np.array([o.influence_m for o in paper.obstacles])
    assert np.array_equal(grid.threat.ravel(), np.sum(w * np.maximum(0.0, infl - r), axis=-1))
    obs = Obstacles.of(paper.obstacles, [])
    assert len(obs.static_first) == 0 and np.array_equal(obs.static_centre_m, c)
    assert plan_leader_path(paper).fitted.path.length_m > 0


def test_the_metrics_count_a_vehicle_beyond_the_fence_polygons(city):
    """fence_clearance: the notch's corner (182, 92) is outside; 5 m past its edge is the
    monitor's margin, 6 m past it a violation."""
    from types import SimpleNamespace

    from gcs.sim.metrics import fence_clearance

    pos = np.array([[[100.0, 100.0], [150.0, 150.0], [187.0, 60.0]],
                    [[100.0, 100.0], [150.0, 150.0], [188.0, 60.0]]])   # (T, n, 2): UAV3 6 m into the notch
    clear = fence_clearance(SimpleNamespace(pos_m=pos), city)
    assert clear[0] > 0 and clear[1] > 0
    assert clear[2] == pytest.approx(city.safety.geofence_margin_m - 6.0)
    no_fence = mission.load(ROOT / "missions" / "paper.json")
    inside = fence_clearance(SimpleNamespace(pos_m=np.array([[[-7.0, 50.0]]])), no_fence)
    assert inside[0] == pytest.approx(no_fence.safety.geofence_margin_m - 7.0)
