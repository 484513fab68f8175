"""The formation's shape in its planned paths: the rigid shift round static obstacles
(gcs.planning.shift) and the formation's smoothed frame (gcs.planning.formation)."""

import numpy as np
import pytest

from gcs.control._kernel import planned_offsets
from gcs.planning.formation import follower_tables, from_sf, normal_of
from gcs.planning.grid import ObstacleArrays, clearance
from gcs.planning.hermite import HermitePath
from gcs.planning.shift import SLOPE_MAX

LINE_ABREAST = np.array([[0.0, 0.0], [0.0, -20.0], [0.0, 20.0]])     # leader, left, right (SF, m)
STRAIGHT = HermitePath.through(np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]]))


def _circles(centres, safe_m=8.0):
    c = np.asarray(centres, float).reshape(-1, 2)
    return ObstacleArrays.circles(c, np.full(len(c), safe_m), np.full(len(c), 30.0), np.ones(len(c)))


def _shape_error_m(tables, offsets):
    """(N,) the largest distance, over vehicles, of each sample's slots from the mission's
    shape in the formation's frame (the leader's table tangent: the row whose offset is zero)."""
    lead = int(np.flatnonzero(~np.any(offsets != 0, axis=1))[0])
    out = np.empty(tables.n_samples)
    for k in range(tables.n_samples):
        tx, ty = tables.tangents[lead, k]
        rel = planned_offsets(np.ascontiguousarray(tables.points_m), k, lead, float(tx), float(ty))
        out[k] = np.linalg.norm(rel - offsets, axis=1).max()
    return out


@pytest.mark.parametrize("north_m, east_m", [(100.0, 20.0), (100.0, -23.0), (90.0, 6.0), (120.0, -15.0)])
def test_a_static_obstacle_on_a_slot_moves_the_whole_formation_and_keeps_its_shape(north_m, east_m):
    """An obstacle (safe radius 8 m) on or near a slot's line of a line abreast at 20 m
    spacing: the formation is moved across the route as one, so every path clears the safe
    radius plus the 2 m margin while every sample's slots stay the mission's shape to 1e-9
    the shift is zero at both ends and no steeper than SLOPE_MAX."""
    obs = _circles([[north_m, east_m]])
    t = follower_tables(STRAIGHT, LINE_ABREAST, obstacles=obs, margin_m=2.0)
    assert clearance(t.points_m, obs).min() >= 2.0 - 1e-6
    assert _shape_error_m(t, LINE_ABREAST).max() < 1e-9
    shift = (t.points_m[0] - STRAIGHT.position(STRAIGHT.u_at(t.s_m))) @ np.array([0.0, 1.0])
    assert abs(shift[0]) < 1e-9 and abs(shift[-1]) < 1e-9
    assert np.abs(np.diff(shift) / np.diff(t.s_m)).max() <= SLOPE_MAX + 1e-6
    # what the shift saves: without it, the blocked follower's path alone is moved (out of
    # the shape), or the leader's own path, which the follower repair never moves, stays in
    alone = follower_tables(STRAIGHT, LINE_ABREAST, obstacles=obs, margin_m=2.0, shift=False)
    assert _shape_error_m(alone, LINE_ABREAST).max() > 3.0 or clearance(alone.points_m[0], obs).min() < 0.0


def test_an_obstacle_between_two_slots_is_threaded_not_skirted():
    """An obstacle 10 m left of the leader's line, between the leader and its left
    follower (20 m apart, each 10 m from it: 2 m outside safe radius plus margin): the
    smallest clear shift is none, and the formation passes with the obstacle inside it."""
    obs = _circles([[100.0, -10.0]])
    t = follower_tables(STRAIGHT, LINE_ABREAST, obstacles=obs, margin_m=0.0)
    shift = t.points_m[0, :, 1]
    assert np.abs(shift).max() < 1.0
    assert clearance(t.points_m, obs).min() >= 0.0


def test_where_no_shift_clears_the_paths_are_still_moved_out_one_by_one():
    """A wall of obstacles across the whole route but for the leader's own line: no shift of
    the 40 m line abreast clears it, and the per-path repair still keeps every path outside
    every safe radius plus margin."""
    obs = _circles([[100.0, e] for e in (-60.0, -40.0, -20.0, 20.0, 40.0, 60.0)], safe_m=6.0)
    t = follower_tables(STRAIGHT, LINE_ABREAST, obstacles=obs, margin_m=2.0, area_m=np.array([200.0, 200.0]))
    assert clearance(t.points_m[1:], obs).min() >= 2.0 - 1e-6


