"""Routes through waypoints (docs/zones.md §3): the leader's curve visits every waypoint in
order, rounds each turn within the turn limit, goes round what blocks a leg, says which
waypoint it cannot turn at, and a re-plan keeps the waypoints still ahead."""

import json

import numpy as np
import pytest

from gcs import mission
from gcs.errors import PlanningError
from gcs.planning import plan_leader_path
from gcs.planning.leader import FLY_BY_MAX_LEG, FLY_BY_RADIUS_FACTOR, WaypointTurnError
from gcs.planning.replan import remaining_waypoints, replan_from
from tests.conftest import ROOT

CITY = ROOT / "missions" / "scenarios" / "city_block.json"


def _mission(waypoints, obstacles=(), start=(30.0, 40.0), goal=(270.0, 262.0), **limits):
    d = json.loads(CITY.read_text())
    d.pop("geofence")
    d["obstacles"] = list(obstacles)
    d["route"] = {"start_m": list(start), "goal_m": list(goal), "waypoints_m": [list(w) for w in waypoints]}
    d["limits"].update(limits)
    return mission.parse(d)


def _visits(m, plan):
    """For each waypoint: (the arc position where the curve comes nearest, how near)."""
    path = plan.fitted.path
    u = path.nearest(np.array(m.waypoints_m))
    near = np.linalg.norm(path.position(u) - np.array(m.waypoints_m), axis=1)
    return path.arc_length(u), near


def _fly_by_gap(turn_rad, radius_m, legs_m):
    """How far from its waypoint the rounded curve may pass (the arc of the fly-by's radius)."""
    d = min(FLY_BY_RADIUS_FACTOR * radius_m * np.tan(turn_rad / 2), FLY_BY_MAX_LEG * min(legs_m))
    return d / np.cos(turn_rad / 2) - d * np.tan(turn_rad / 2) * 0.0 if turn_rad > 0 else 0.0


def test_the_route_visits_every_waypoint_in_order_within_the_turn_limit():
    wps = [(120.0, 60.0), (200.0, 122.0), (232.0, 222.0), (150.0, 250.0)]
    m = _mission(wps, goal=(60.0, 270.0))
    plan = plan_leader_path(m)
    arc, near = _visits(m, plan)
    assert (np.diff(arc) > 0).all()                                   # in order
    stops = np.array([m.start_m] + wps + [m.goal_m])
    for k, _w in enumerate(wps):
        a, b = stops[k + 1] - stops[k], stops[k + 2] - stops[k + 1]
        turn = np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b))
        d = min(FLY_BY_RADIUS_FACTOR * m.limits.turn_radius_m * np.tan(turn / 2),
                FLY_BY_MAX_LEG * min(np.linalg.norm(a), np.linalg.norm(b)))
        assert near[k] <= d * np.tan(turn / 2) + 0.5, (k, near[k])    # within the corner the fly-by cuts
    assert plan.fitted.min_turn_radius_m >= m.limits.turn_radius_m
    np.testing.assert_allclose(plan.fitted.path.position(plan.fitted.path.u_range[1]), m.goal_m, atol=1e-6)


def test_a_waypoint_on_a_straight_line_is_flown_through():
    m = _mission([(150.0, 151.0)], start=(30.0, 32.0), goal=(270.0, 270.0))
    _, near = _visits(m, plan_leader_path(m))
    assert near[0] < 1e-6


def test_a_blocked_leg_goes_round_the_obstacle_and_on_to_the_next_waypoint():
    block = {"id": "B", "polygon_m": [[60, 30], [90, 30], [90, 90], [60, 90]], "safe_margin_m": 3,
             "influence_m": 15}
    m = _mission([(150.0, 60.0), (220.0, 200.0)], obstacles=[block], start=(20.0, 60.0))
    plan = plan_leader_path(m)
    assert plan.collision_free and plan.fitted.min_clearance_m >= 0.0
    arc, near = _visits(m, plan)
    assert (np.diff(arc) > 0).all() and near.max() < 15.0


def test_a_turn_that_cannot_be_rounded_names_its_waypoint():
    m = _mission([(150.0, 60.0), (156.0, 40.0)])                       # a hairpin with a 21 m leg
    with pytest.raises(WaypointTurnError) as e:
        plan_leader_path(m)
    assert e.value.index == 1 and str(e.value).startswith("waypoint 1 (156.0, 40.0) m turns ")
    assert "needs legs of at least" in str(e.value)
    slow = _mission([(150.0, 60.0), (156.0, 40.0)], desired_speed_m_s=3.0)   # slower: a tighter turn fits
    assert plan_leader_path(slow).fitted.min_turn_radius_m >= slow.limits.turn_radius_m
    assert issubclass(WaypointTurnError, PlanningError)


def test_a_replan_keeps_the_waypoints_still_ahead_and_drops_those_behind():
    wps = [(120.0, 60.0), (200.0, 122.0), (232.0, 222.0)]
    m = _mission(wps)
    path = plan_leader_path(m).fitted.path
    past_first = path.position(float(path.nearest(np.array([wps[0]]))[0]) + 20.0)
    u_now = float(path.nearest(past_first[None])[0])
    assert remaining_waypoints(m, path, u_now) == wps[1:]
    popup = mission.Obstacle(id="P", center_m=(170.0, 100.0), radius_m=5.0, safe_radius_m=8.0, influence_m=20.0,
                             threat_weight=1.0, known_at_s=10.0)
    plan, spliced = replan_from(m, path, past_first, list(m.obstacles) + [popup])
    u = spliced.nearest(np.array(wps))
    near = np.linalg.norm(spliced.position(u) - np.array(wps), axis=1)
    assert near[1] < 20.0 and near[2] < 20.0                          # still flies by the two ahead
    assert np.diff(spliced.arc_length(u)[1:]).min() > 0
    assert np.linalg.norm(spliced.position(spliced.u_range[1]) - m.goal_m) < 1e-6
