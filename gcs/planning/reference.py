"""The A* of gcs.planning._kernel in plain Python: the algorithm as the paper describes it
(Fig. 3: open list, closed list, parent links), for reading and for cross-checking the
compiled core in tests. About two orders of magnitude slower; never used in flight.
"""

from __future__ import annotations

import heapq
import math

import numpy as np


def search(blocked: np.ndarray, threat: np.ndarray, start: np.ndarray, goal: np.ndarray, cell_m: float, h_weight: float,
           h_threat: float, g_threat: float, kind: int, diag_step: float = math.sqrt(2)) -> tuple[dict, int, bool]:
    """Same arguments and result as _kernel.search, but its tree is a dict node -> parent node."""
    h, w = blocked.shape

    def heur(i, j):                              # eq. 5 (Manhattan), octile or Chebyshev distance
        di, dj = abs(i - goal[0]), abs(j - goal[1])
        base = {0: di + dj, 1: max(di, dj) + (math.sqrt(2) - 1) * min(di, dj), 2: max(di, dj)}[kind]
        return h_weight * cell_m * base + h_threat * threat[i, j]   # eq. 6 when h_threat > 0

    g = {tuple(start): 0.0}
    parent: dict[tuple, tuple | None] = {}
    closed = set()
    hs = heur(*start)
    open_heap = [(hs, hs, tuple(start))]
    expanded = 0
    while open_heap:
        _, _, node = heapq.heappop(open_heap)
        if node in closed:
            continue
        closed.add(node)
        expanded += 1
        if node == tuple(goal):
            return parent, expanded, True
        i, j = node
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                ni, nj = i + di, j + dj
                if (di == dj == 0) or not (0 <= ni < h and 0 <= nj < w) or blocked[ni, nj] or (ni, nj) in closed:
                    continue
                step = diag_step if di and dj else 1.0
                ng = g[node] + step * cell_m + g_threat * threat[ni, nj] * step
                if ng < g.get((ni, nj), math.inf):
                    g[(ni, nj)] = ng
                    parent[(ni, nj)] = node
                    hv = heur(ni, nj)
                    heapq.heappush(open_heap, (ng + hv, hv, (ni, nj)))
    return parent, expanded, False