def _corner(turn_deg: float, leg_m: float = 120.0, near_m: float = 10.0) -> HermitePath:
    """A route with one sharp corner (knots near_m either side of it) turning turn_deg right."""
    a = np.radians(turn_deg)
    c, d = np.array([leg_m, 0.0]), np.array([np.cos(a), np.sin(a)])
    return HermitePath.through(np.array([[0.0, 0.0], [leg_m - near_m, 0.0], c, c + near_m * d, c + leg_m * d]))


@pytest.mark.parametrize("turn_deg", [60.0, 90.0])
def test_the_smoothed_frame_turns_the_formation_without_a_fold(turn_deg):
    """A sharp corner of the route folds the inside follower's offset path in eq. 13's
    frame (the route's own tangent): its bridge leaves the shape by over 5 m and the outside
    follower must fly over 4 times the leader's speed. In the frame smoothed over two
    half-widths no sample folds, the slots stay the mission's shape in that frame to 1e-9,
    and no path is more than 1.35 times as long per metre as the leader's. (At 120
    degrees the smoothed frame folds too, and the bridge is what is left.)"""
    route = _corner(turn_deg)
    paper = follower_tables(route, LINE_ABREAST, frame_smoothing=0.0)
    smooth = follower_tables(route, LINE_ABREAST, frame_smoothing=2.0)
    assert paper.folded.any()
    assert _shape_error_m(paper, LINE_ABREAST).max() > 5.0
    assert paper.rate.max() > 4.0
    assert not smooth.folded.any()
    assert _shape_error_m(smooth, LINE_ABREAST).max() < 1e-9
    assert smooth.rate.max() < 1.35


def test_the_smoothed_frame_is_the_routes_on_a_straight_line():
    """On a straight route the smoothed frame is the route's tangent, and the paths are
    eq. 13's offsets exactly."""
    t = follower_tables(STRAIGHT, LINE_ABREAST, frame_smoothing=2.0)
    p0 = STRAIGHT.position(STRAIGHT.u_at(t.s_m))
    tan = STRAIGHT.tangent(STRAIGHT.u_at(t.s_m))
    want = p0[None] + from_sf(LINE_ABREAST[:, None, :], tan[None])
    assert np.abs(t.points_m - want).max() < 1e-9
    assert np.abs(t.tangents[0] - tan).max() < 1e-12
    assert np.abs(normal_of(t.tangents[0]) - np.array([0.0, 1.0])).max() < 1e-9


def test_a_replan_keeps_the_shift_the_formation_flies_and_the_sidestep_under_way():
    """The paper mission's formation sidestepped 15 m to the right of its route (as the
    formation level sidesteps a moving obstacle) when P1 becomes known: the re-planned
    paths start where the formation is (its leader's new path passes within 0.5 m of it,
    and every slot there is within 0.5 m of the mission's shape), and keep the sidestep 20 m
    ahead. Planned
    from the leader's position alone, as before, the new paths ran back on the route, 15 m
    from the leader."""
    from gcs import api
    from gcs.control.formation_level import shifted, sidestep
    from gcs.planning.formation import plan_tables, replan_tables

    m = api.load_mission("paper")
    tables = plan_tables(m, m.offsets_sf_m)
    lead = m.leader_index
    prof = sidestep(tables.s_m, 30.0, 120.0, 15.0)
    held = tables.__class__(shifted(tables.points_m, tables.tangents[lead], prof), tables.tangents, tables.s_m,
                            tables.leader, tables.curves, tables.folded)
    k = int(np.searchsorted(held.s_m, 70.0))
    pos = held.points_m[lead, k]
    known = m.obstacles_known_at(25.0)

    def ahead(d):
        return np.interp(held.s_m[k] + d, held.s_m, prof)

    new = replan_tables(m, held.leader, pos, known, m.offsets_sf_m, held, ahead)
    j = int(np.argmin(np.linalg.norm(new.points_m[lead] - pos, axis=1)))
    assert np.linalg.norm(new.points_m[lead, j] - pos) < 0.5
    # within 0.5 m: this hand-made sidestep puts a follower near O1, whose per-path repair moves it 0.1 m
    assert _shape_error_m(new, m.offsets_sf_m[:, :2])[j] < 0.5
    route_20 = new.leader.position(new.leader.u_at(new.s_m[j] + 20.0))
    j20 = int(np.searchsorted(new.s_m, new.s_m[j] + 20.0))
    assert abs(float((new.points_m[lead, j20] - route_20) @ normal_of(new.tangents[lead, j20])) - 15.0) < 2.0
    before = replan_tables(m, held.leader, pos, known, m.offsets_sf_m)
    assert np.linalg.norm(before.points_m[lead] - pos, axis=1).min() > 10.0
