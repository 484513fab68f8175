"""The formation level's pure functions (gcs.control.formation_level) on straight routes
built here: it waits for a crosser, sidesteps a head-on obstacle it cannot time, keeps
its sidesteps off static obstacles and inside the area, slows for a follower that lags,
and says when the formation has arrived."""

import numpy as np

from gcs.control import formation_level as fl
from gcs.mission import Obstacle
from gcs.planning.formation import follower_tables
from gcs.planning.grid import ObstacleArrays
from gcs.planning.hermite import HermitePath

OFFSETS = np.array([[0.0, 0.0], [0.0, -20.0], [0.0, 20.0]])          # the paper's line abreast
ROUTE = HermitePath.through(np.array([[20.0, 150.0], [270.0, 150.0]]))  # north, 250 m
TABLES = follower_tables(ROUTE, OFFSETS)
ACTIVE = np.ones(3, bool)
AREA = np.array([300.0, 300.0])
NO_STATIC = ObstacleArrays.circles(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0))


def _circles(centres, radii):
    return ObstacleArrays.circles(np.array(centres, float), np.array(radii, float), np.array(radii, float),
                                  np.ones(len(radii)))


def _level(start, vel, static=NO_STATIC, mode="sidestep"):
    moving = (np.array([start], float), np.array([vel], float), np.array([27.0]), np.array([40.0]))
    return fl.FormationLevel(mode, 5.0, 5.0, OFFSETS, 0, AREA, moving, static)


def _at_start():
    return TABLES.points_m[:, 0].copy(), np.zeros(3, int)


def _crosser():
    """Crossing the route from the west at 4 m/s, reaching the leader's nominal point at 24 s."""
    return (140.0, 150.0 - 96.0), (0.0, 4.0)


def test_no_obstacle_no_lag_flies_the_plans_pace():
    lvl = fl.FormationLevel("sidestep", 5.0, 5.0, OFFSETS, 0, AREA, (np.zeros((0, 2)),) * 2 + (np.zeros(0),) * 2,
                            NO_STATIC)
    pos, idx = _at_start()
    dec, new = lvl.update(0.0, pos, TABLES, idx, ACTIVE)
    assert dec.pace == 1.0 and dec.cleared and new is None


def test_a_crossing_is_timed_behind_and_the_field_reach_shrinks():
    lvl = _level(*_crosser())
    pos, idx = _at_start()
    dec, new = lvl.update(0.0, pos, TABLES, idx, ACTIVE)
    assert new is None and dec.cleared
    assert dec.pace < 1.0                                   # slower: the formation passes behind
    assert dec.reach_m[0] == 27.0 + fl.NEED_MARGIN_M - fl.REACH_INSIDE_M < 40.0
    # the predicted slots at the profile chosen keep the needed radius
    target, ok, margin = fl.timing(TABLES.points_m, TABLES.s_m, 0.0, fl.obstacle_track(0.0, *lvl_track(lvl)),
                                   lvl.r_need, ACTIVE, 1.0, 1.0, 5.0, lvl.a_ramp)
    assert ok and margin >= 0.0 and target < 1.0


def lvl_track(lvl):
    return lvl.moving_start, lvl.moving_vel


def test_a_head_on_obstacle_cannot_be_timed_and_the_formation_sidesteps_rigidly():
    lvl = _level((140.0 + 96.0, 150.0), (-4.0, 0.0))
    pos, idx = _at_start()
    _, ok, _ = fl.timing(TABLES.points_m, TABLES.s_m, 0.0, fl.obstacle_track(0.0, *lvl_track(lvl)), lvl.r_need,
                         ACTIVE, 1.0, 1.0, 5.0, lvl.a_ramp)
    assert not ok                                           # no pace clears it: it comes down the route
    dec, new = lvl.update(0.0, pos, TABLES, idx, ACTIVE)
    assert new is not None and dec.cleared and dec.shift_m is not None
    moved = new.points_m - TABLES.points_m
    assert np.allclose(moved, moved[0][None], atol=1e-9)    # every path by the same amount: rigid
    assert np.abs(moved[:, 0]).max() < 1e-9 and np.abs(moved[:, -1]).max() < 1e-9   # start and goal kept
    assert np.abs(dec.shift_m).max() >= 20.0 + 27.0 + fl.NEED_MARGIN_M - 20.0
    assert fl.describe(dec).startswith(f"{np.abs(dec.shift_m).max():.0f} m to the ")


