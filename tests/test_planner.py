"""Planner on the paper mission, on a Fig. 4-like map, and its failures."""

import numpy as np
import pytest

from gcs.errors import PlanningError
from gcs.mission import Area, Obstacle
from gcs.planning import build_grid, plan, plan_leader_path
from gcs.planning.grid import clearance
from gcs.planning.repair import fit_route


@pytest.fixture(scope="module")
def paper_plans(paper_mission):
    return {mode: plan_leader_path(paper_mission, mode=mode) for mode in ("plain", "paper", "cost")}


def test_paper_trade_holds(paper_plans):
    """Claim 1 (Table 1): clearly less threat for a modest increase in length."""
    plain, paper = paper_plans["plain"].route, paper_plans["paper"].route
    assert paper.threat_cost <= 0.75 * plain.threat_cost
    assert paper.length_m <= 1.25 * plain.length_m
    cost = paper_plans["cost"].route
    assert cost.threat_cost < plain.threat_cost


def test_plain_is_the_shortest(paper_plans):
    lengths = {m: p.route.length_m for m, p in paper_plans.items()}
    assert lengths["plain"] <= min(lengths.values()) + 1e-9


@pytest.mark.parametrize("mode", ["plain", "paper", "cost"])
def test_paths_are_collision_free_and_curves_clear(paper_mission, paper_plans, mode):
    p = paper_plans[mode]
    assert p.route.collision_free and p.fitted.collision_free
    assert not p.grid.blocked[tuple(p.route.cells.T)].any()
    _, pts = p.fitted.path.sample(0.1)
    assert clearance(pts, p.grid.obstacles).min() >= 0.0           # every safe radius
    assert p.fitted.min_turn_radius_m >= paper_mission.limits.turn_radius_m
    np.testing.assert_allclose(p.fitted.path.position(p.fitted.path.u_range[0]), paper_mission.start_m)
    np.testing.assert_allclose(p.fitted.path.position(p.fitted.path.u_range[1]), paper_mission.goal_m)


def test_fig4_small_map_same_qualitative_result():
    """Fig. 4: cell 10, m_a 0.5, omega 1, r_max 70: near-equal length, more cells, less threat."""
    area = Area(size_m=(70.0, 100.0), cells=(7, 10))
    obs = [Obstacle(id=f"B{k}", center_m=((i + 0.5) * 10, (j + 0.5) * 10), radius_m=1.0, safe_radius_m=1.0,
                    influence_m=70.0, threat_weight=1.0)
           for k, (i, j) in enumerate([(2, 5), (1, 7), (0, 3)])]
    grid = build_grid(area, obs)
    assert grid.blocked.sum() == 3                      # exactly the three obstacle cells
    plain = plan(grid, (15.0, 15.0), (55.0, 85.0), "plain", 0.5)
    paper = plan(grid, (15.0, 15.0), (55.0, 85.0), "paper", 0.5)
    assert paper.length_m <= plain.length_m + 10.0      # within one cell of the shortest
    assert paper.expanded > plain.expanded
    assert paper.threat_cost < plain.threat_cost


def test_replan_from_current_position_with_popup(paper_mission):
    """Re-planning is the ordinary call: another start, another obstacle set."""
    first = plan_leader_path(paper_mission)
    here = first.fitted.path.position(first.fitted.path.u_at(60.0))
    again = plan_leader_path(paper_mission, start_m=here, obstacles=paper_mission.obstacles_known_at(1e9))
    np.testing.assert_allclose(again.route.path_m[0], here)
    popup = paper_mission.popup_obstacles[0]
    _, pts = again.fitted.path.sample(0.25)
    assert np.linalg.norm(pts - popup.center_m, axis=1).min() >= popup.safe_radius_m
    assert again.collision_free


