"""The leader's global planner: grid and threat map, threat-aware A*, Hermite path."""

from gcs.planning.astar import MODES, Route, plan, threat_cost
from gcs.planning.grid import Grid, ObstacleArrays, build_grid, threat

__all__ = ["MODES", "Route", "plan", "threat_cost", "Grid", "ObstacleArrays", "build_grid", "threat"]

from gcs.planning.hermite import HermitePath, PathParams  # noqa: E402
from gcs.planning.leader import LeaderPlan, plan_leader_path  # noqa: E402
from gcs.planning.repair import FittedPath, fit_route  # noqa: E402

__all__ += ["HermitePath", "PathParams", "LeaderPlan", "plan_leader_path", "FittedPath", "fit_route"]
