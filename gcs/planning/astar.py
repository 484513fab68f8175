"""Threat-aware A* (eq. 4-6, docs/paper-reading.md §3): three modes over one compiled search core.

plan(grid, start_m, goal_m, mode) is the one call, for the first plan and for every
re-plan from the leader's current position with an updated obstacle set alike.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcs.errors import PlanningError
from gcs.planning import _kernel
from gcs.planning.grid import Grid, ObstacleArrays, clearance, densify, threat_integral

MODES = ("plain", "paper", "cost")


@dataclass(frozen=True)
class SearchWeights:
    """The f = g + h_weight H + h_threat T, g += step + g_threat T step form of every mode."""
    h_weight: float
    h_threat: float
    g_threat: float
    heuristic: int             # _kernel.OCTILE or _kernel.MANHATTAN


def weights(mode: str, m_a: float) -> SearchWeights:
    if mode == "plain":    # traditional A*, admissible octile heuristic: the true shortest path
        return SearchWeights(1.0, 0.0, 0.0, _kernel.OCTILE)
    if mode == "paper":    # eq. 6 as printed: m_a * Manhattan (eq. 5) + (1 - m_a) * threat, heuristic only
        return SearchWeights(m_a, 1.0 - m_a, 0.0, _kernel.MANHATTAN)
    if mode == "cost":     # docs/paper-reading.md §3: threat in the step cost, admissible octile heuristic
        return SearchWeights(1.0, 0.0, 1.0 - m_a, _kernel.OCTILE)
    raise ValueError(f"unknown planner mode {mode!r} (expected one of {', '.join(MODES)})")


@dataclass(frozen=True)
class Route:
    """A planned grid route, scored by the one scoring function of docs/paper-reading.md §3."""
    mode: str
    cells: np.ndarray          # (k, 2) int grid cells, start first
    path_m: np.ndarray         # (k, 2) NED metres: exact start, cell centres, exact goal
    expanded: int              # cells closed by the search
    length_m: float
    threat_cost: float
    min_clearance_m: float     # smallest distance beyond any safe radius along the polyline
    time_ms: float

    @property
    def collision_free(self) -> bool:
        return self.min_clearance_m >= 0.0


def plan(grid: Grid, start_m: Sequence[float] | np.ndarray, goal_m: Sequence[float] | np.ndarray, mode: str = "paper",
         m_a: float = 0.5) -> Route:
    """Plan from start_m to goal_m (NED metres) on grid; raises PlanningError when impossible."""
    w = weights(mode, m_a)
    _ensure_loaded()
    t0 = time.perf_counter()
    s = grid.cell_of(start_m, "start")
    g = grid.cell_of(goal_m, "goal")
    for what, c, p in (("start", s, start_m), ("goal", g, goal_m)):
        if grid.blocked[c]:
            raise PlanningError(f"{what} ({p[0]:.1f}, {p[1]:.1f}) m is inside an obstacle's safe radius")
    tree, expanded, found = _kernel.search(grid.blocked, grid.threat, np.array(s, np.int64), np.array(g, np.int64),
                                             grid.cell_m, w.h_weight, w.h_threat, w.g_threat, w.heuristic)
    if not found:
        raise PlanningError(f"goal ({goal_m[0]:.1f}, {goal_m[1]:.1f}) m is unreachable from "
                            f"({start_m[0]:.1f}, {start_m[1]:.1f}) m: obstacles wall it off")
    cells = _kernel.trace(tree, np.array(g, np.int64), grid.shape[1])
    elapsed_ms = (time.perf_counter() - t0) * 1e3
    path = grid.centres_m(cells if len(cells) > 1 else np.repeat(cells, 2, axis=0))
    path[0], path[-1] = start_m, goal_m
    return Route(mode, cells, path, int(expanded), polyline_length(path),
                 threat_cost(path, grid.obstacles, grid.cell_m),
                 float(np.min(clearance(densify(path, grid.cell_m / 4), grid.obstacles), initial=np.inf)),
                 elapsed_ms)


def polyline_length(path_m: np.ndarray) -> float:
    return float(np.sum(np.linalg.norm(np.diff(path_m, axis=0), axis=1)))


def threat_cost(path_m: np.ndarray, obs: ObstacleArrays, cell_m: float) -> float:
    """docs/paper-reading.md §3: line integral of T along the polyline divided by the cell size, so that the
    score does not depend on the grid resolution; the one score of every mode."""
    return threat_integral(path_m, obs, cell_m / 8) / cell_m


_loaded = False


def _ensure_loaded() -> None:
    """Load the compiled core once, outside the timed search (numba's on-disk cache)."""
    global _loaded
    if not _loaded:
        warm_up()
        _loaded = True


def warm_up() -> None:
    """Load the compiled core (from numba's on-disk cache after the first run)."""
    _kernel.search(np.zeros((2, 2), bool), np.zeros((2, 2)), np.zeros(2, np.int64), np.ones(2, np.int64),
                   1.0, 1.0, 0.0, 0.0, _kernel.OCTILE)
    _kernel.trace(np.full(9, 64, np.uint8), np.zeros(2, np.int64), 1)


