"""The leader's route end to end: grid, A*, Hermite fit and repair (sections 2.1-2.2).

plan_leader_path is the ordinary call for the first plan and for every re-plan: give it
the position to plan from (the leader's current one in flight) and the obstacles known
now (gcs.mission.Mission.obstacles_known_at(t)); nothing else changes.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gcs.planning.astar import Route, plan
from gcs.planning.grid import Grid, build_grid
from gcs.planning.repair import FittedPath, fit_route

if TYPE_CHECKING:
    from gcs.mission import Mission, Obstacle


@dataclass(frozen=True)
class LeaderPlan:
    grid: Grid
    route: Route           # the grid route and its scores (Table 1)
    fitted: FittedPath     # the Hermite curve the formation flies

    @property
    def collision_free(self) -> bool:
        return self.route.collision_free and self.fitted.collision_free


def plan_leader_path(mission: Mission, start_m: Sequence[float] | np.ndarray | None = None,
                     obstacles: Iterable[Obstacle] | None = None, mode: str | None = None) -> LeaderPlan:
    """Plan the leader's path for `mission` from start_m (default: the mission's start)
    around `obstacles` (default: the static ones), in `mode` (default: the mission's)."""
    obstacles = mission.obstacles if obstacles is None else obstacles
    grid = build_grid(mission.area, obstacles)
    route = plan(grid, mission.start_m if start_m is None else tuple(start_m), mission.goal_m,
                 mode or mission.planner.mode, mission.planner.m_a)
    turn = mission.limits.turn_radius_m if mission.planner.check_turn_radius else None
    fitted = fit_route(route.path_m, grid.obstacles, turn, mission.planner.max_repair_iterations)
    return LeaderPlan(grid, route, fitted)
