"""Fit the Hermite curve to a grid route and repair the segments that break the rules
(Fig. 5, docs/paper-reading.md §4): where the curve enters an obstacle's safe radius or turns tighter
than v^2 / a_max, put back the next original grid point B and the midpoints D and E of
the original segments either side of it, refit, and repeat until the curve is clear.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcs.errors import PlanningError
from gcs.mission import geometry
from gcs.planning.grid import ObstacleArrays, clearance, densify, threat_integral
from gcs.planning.hermite import HermitePath, tangents_eq7, turning_points

_CHECK_STEP_M = 0.25
_MIN_KNOT_GAP_M = 0.5          # the repair never puts knots closer than this


@dataclass(frozen=True)
class FittedPath:
    path: HermitePath
    knots_m: np.ndarray          # (m+1, 2) the kept points the curve passes through
    repairs: int                 # Fig. 5 iterations that were needed
    min_clearance_m: float       # smallest distance beyond a safe radius along the curve
    min_turn_radius_m: float     # smallest radius of curvature along the curve

    @property
    def collision_free(self) -> bool:
        return self.min_clearance_m >= 0.0


def fit_route(path_m: np.ndarray, obstacles: ObstacleArrays, turn_radius_m: float | None,
              max_iterations: int = 200, reduce: bool = True, fixed: Sequence[int] | np.ndarray = (),
              fixed_tangents: np.ndarray | None = None) -> FittedPath:
    """Hermite fit of a (k, 2) collision-free grid polyline, repaired per Fig. 5.

    The knots are the polyline's turning points (docs/paper-reading.md §4); with `reduce`, a turning point
    is dropped where the straight chord that replaces it keeps clear of every safe radius
    and carries no more threat than the grid section (beyond the paper: the 8-connected
    staircase has 45-degree turns a cell apart, which no curve through them can fly at
    v^2 / a_max, and which the insertion repair can only sharpen). turn_radius_m None
    skips the turn limit. fixed: indices into path_m of vertices that stay knots (the
    route's waypoints: the curve passes through them); fixed_tangents (len(fixed), 2): the
    unit tangents the curve has there (NaN rows: eq. 7's). Raises PlanningError when the
    repair runs out of iterations or of points to put back.
    """
    poly = np.asarray(path_m, float)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(poly, axis=0), axis=1) > 1e-9])
    new_index = np.cumsum(keep) - 1
    poly = poly[keep]                              # repeated points carry no direction
    pinned = new_index[np.asarray(fixed, int)] if len(fixed) else np.zeros(0, int)
    given = np.full((len(pinned), 2), np.nan) if fixed_tangents is None else np.asarray(fixed_tangents, float)
    if len(poly) < 2:
        raise PlanningError(f"nothing to fly: start and goal coincide at ({poly[0, 0]:.1f}, {poly[0, 1]:.1f}) m")
    s_vert = geometry.arc_lengths(poly)
    knot_idx = np.union1d(turning_points(poly), np.unique(pinned))
    if reduce:
        knot_idx = _reduce(poly, knot_idx, obstacles, pinned)
    kept = list(s_vert[knot_idx])                 # knots as arc positions along the polyline
    pinned_s = set(s_vert[pinned].tolist())
    tangent_at = {float(s_vert[p]): t for p, t in zip(pinned, given, strict=True) if np.isfinite(t).all()}
    for it in range(max_iterations + 1):
        knots = _on_polyline(poly, s_vert, np.array(kept))
        tan = tangents_eq7(knots)
        for k, s_k in enumerate(kept):
            if s_k in tangent_at:
                tan[k] = tangent_at[s_k]
        curve = HermitePath.through(knots, tan)
        u = _check_params(curve)
        pts = curve.position(u)
        clear = clearance(pts, obstacles)
        radius = 1.0 / np.maximum(np.abs(curve.curvature(u)), 1e-12)
        bad = clear < 0.0
        if turn_radius_m is not None:
            bad |= radius < turn_radius_m
        if not bad.any():
            return FittedPath(curve, knots, it, float(clear.min(initial=np.inf)), float(radius.min()))
        first = int(np.argmax(bad))
        if it == max_iterations:
            break
        seg = int(np.clip(np.searchsorted(curve.params.u, u[first], side="right") - 1, 0, len(kept) - 2))
        # a turn fault: first drop the kink if the chord is clear (more knots only sharpen a
        # turn); an obstacle fault, or a kink that cannot go: Fig. 5, put points back
        done = clear[first] >= 0.0 and _drop_kink(kept, seg, u[first], curve.params.u, poly, s_vert, obstacles,
                                                   pinned_s)
        if not done:
            done = _put_back(kept, seg, s_vert, _polyline_position(poly, s_vert, pts[first]))
        if not done:
            break
    p = pts[first]
    why = (f"enters an obstacle's safe radius by {-clear[first]:.2f} m" if clear[first] < 0
           else f"turns with radius {radius[first]:.2f} m, tighter than {turn_radius_m:.2f} m")
    raise PlanningError(f"Hermite repair did not converge after {it} iterations: the curve near "
                        f"({p[0]:.1f}, {p[1]:.1f}) m {why}")


def _check_params(curve: HermitePath) -> np.ndarray:
    """Where the curve is checked: every _CHECK_STEP_M of arc, every knot, and every
    segment's quarter points, so that no short segment slips between the samples."""
    u_knots = curve.params.u
    quarter = (u_knots[:-1, None] + np.array([0.25, 0.5, 0.75])[None] * np.diff(u_knots)[:, None]).ravel()
    u, _ = curve.sample(_CHECK_STEP_M)
    return np.unique(np.concatenate([u, u_knots, quarter]))


def _reduce(poly: np.ndarray, idx: np.ndarray, obs: ObstacleArrays, pinned: np.ndarray) -> np.ndarray:
    """Greedy string pulling over the turning points: from each kept knot jump to the
    farthest later one whose chord is clear and no more threatening than the grid path,
    never past a pinned one (a waypoint)."""
    out = [int(idx[0])]
    a = 0
    is_pinned = np.isin(idx, pinned)
    while a < len(idx) - 1:
        b = a + 1
        stop = next((c for c in range(a + 1, len(idx)) if is_pinned[c]), len(idx) - 1)
        for c in range(stop, a + 1, -1):
            if _chord_ok(poly, int(idx[a]), int(idx[c]), obs):
                b = c
                break
        out.append(int(idx[b]))
        a = b
    return np.array(out)


def _chord_ok(poly: np.ndarray, i: int, j: int, obs: ObstacleArrays) -> bool:
    if obs.any and clearance(densify(poly[[i, j]], _CHECK_STEP_M), obs).min() < 0.0:
        return False
    return (threat_integral(poly[[i, j]], obs, _CHECK_STEP_M)
            <= threat_integral(poly[i:j + 1], obs, _CHECK_STEP_M) + 1e-9)


def _put_back(kept: list, seg: int, s_vert: np.ndarray, s_bad: float) -> bool:
    """Fig. 5: into knot segment `seg`, insert the next original vertex B after the fault
    and the midpoints D, E of the original segments either side of B. False if nothing
    new could be inserted."""
    a, b = kept[seg], kept[seg + 1]
    inside = np.flatnonzero((s_vert > a + 1e-9) & (s_vert < b - 1e-9))
    if len(inside):
        after = inside[s_vert[inside] >= s_bad]
        k = int(after[0]) if len(after) else int(inside[-1])
        new = [0.5 * (s_vert[k - 1] + s_vert[k]), s_vert[k], 0.5 * (s_vert[k] + s_vert[k + 1])]
    else:
        new = [0.5 * (a + b)]                     # between two original vertices: halve it
    new = [s for s in new if min(s - a, b - s) > _MIN_KNOT_GAP_M]
    if not new:
        return False
    kept[seg + 1:seg + 1] = sorted(new)
    return True


def _drop_kink(kept: list, seg: int, u_bad: float, u_knots: np.ndarray, poly: np.ndarray, s_vert: np.ndarray,
               obs: ObstacleArrays, pinned_s: set) -> bool:
    """Remove the inner knot nearest a tight turn when the chord between its neighbours is
    clear of every safe radius (the turn limit's repair; Fig. 5 covers obstacles); a
    pinned knot (a waypoint) stays."""
    order = sorted((seg, seg + 1), key=lambda k: abs(u_knots[k] - u_bad))
    for k in order:
        if 0 < k < len(kept) - 1 and kept[k] not in pinned_s:
            chord = _on_polyline(poly, s_vert, np.array([kept[k - 1], kept[k + 1]]))
            if not obs.any or clearance(densify(chord, _CHECK_STEP_M), obs).min() >= 0.0:
                del kept[k]
                return True
    return False


def _on_polyline(poly: np.ndarray, s_vert: np.ndarray, s: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(s, s_vert, poly[:, 0]), np.interp(s, s_vert, poly[:, 1])], axis=1)


def _polyline_position(poly: np.ndarray, s_vert: np.ndarray, q: np.ndarray) -> float:
    """Arc position on the polyline of its nearest point to q."""
    a, b = poly[:-1], poly[1:]
    seg = b - a
    t = np.clip(np.einsum("ij,ij->i", q - a, seg) / np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-12), 0, 1)
    d = np.linalg.norm(a + t[:, None] * seg - q, axis=1)
    k = int(np.argmin(d))
    return float(s_vert[k] + t[k] * (s_vert[k + 1] - s_vert[k]))
