"""Which vehicles are near each other: the pairs closer than a reach, from a KD-tree
(scipy's cKDTree), so the pairwise terms cost O(n log n) at fixed density instead of a
scan of all n (n - 1) / 2 pairs. `all_pairs_within` is the scan, kept as the oracle the
tests hold the tree to. Positions are the mission's NED (north, east), metres."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

TREE_FROM = 24          # below this many points the scan is cheaper than building a tree


def pairs_within(xy_m: np.ndarray, reach_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) int arrays, a < b, sorted by (a, b): every pair of the points xy_m (n, 2)
    strictly closer than reach_m."""
    xy = np.asarray(xy_m, float)
    if len(xy) < TREE_FROM:
        return all_pairs_within(xy, reach_m)
    ab = cKDTree(xy).query_pairs(reach_m, output_type="ndarray")        # (p, 2), a < b, d <= reach
    if len(ab) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    d = np.linalg.norm(xy[ab[:, 0]] - xy[ab[:, 1]], axis=1)
    ab = ab[d < reach_m]
    order = np.lexsort((ab[:, 1], ab[:, 0]))
    return ab[order, 0].astype(np.int64), ab[order, 1].astype(np.int64)


def all_pairs_within(xy_m: np.ndarray, reach_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The same by scanning every pair (the oracle, and the path for a few points)."""
    xy = np.asarray(xy_m, float)
    a, b = np.triu_indices(len(xy), 1)
    d = np.linalg.norm(xy[a] - xy[b], axis=1)
    keep = d < reach_m
    return a[keep].astype(np.int64), b[keep].astype(np.int64)
