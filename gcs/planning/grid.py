"""Planning grid over the mission area: blocked cells and the threat map (docs/paper-reading.md §3).

Cell (i, j) covers north [i c, (i+1) c) and east [j c, (j+1) c), c the cell size in
metres; its centre is ((i + 1/2) c, (j + 1/2) c) in the mission NED frame.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gcs.errors import PlanningError
from gcs.mission import geometry

if TYPE_CHECKING:
    from gcs.mission import Area, Obstacle


@dataclass(frozen=True)
class ObstacleArrays:
    """Static obstacles as arrays, what the numeric code works on: each a core (a circle's
    centre or a polygon, gcs.mission.geometry) with a safe radius and an influence distance from
    it; and the geofence's inclusion polygons, if any (a point must be inside one)."""
    vert_m: np.ndarray         # (V, 2) NED north, east: the cores' vertices (gcs.mission.geometry.cores)
    first: np.ndarray          # (k + 1,) int: core j is vert_m[first[j]:first[j + 1]]
    safe_radius_m: np.ndarray  # (k,)
    influence_m: np.ndarray    # (k,)
    weight: np.ndarray         # (k,) omega_i
    fence_vert_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))   # (F, 2) inclusion polygons
    fence_first: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))

    @classmethod
    def of(cls, obstacles: Iterable[Obstacle], fence: Sequence = ()) -> ObstacleArrays:
        """From any iterable of gcs.mission.Obstacle, and the mission's fence_m."""
        obs = list(obstacles)
        vert, first = geometry.cores([o.core_m for o in obs])
        fv, ff = geometry.cores([np.asarray(f, float) for f in fence])
        return cls(vert, first, np.array([o.safe_radius_m for o in obs], float),
                   np.array([o.influence_m for o in obs], float),
                   np.array([o.threat_weight for o in obs], float), fv, ff)

    @classmethod
    def circles(cls, centre_m: np.ndarray, safe_radius_m: np.ndarray, influence_m: np.ndarray,
                weight: np.ndarray) -> ObstacleArrays:
        """Circular obstacles only: centres (k, 2), the rest (k,)."""
        vert, first = geometry.cores(list(np.asarray(centre_m, float).reshape(-1, 2)[:, None, :]))
        return cls(vert, first, np.asarray(safe_radius_m, float), np.asarray(influence_m, float),
                   np.asarray(weight, float))

    @property
    def any(self) -> bool:
        """Whether there is anything to keep clear of: an obstacle or a fence polygon."""
        return len(self.weight) > 0 or len(self.fence_first) > 1

    def distance(self, points_m: np.ndarray) -> np.ndarray:
        """(..., k) signed distance from points (..., 2) to every core (gcs.mission.geometry)."""
        return geometry.signed_distance(points_m, self.vert_m, self.first)

    def inside_fence(self, points_m: np.ndarray) -> np.ndarray:
        """(...) how far inside the fence each point (..., 2) is, m (negative: outside it;
        +inf when there is no fence polygon)."""
        p = np.asarray(points_m, float)
        if len(self.fence_first) < 2:
            return np.full(p.shape[:-1], np.inf)
        return np.max(-geometry.signed_distance(p, self.fence_vert_m, self.fence_first), axis=-1)


def threat(points_m: np.ndarray, obs: ObstacleArrays) -> np.ndarray:
    """T(x, y) = sum_i omega_i max(0, r_i,max - r_i) (eq. 6, clamped as docs/paper-reading.md §3),
    for (..., 2) points; r_i the distance to obstacle i's core (a polygon's boundary, 0 inside)."""
    r = np.maximum(obs.distance(points_m), 0.0)                          # (..., k)
    return np.sum(obs.weight * np.maximum(0.0, obs.influence_m - r), axis=-1)


def clearance(points_m: np.ndarray, obs: ObstacleArrays) -> np.ndarray:
    """Smallest distance beyond any safe radius, and inside the fence, (...) metres;
    negative means inside an obstacle's safe radius or outside the fence."""
    p = np.asarray(points_m, float)
    fence = obs.inside_fence(p)
    if len(obs.safe_radius_m) == 0:
        return fence
    return np.minimum(np.min(obs.distance(p) - obs.safe_radius_m, axis=-1), fence)


def densify(path_m: np.ndarray, step_m: float) -> np.ndarray:
    """Points along a (k, 2) polyline no further apart than step_m, vertices included."""
    path_m = np.asarray(path_m, float)
    seg = np.diff(path_m, axis=0)
    n = np.maximum(1, np.ceil(np.linalg.norm(seg, axis=1) / step_m).astype(int))
    t = np.concatenate([np.arange(k) / k for k in n])
    idx = np.repeat(np.arange(len(seg)), n)
    return np.vstack([path_m[idx] + t[:, None] * seg[idx], path_m[-1:]])


def threat_integral(path_m: np.ndarray, obs: ObstacleArrays, step_m: float) -> float:
    """Line integral of T along a (k, 2) polyline, midpoint rule on steps <= step_m (docs/paper-reading.md §3)."""
    if len(obs.weight) == 0 or len(path_m) < 2:
        return 0.0
    pts = densify(path_m, step_m)
    mid = 0.5 * (pts[1:] + pts[:-1])
    return float(np.sum(threat(mid, obs) * np.linalg.norm(np.diff(pts, axis=0), axis=1)))


@dataclass(frozen=True)
class Grid:
    """The rasterised world the search runs on."""
    shape: tuple[int, int]     # (cells north, cells east)
    cell_m: float
    blocked: np.ndarray        # (H, W) bool
    threat: np.ndarray         # (H, W) float, T at each cell centre
    obstacles: ObstacleArrays

    def centres_m(self, cells: np.ndarray) -> np.ndarray:
        """(k, 2) int cell indices -> (k, 2) NED centres in metres."""
        return (np.asarray(cells, float) + 0.5) * self.cell_m

    def cell_of(self, p_m: Sequence[float] | np.ndarray, what: str) -> tuple[int, int]:
        """The cell holding NED point p_m; `what` names the point in errors."""
        i, j = int(math.floor(p_m[0] / self.cell_m)), int(math.floor(p_m[1] / self.cell_m))
        i, j = min(max(i, 0), self.shape[0] - 1), min(max(j, 0), self.shape[1] - 1)
        if not (0 <= p_m[0] <= self.shape[0] * self.cell_m and 0 <= p_m[1] <= self.shape[1] * self.cell_m):
            raise PlanningError(f"{what} {_fmt(p_m)} is outside the planning area")
        return i, j


def build_grid(area: Area, obstacles: Iterable[Obstacle], fence: Sequence = ()) -> Grid:
    """Rasterise obstacles onto the area's grid.

    A cell is blocked when its centre lies within an obstacle's safe radius plus half a
    cell diagonal: then every straight step between two free neighbouring centres keeps
    outside the safe radius, so the grid polyline itself is collision-free (docs/paper-reading.md §3
    blocks the physical radius; we inflate to the safe radius for that guarantee).
    """
    obs = ObstacleArrays.of(obstacles, fence)
    h, w = area.cells
    c = area.cell_m
    ii, jj = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    centres = np.stack([(ii + 0.5) * c, (jj + 0.5) * c], axis=-1)
    t = threat(centres, obs) if len(obs.weight) else np.zeros((h, w))
    blocked = clearance(centres, obs) < c * math.sqrt(0.5)
    return Grid((h, w), c, blocked, t, obs)


def _fmt(p) -> str:
    return f"({p[0]:.1f}, {p[1]:.1f}) m"
