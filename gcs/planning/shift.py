"""The formation's rigid shift round static obstacles (beyond the paper; docs/avoidance.md §5).

The paper plans and repairs only the leader's path (eq. 4-6, Fig. 5), and the offset paths
of eq. 13 can run through an obstacle the leader skirts. Moving each such path out on its
own deforms the formation there (on the paper mission up to 9 m planned, 12 m flown). Here
every path is first translated by one amount delta(s) across the leader's route at each
sample of the shared parameter, so the shape stays the mission's: eq. 13's offsets in the
route's frame are unchanged, and so is eq. 15's error. An obstacle may pass between two
vehicles (a line abreast of 20 m spacing threads a 7 m safe radius). delta(s) is chosen by
dynamic programming over a grid of shifts: every slot outside every static safe radius plus
the margin (and BUFFER_M more where it can), inside the area and the fence, with the least
shift and the gentlest slope; it is zero at the goal's slots and at a plan's start. A
re-plan's paths keep the shift the formation flies behind and at the leader, and a
sidestep under way (gcs.control.formation_level) as the shift preferred ahead.
What no shift clears is left to the per-path repair (gcs.planning.formation)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gcs.planning.grid import clearance

if TYPE_CHECKING:
    from gcs.planning.grid import ObstacleArrays

STATION_M = 2.0           # the programme's stations along the leader's arc length
SHIFT_MAX_M = 40.0        # the widest shift tried, either side
SHIFT_STEP_M = 0.5        # and its grid
SLOPE_MAX = 0.5           # delta's steepest slope (m across per m along): a turn of at most 27 degrees
BUFFER_M = 2.0            # a slot this much further out than the margin is preferred (the vehicles lag)
AREA_MARGIN_M = 3.0       # a shifted slot stays this far inside the area (where its rigid slot was)
SMOOTH_M = 6.0            # the programme's ramps are rounded over this (kept only if no worse)
W_INSIDE = 1e4            # cost per m^2 per m of a slot inside the margin (or out of the area)
W_BUFFER = 10.0           # per m^2 per m inside the buffer
W_SHIFT = 0.01            # per m^2 per m of shift
W_SLOPE = 1.0             # per unit slope^2 per m


def lateral_shift(points_m: np.ndarray, route_normal: np.ndarray, s_m: np.ndarray, obstacles: ObstacleArrays,
                  margin_m: float, area_m: np.ndarray | None = None, pinned_m: np.ndarray | None = None,
                  prefer_m: np.ndarray | None = None) -> np.ndarray:
    """(N,) delta, m (> 0 to the right of the route), for the rigid paths points_m (n, N, 2)
    sampled on the leader's arc length s_m (N,), the route's unit normals to the right (N, 2)
    (gcs.planning.formation.normal_of of its tangents).
    pinned_m (N,): where finite, the shift the paths have there already (a re-plan's paths
    behind and at the leader, which the formation is flying); prefer_m (N,): the shift to
    keep where the obstacles allow (a sidestep under way, carried onto re-planned paths),
    zero by default. The shift starts at pinned_m[0] (or zero) and ends at zero."""
    n_samp = len(s_m)
    pinned = np.full(n_samp, np.nan) if pinned_m is None else np.asarray(pinned_m, float)
    prefer = np.zeros(n_samp) if prefer_m is None else np.asarray(prefer_m, float)
    if n_samp < 3 or not (obstacles.any or np.isfinite(pinned).any() or prefer.any()):
        return np.zeros(n_samp)
    every = max(1, int(round(STATION_M / max(s_m[1] - s_m[0], 1e-9))))
    st = np.unique(np.append(np.arange(0, n_samp, every), n_samp - 1))
    reach = max(SHIFT_MAX_M, float(np.nanmax(np.abs(np.concatenate([pinned, prefer, [0.0]])))) + 10.0)
    shifts = np.arange(-reach, reach + 1e-9, SHIFT_STEP_M)
    cost = _node_costs(points_m[:, st], route_normal[st], shifts, obstacles, margin_m, area_m, prefer[st])
    pin_st = pinned[st]
    held = np.isfinite(pin_st)
    cost[held] += W_INSIDE * (shifts[None, :] - pin_st[held, None]) ** 2
    start = float(pin_st[0]) if held[0] else 0.0
    delta_st = _programme(cost, s_m[st], shifts, start)
    delta = np.interp(s_m, s_m[st], delta_st)
    smooth = _rounded(delta, s_m)
    keep = np.isfinite(pinned)
    smooth[keep] = delta[keep]                    # where the formation already flies, as it is
    if _violation(points_m, route_normal, smooth, obstacles, margin_m) <= \
            _violation(points_m, route_normal, delta, obstacles, margin_m):
        return smooth
    return delta


def _node_costs(points_m: np.ndarray, nrm: np.ndarray, shifts: np.ndarray, obstacles: ObstacleArrays,
                margin_m: float, area_m: np.ndarray | None, prefer_m: np.ndarray) -> np.ndarray:
    """(S, D) the cost per metre of each shift (D,) at each station, for the stations'
    rigid slots points_m (n, S, 2), the route's normals there (S, 2) and the shift
    preferred at each (S,)."""
    slots = points_m[:, :, None, :] + shifts[None, None, :, None] * nrm[None, :, None, :]    # (n, S, D, 2)
    c = clearance(slots, obstacles) - margin_m                                             # (n, S, D)
    pen = W_INSIDE * np.maximum(-c, 0.0) ** 2 + W_BUFFER * np.maximum(BUFFER_M - c, 0.0) ** 2
    if area_m is not None:
        out = _outside(slots, area_m) - _outside(points_m, area_m)[:, :, None]            # only what the shift adds
        pen = pen + W_INSIDE * np.maximum(out, 0.0) ** 2
    total: np.ndarray = pen.sum(axis=0) + W_SHIFT * (shifts[None, :] - prefer_m[:, None]) ** 2
    return total


def _outside(p: np.ndarray, area_m: np.ndarray) -> np.ndarray:
    """(...) how far points (..., 2) are outside the area [0, area_m] shrunk by AREA_MARGIN_M."""
    lo, hi = AREA_MARGIN_M - p, p - (np.asarray(area_m, float) - AREA_MARGIN_M)
    out: np.ndarray = np.max(np.maximum(lo, hi), axis=-1)
    return np.maximum(out, 0.0)


def _programme(cost: np.ndarray, s_st: np.ndarray, shifts: np.ndarray, start_m: float = 0.0) -> np.ndarray:
    """(S,) the least-cost shift at each station: start_m at the first, zero at the last,
    |slope| <= SLOPE_MAX, sum over stations of (node cost + W_SLOPE slope^2) times the
    station's length."""
    n_st, n_sh = cost.shape
    zero = int(np.argmin(np.abs(shifts)))
    big = np.inf
    acc = np.full(n_sh, big)
    acc[int(np.argmin(np.abs(shifts - start_m)))] = 0.0
    back = np.zeros((n_st, n_sh), np.int64)
    for k in range(1, n_st):
        ds = max(float(s_st[k] - s_st[k - 1]), 1e-9)
        reach = int(np.floor(SLOPE_MAX * ds / SHIFT_STEP_M + 1e-9))
        best, arg = np.full(n_sh, big), np.zeros(n_sh, np.int64)
        for m in range(-reach, reach + 1):                    # from shift j - m to shift j
            src = np.full(n_sh, big)
            j = np.arange(n_sh)
            ok = (j - m >= 0) & (j - m < n_sh)
            src[ok] = acc[j[ok] - m] + W_SLOPE * (m * SHIFT_STEP_M / ds) ** 2 * ds
            better = src < best
            best[better], arg[better] = src[better], j[better] - m
        acc = best + cost[k] * ds
        back[k] = arg
    out = np.empty(n_st, np.int64)
    out[-1] = zero
    for k in range(n_st - 1, 0, -1):
        out[k - 1] = back[k, out[k]]
    delta: np.ndarray = shifts[out]
    return delta


def _rounded(delta: np.ndarray, s_m: np.ndarray) -> np.ndarray:
    """delta (N,) averaged over SMOOTH_M of arc length, its two ends kept."""
    w = max(1, int(round(SMOOTH_M / max(s_m[1] - s_m[0], 1e-9))))
    if w < 2 or len(delta) <= 2 * w:
        return delta
    k = np.ones(w) / w
    out: np.ndarray = np.convolve(np.pad(delta, (w // 2, w - 1 - w // 2), mode="edge"), k, mode="valid")
    out[0], out[-1] = delta[0], delta[-1]
    return out


def _violation(points_m: np.ndarray, nrm: np.ndarray, delta: np.ndarray, obstacles: ObstacleArrays,
               margin_m: float) -> float:
    """How far (m, summed squares) the shifted paths come inside the margin."""
    c = clearance(points_m + delta[None, :, None] * nrm[None], obstacles) - margin_m
    return float(np.sum(np.maximum(-c, 0.0) ** 2))
