"""Shapes of the static world: every static obstacle has a *core*, a point (a circle's
centre) or a simple polygon (docs/zones.md), and is the set of points within its safe
radius of that core. Every layer measures an obstacle by the signed distance to its core
(negative inside a polygon), so a circle and a polygon are one kind of thing to the
planner, the follower paths, the controller, the monitor and the metrics.

Cores as arrays: vert_m (V, 2) every core's vertices one after another, first (k + 1,)
int where core j's vertices are vert_m[first[j]:first[j + 1]] (one vertex: a point).
Coordinates are the mission's NED (north, east), metres. Pure numpy.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

CHUNK_POINTS = 4096      # points per block when measuring, so (points x edges) stays small


def cores(shapes: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(vert_m (V, 2), first (k + 1,)) from k cores, each (v, 2): one vertex is a point."""
    vert = np.concatenate([np.asarray(s, float).reshape(-1, 2) for s in shapes]) if shapes else np.zeros((0, 2))
    first = np.concatenate([[0], np.cumsum([len(np.asarray(s).reshape(-1, 2)) for s in shapes])]).astype(np.int64)
    return np.ascontiguousarray(vert), first


def _edges(vert: np.ndarray, first: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every core's edges (E = V): vertex i to the next of its own core, wrapping; a point
    core's one edge is degenerate (a to a), whose distance is the point's."""
    nxt = np.arange(1, len(vert) + 1)
    nxt[first[1:] - 1] = first[:-1]
    return vert, vert[nxt]


def _measure(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For points p (N, 2) and edges a -> b (E, 2): distance (N, E), nearest points
    (N, E, 2), and whether a ray from p towards +north crosses the edge (N, E): the
    crossing-number test for inside."""
    ab = b - a
    ll = np.sum(ab * ab, axis=1)
    ap = p[:, None, :] - a[None]
    t = np.clip(np.sum(ap * ab[None], axis=2) / np.where(ll > 0, ll, 1.0), 0.0, 1.0)
    q = a[None] + t[..., None] * ab[None]
    dist = np.linalg.norm(p[:, None, :] - q, axis=2)
    straddle = (a[None, :, 1] > p[:, None, 1]) != (b[None, :, 1] > p[:, None, 1])
    dy = np.where(ab[:, 1] != 0, ab[:, 1], 1.0)
    x_at = a[None, :, 0] + (p[:, None, 1] - a[None, :, 1]) * ab[None, :, 0] / dy[None]
    return dist, q, straddle & (p[:, None, 0] < x_at)


def signed_distance(points_m: np.ndarray, vert_m: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Signed distance (..., k) from points (..., 2) to each core: to a point core its
    distance, to a polygon the distance to the nearest point of its boundary, negative
    inside."""
    p = np.asarray(points_m, float)
    k = len(first) - 1
    flat = p.reshape(-1, 2)
    out = np.empty((len(flat), k))
    if k == 0:
        return out.reshape(p.shape[:-1] + (0,))
    a, b = _edges(vert_m, first)
    for s in range(0, len(flat), CHUNK_POINTS):
        dist, _, cross = _measure(flat[s:s + CHUNK_POINTS], a, b)
        d = np.minimum.reduceat(dist, first[:-1], axis=1)
        odd = np.add.reduceat(cross.astype(np.int64), first[:-1], axis=1) % 2 == 1
        out[s:s + CHUNK_POINTS] = np.where(odd, -d, d)
    return out.reshape(p.shape[:-1] + (k,))


def arc_lengths(points_m: np.ndarray) -> np.ndarray:
    """(..., N) the arc length along each polyline (..., N, 2) from its first point, m."""
    seg = np.linalg.norm(np.diff(np.asarray(points_m, float), axis=-2), axis=-1)
    return np.concatenate([np.zeros(seg.shape[:-1] + (1,)), np.cumsum(seg, axis=-1)], axis=-1)


def nearest(points_m: np.ndarray, vert_m: np.ndarray, first: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The nearest point of each core (n, k, 2) to points (n, 2), and the signed distance
    (n, k) as signed_distance."""
    p = np.asarray(points_m, float).reshape(-1, 2)
    k = len(first) - 1
    q_out, d_out = np.zeros((len(p), k, 2)), np.zeros((len(p), k))
    if k == 0 or len(p) == 0:
        return q_out, d_out
    a, b = _edges(vert_m, first)
    dist, q, cross = _measure(p, a, b)
    rows = np.arange(len(p))
    for j in range(k):                        # a loop over obstacles, not points
        s, e = first[j], first[j + 1]
        m = s + np.argmin(dist[:, s:e], axis=1)
        q_out[:, j] = q[rows, m]
        odd = cross[:, s:e].sum(axis=1) % 2 == 1
        d_out[:, j] = np.where(odd, -dist[rows, m], dist[rows, m])
    return q_out, d_out


# a polygon seen from a point as a circle (the controller's view, gcs.control._kernel.static_seen):
VIRTUAL_MIN_M = 1.0      # a polygon's virtual centre stays this far from the point it is seen from
DIRECTION_FLOOR_M = 1e-12   # under the distance a point's way out of a polygon is divided by (on the boundary: none)


def distance_to(points_m: np.ndarray, core_m: np.ndarray) -> np.ndarray:
    """(...) signed distance from points (..., 2) to one core (v, 2) (signed_distance)."""
    return signed_distance(points_m, *cores([core_m]))[..., 0]


def outline(core_m: np.ndarray, distance_m: float, step_m: float = 0.5) -> np.ndarray:
    """(p, 2) the closed line at distance_m from a core (v, 2): a circle's rim, or the
    outline of a polygon grown by distance_m (rounded at convex corners), as drawn on
    maps; traced on a step_m grid (contourpy), so within step_m of the exact line."""
    core = np.asarray(core_m, float).reshape(-1, 2)
    if len(core) == 1 or distance_m <= 0.0:
        if len(core) > 1:
            return core.copy()
        th = np.linspace(0.0, 2 * np.pi, 48, endpoint=False)
        return core[0] + distance_m * np.column_stack([np.cos(th), np.sin(th)])
    import contourpy

    lo, hi = core.min(axis=0) - distance_m - 2 * step_m, core.max(axis=0) + distance_m + 2 * step_m
    x, y = np.arange(lo[0], hi[0] + step_m, step_m), np.arange(lo[1], hi[1] + step_m, step_m)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    z = distance_to(np.stack([gx, gy], axis=-1), core)
    lines = contourpy.contour_generator(gy, gx, z).lines(distance_m)      # x = east, y = north in contourpy
    ring = np.asarray(max(lines, key=lambda r: len(np.asarray(r))))
    return np.ascontiguousarray(ring[:, ::-1][:-1] if np.allclose(ring[0], ring[-1]) else ring[:, ::-1])


def inside(points_m: np.ndarray, polygon_m: np.ndarray) -> np.ndarray:
    """(...) bool: points (..., 2) inside the polygon (v, 2), by the crossing number."""
    vert, first = cores([polygon_m])
    return signed_distance(points_m, vert, first)[..., 0] < 0.0


def self_crossing(polygon_m: np.ndarray) -> tuple[int, int] | None:
    """The first pair of edges (i, j) of a polygon (v, 2) that cross or touch, edge i
    from vertex i to i + 1; None when the polygon is simple. O(v^2), for validation."""
    p = np.asarray(polygon_m, float)
    v = len(p)
    a, b = p, np.roll(p, -1, axis=0)
    for i in range(v):
        for j in range(i + 1, v):
            if j == i + 1 or (i == 0 and j == v - 1):
                continue                         # neighbours share a vertex
            if _segments_meet(a[i], b[i], a[j], b[j]):
                return i, j
    return None


def _segments_meet(p1, p2, p3, p4) -> bool:
    def orient(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2, d3, d4 = orient(p3, p4, p1), orient(p3, p4, p2), orient(p1, p2, p3), orient(p1, p2, p4)
    if d1 * d2 < 0 and d3 * d4 < 0:            # a proper crossing
        return True

    def on(a, b, c):                             # c on segment a-b, collinear
        return min(a[0], b[0]) - 1e-12 <= c[0] <= max(a[0], b[0]) + 1e-12 and \
            min(a[1], b[1]) - 1e-12 <= c[1] <= max(a[1], b[1]) + 1e-12

    eps = 1e-12
    return ((abs(d1) < eps and on(p3, p4, p1)) or (abs(d2) < eps and on(p3, p4, p2))
            or (abs(d3) < eps and on(p1, p2, p3)) or (abs(d4) < eps and on(p1, p2, p4)))


def convex_hull(points_m: np.ndarray) -> np.ndarray:
    """(h, 2) the convex hull of points (v, 2), counter-clockwise (Andrew's monotone chain)."""
    p = sorted(map(tuple, np.asarray(points_m, float)))
    if len(p) < 3:
        return np.array(p)

    def half(seq: list) -> list:
        out: list = []
        for q in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (q[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (q[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(q)
        return out

    lower, upper = half(p), half(p[::-1])
    return np.array(lower[:-1] + upper[:-1])


def area_m2(polygon_m: np.ndarray) -> float:
    """The polygon's area (shoelace), m^2, positive whatever its winding."""
    p = np.asarray(polygon_m, float)
    x, y = p[:, 0], p[:, 1]
    return float(abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) / 2.0)


def circle_polygon(centre_m: Sequence[float], radius_m: float, sides: int = 32) -> np.ndarray:
    """(sides, 2) the regular polygon inscribed in a circle: inside it everywhere, so an
    inclusion circle taken as this polygon is never looser than the circle."""
    th = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    return np.asarray(centre_m, float) + radius_m * np.column_stack([np.cos(th), np.sin(th)])
