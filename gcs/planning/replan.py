"""Re-planning in flight (section 2.2, docs/paper-reading.md §4): when an obstacle becomes known, the leader
plans again from where it is and the formation carries on along the new path.

The new route is planned from a join point a short way ahead on the current path and
spliced on there, so the path, and with it the leader's Serret-Frenet frame, turns
smoothly instead of jumping to the new route's first grid direction.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np

from gcs.errors import PlanningError
from gcs.mission import geometry
from gcs.planning.grid import clearance
from gcs.planning.hermite import HermitePath, PathParams
from gcs.planning.leader import LeaderPlan, plan_leader_path

if TYPE_CHECKING:
    from gcs.mission import Mission, Obstacle

JOIN_AHEAD_M = 10.0
KEEP_BEHIND_M = 30.0
JOIN_SETTLE_CELLS = 2.9       # the new route's knots this near the join (x the grid cell) are dropped first


def replan_from(mission: Mission, current: HermitePath, leader_pos_m: np.ndarray, obstacles: Iterable[Obstacle],
                join_ahead_m: float = JOIN_AHEAD_M,
                keep_behind_m: float = KEEP_BEHIND_M) -> tuple[LeaderPlan, HermitePath]:
    """(LeaderPlan, spliced HermitePath): the current path from keep_behind_m behind the
    leader (so followers that lag their slots still have a path under them) to
    join_ahead_m ahead of it, then the newly planned route. Falls back to the unspliced
    plan from the leader's position where the splice would not be clear.

    The new route's knots within JOIN_SETTLE_CELLS grid cells of the join are left out
    when the splice stays clear without them: the route starts from the join's grid cell,
    so its first knot is where that cell's staircase turns, up to two cells off the
    current line: on the paper mission's re-plan, with the leader 0.2 m further on, a knot
    4 m after the join turned the leader's path 25 degrees there, and UAV1, 20 m out,
    swung 7 m in half a second."""
    u0 = float(current.nearest(np.asarray(leader_pos_m, float)[None])[0])
    u_back = float(current.u_at(max(0.0, float(current.arc_length(u0)) - keep_behind_m)))
    u_join = float(current.point_ahead(u0, join_ahead_m))
    join = current.position(u_join)
    ahead = remaining_waypoints(mission, current, u_join)
    try:
        plan = plan_leader_path(mission, start_m=join, obstacles=obstacles, waypoints_m=ahead)
    except PlanningError:
        plan = plan_leader_path(mission, start_m=leader_pos_m, obstacles=obstacles,
                                waypoints_m=remaining_waypoints(mission, current, u0))
        return plan, plan.fitted.path
    new = plan.fitted.path.params
    inner = current.params.u[(current.params.u > u_back + 1e-6) & (current.params.u < u0 - 1e-6)]
    lead_u = np.unique(np.concatenate([[u_back], inner, [u0, 0.5 * (u0 + u_join), u_join]]))
    new_pts, new_tan = new.points_m[1:], new.derivs[1:] / np.linalg.norm(new.derivs[1:], axis=1, keepdims=True)
    settled = np.linalg.norm(new_pts - join, axis=1) >= JOIN_SETTLE_CELLS * mission.area.cell_m
    settled[-1] = True                            # the goal stays
    for keep_new in (settled, np.ones(len(new_pts), bool)):
        spliced = _splice(np.vstack([current.position(lead_u), new_pts[keep_new]]),
                          np.vstack([current.tangent(lead_u), new_tan[keep_new]]))
        _, samples = spliced.sample(0.25)
        if not plan.grid.obstacles.any or clearance(samples, plan.grid.obstacles).min() >= 0.0:
            return plan, spliced
    plan = plan_leader_path(mission, start_m=leader_pos_m, obstacles=obstacles,
                            waypoints_m=remaining_waypoints(mission, current, u0))
    return plan, plan.fitted.path


def remaining_waypoints(mission: Mission, current: HermitePath, u_from: float) -> list:
    """The route's waypoints still ahead of u_from on the current path (which passes
    through each, in order): a re-plan keeps them, and drops those behind."""
    if not mission.waypoints_m:
        return []
    u_w = current.nearest(np.asarray(mission.waypoints_m, float))
    return [w for w, u in zip(mission.waypoints_m, u_w, strict=True) if u > u_from + 1e-6]


def _splice(pts: np.ndarray, tan: np.ndarray) -> HermitePath:
    """A Hermite path through knots pts (k, 2) with unit tangents tan (k, 2), a knot that
    crowds the one before (within 1 m) left out."""
    keep = [0]
    for k in range(1, len(pts)):
        if np.linalg.norm(pts[k] - pts[keep[-1]]) > 1.0 or k == len(pts) - 1:
            keep.append(k)
    pts, tan = pts[keep], tan[keep]
    u = geometry.arc_lengths(pts)
    return HermitePath(PathParams(u, pts, tan))


__all__ = ["replan_from"]