def test_a_sidestep_keeps_off_static_obstacles_and_inside_the_area():
    prof = fl.sidestep(TABLES.s_m, 2.0, 120.0, 60.0)
    pts = fl.shifted(TABLES.points_m, TABLES.tangents[0], prof)
    assert fl.fits(pts, prof != 0.0, NO_STATIC, AREA, ACTIVE)
    east = pts[:, :, 1].max()
    block = _circles([[140.0, east]], [5.0])     # a static obstacle on the sidestepped path
    assert not fl.fits(pts, prof != 0.0, block, AREA, ACTIVE)
    assert not fl.fits(pts, prof != 0.0, NO_STATIC, np.array([300.0, east]), ACTIVE)
    # a polygon on it, and a fence that the sidestep would leave, block it too
    box = Obstacle(id="B", center_m=(140.0, east), radius_m=0.0, safe_radius_m=1.0, influence_m=5.0,
                   threat_weight=1.0, polygon_m=((135.0, east - 2), (145.0, east - 2), (145.0, east + 2),
                                                 (135.0, east + 2)))
    assert not fl.fits(pts, prof != 0.0, ObstacleArrays.of([box]), AREA, ACTIVE)
    fence = [((0.0, 0.0), (300.0, 0.0), (300.0, east - 5.0), (0.0, east - 5.0))]
    assert not fl.fits(pts, prof != 0.0, ObstacleArrays.of([], fence), AREA, ACTIVE)
    assert fl.fits(pts, prof != 0.0, ObstacleArrays.of([], [((0.0, 0.0), (300.0, 0.0), (300.0, 300.0),
                                                              (0.0, 300.0))]), AREA, ACTIVE)
    # with the right side blocked, the formation sidesteps left
    lvl = _level((140.0 + 96.0, 150.0), (-4.0, 0.0), static=_circles([[130.0, 225.0], [170.0, 225.0]],
                                                                     [12.0, 12.0]))
    pos, idx = _at_start()
    dec, new = lvl.update(0.0, pos, TABLES, idx, ACTIVE)
    assert new is not None and dec.shift_m.min() < 0.0 and dec.shift_m.max() <= 0.0


def test_the_slope_of_a_sidestep_is_limited():
    prof = fl.sidestep(TABLES.s_m, 2.0, 120.0, 40.0)
    slope = np.abs(np.diff(prof) / np.diff(TABLES.s_m)).max()
    assert slope <= fl.SHIFT_SLOPE + 1e-6 and prof.max() == 40.0


def test_the_leader_waits_for_a_follower_that_lags():
    pos, idx = _at_start()
    assert fl.lag_pace(pos, TABLES, idx, OFFSETS, 0, ACTIVE) == (1.0, True)
    behind = pos.copy()
    behind[1, 0] -= fl.LAG_STOP_M + 1.0                     # UAV behind its slot by more than the stop lag
    pace, in_shape = fl.lag_pace(behind, TABLES, idx, OFFSETS, 0, ACTIVE)
    assert pace == 0.0 and not in_shape
    behind[1, 0] = pos[1, 0] - 0.5 * (fl.LAG_FREE_M + fl.LAG_STOP_M)
    assert 0.0 < fl.lag_pace(behind, TABLES, idx, OFFSETS, 0, ACTIVE)[0] < 1.0
    # a lost follower (not active) does not hold the formation back
    assert fl.lag_pace(behind, TABLES, idx, OFFSETS, 0, np.array([True, False, True]))[0] == 1.0
    # and the pace flown ramps towards the lag's, no faster than RAMP_FRACTION a_max
    lvl = _level((0.0, 0.0), (0.0, 0.0001))
    lvl.moving_start = np.array([[-500.0, -500.0]])
    dec, _ = lvl.update(0.0, behind, TABLES, idx, ACTIVE)
    assert dec.pace == 1.0 - lvl.a_ramp * fl.UPDATE_S / 5.0


def test_the_formation_has_arrived_only_with_every_vehicle_settled_at_its_slot():
    ends = TABLES.points_m[:, -1]
    still = np.zeros((3, 2))
    assert fl.at_goal_slots(ends + 0.5, still, TABLES, ACTIVE, 0, OFFSETS)
    off = ends.copy()
    off[2, 1] += fl.ARRIVED_M + 0.5
    assert not fl.at_goal_slots(off, still, TABLES, ACTIVE, 0, OFFSETS)
    assert fl.at_goal_slots(off, still, TABLES, np.array([True, True, False]), 0, OFFSETS)
    assert not fl.at_goal_slots(ends, still + [1.0, 0.0], TABLES, ACTIVE, 0, OFFSETS)
    # the baseline's slots turn with its leader's held heading
    east = np.pi / 2
    turned = ends[0] + np.array([[0.0, 0.0], [20.0, 0.0], [-20.0, 0.0]])
    assert fl.at_goal_slots(turned, still, TABLES, ACTIVE, 0, OFFSETS, heading_rad=east)
    assert not fl.at_goal_slots(turned, still, TABLES, ACTIVE, 0, OFFSETS)


def test_off_flies_the_papers_avoidance_alone():
    lvl = _level(*_crosser(), mode="off")
    pos, idx = _at_start()
    dec, new = lvl.update(0.0, pos, TABLES, idx, ACTIVE)
    assert (dec.pace, new, float(dec.reach_m[0])) == (1.0, None, 40.0)