def test_start_blocked_goal_blocked_and_unreachable():
    area = Area(size_m=(50.0, 50.0), cells=(10, 10))
    grid = build_grid(area, [Obstacle(id="O", center_m=(25.0, 25.0), radius_m=5.0, safe_radius_m=5.0, influence_m=10.0,
                                      threat_weight=1.0)])
    with pytest.raises(PlanningError, match=r"^start \(25.0, 25.0\) m is inside"):
        plan(grid, (25.0, 25.0), (2.0, 2.0))
    with pytest.raises(PlanningError, match=r"^goal \(24.0, 26.0\) m is inside"):
        plan(grid, (2.0, 2.0), (24.0, 26.0))
    with pytest.raises(PlanningError, match="outside the planning area"):
        plan(grid, (2.0, 2.0), (60.0, 2.0))
    wall = [Obstacle(id=f"W{k}", center_m=(25.0, 2.5 + 5 * k), radius_m=1.0, safe_radius_m=1.0, influence_m=5.0,
                     threat_weight=1.0) for k in range(10)]
    with pytest.raises(PlanningError, match="unreachable"):
        plan(build_grid(area, wall), (2.0, 2.0), (48.0, 48.0))


def test_repair_that_cannot_converge_is_a_clear_error():
    """A corner's overshoot cuts an obstacle beside a clear polyline: without iterations the
    curve stays inside (an error), with them Fig. 5 repairs it."""
    poly = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0]])
    from gcs.planning.grid import ObstacleArrays, densify

    obs = ObstacleArrays.circles(np.array([[15.0, -3.5]]), np.array([2.0]), np.array([10.0]), np.array([1.0]))
    assert clearance(densify(poly, 0.05), obs).min() > 1.0
    with pytest.raises(PlanningError, match=r"Hermite repair did not converge after 0 iterations.*safe radius"):
        fit_route(poly, obs, None, max_iterations=0, reduce=False)
    fitted = fit_route(poly, obs, None, max_iterations=50, reduce=False)
    assert fitted.repairs >= 1 and fitted.collision_free


def test_turn_limit_that_cannot_be_met_is_a_clear_error():
    """A 4 m hairpin round an obstacle between its legs: no chord is clear and no curve
    through the points turns at 5 m."""
    from gcs.planning.grid import ObstacleArrays

    poly = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 4.0], [0.0, 4.0]])
    wall = ObstacleArrays.circles(np.array([[5.0, 2.0]]), np.array([1.0]), np.array([3.0]), np.array([1.0]))
    assert clearance(poly, wall).min() > 0
    with pytest.raises(PlanningError, match="tighter than 5.00 m"):
        fit_route(poly, wall, 5.0, max_iterations=20, reduce=False)


def test_turn_kink_is_dropped_where_the_chord_is_clear():
    from gcs.planning.grid import ObstacleArrays

    empty = ObstacleArrays.circles(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0))
    poly = np.array([[0.0, 0.0], [40.0, 0.0], [41.0, 1.0], [41.0, 40.0]])   # a 1 m kink in a long corner
    fitted = fit_route(poly, empty, 5.0, reduce=False)
    assert fitted.min_turn_radius_m >= 5.0 and fitted.repairs >= 1
    np.testing.assert_allclose(fitted.knots_m[[0, -1]], poly[[0, -1]])


def test_a_replan_joins_without_a_kink_wherever_the_leader_stands(paper_mission):
    """P1 pops up with the leader anywhere in the 3 m of its first path where it is at 20 s
    in sim (about 87 m along it; in flight where it is then varies): the spliced
    path runs within 10 degrees of its course at the join for the 15 m after it. The new
    route starts at the join's grid cell; its first knot, where that cell's staircase
    turns 4 m on, had turned the path 25 degrees there for some of these places (the leader
    0.2 m further on), and a follower 20 m out swung 7 m in half a second."""
    from gcs.planning.replan import JOIN_AHEAD_M, KEEP_BEHIND_M, replan_from

    current = plan_leader_path(paper_mission).fitted.path
    known = paper_mission.obstacles_known_at(1e9)
    worst = []
    for s in np.arange(85.5, 88.5, 0.25):
        here = current.position(current.u_at(s))
        _, path = replan_from(paper_mission, current, here, known)
        u_join = path.u_at(KEEP_BEHIND_M + JOIN_AHEAD_M)       # the spliced path starts KEEP_BEHIND_M back
        u = np.linspace(float(u_join), float(path.u_at(float(path.arc_length(u_join)) + 15.0)), 60)
        tan = path.tangent(u)
        worst.append(np.degrees(np.arccos(np.clip(tan @ tan[0], -1.0, 1.0))).max())
    assert max(worst) < 10.0, np.round(worst, 1).tolist()
