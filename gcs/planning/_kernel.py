"""The compiled A* search core (numba, cached on disk), shared by every planner mode.

f(n) = g(n) + h_weight * H(n) + h_threat * T(n)      H: octile or Manhattan, metres
g(n') = g(n) + step_m + g_threat * T(n') * step_cells

plain: h_weight 1, octile, no threat.  paper (eq. 6): h_weight m_a, Manhattan,
h_threat 1 - m_a.  cost (NOTES 3): octile, g_threat 1 - m_a.  gcs.planning.reference
is the same search in plain Python, short enough to read against the paper.
"""

import numpy as np
from numba import njit

_DI = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
_DJ = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)
_SQRT2 = np.sqrt(2.0)
MANHATTAN, OCTILE, CHEBYSHEV = 0, 1, 2   # heuristic kinds (Chebyshev: benchmarks against
                                         # grids whose diagonal step costs 1, like pyastar2d)


@njit(cache=True, inline="always")
def _heur(i, j, gi, gj, kind):
    di = abs(i - gi)
    dj = abs(j - gj)
    if kind == OCTILE:
        return max(di, dj) + (_SQRT2 - 1.0) * min(di, dj)
    if kind == CHEBYSHEV:
        return max(di, dj)
    return di + dj


@njit(cache=True, inline="always")
def _less(fa, ha, fb, hb):
    # Order by f, ties broken towards the smaller heuristic (deeper nodes first).
    return fa < fb or (fa == fb and ha < hb)


@njit(cache=True)
def search(blocked, threat, start, goal, cell_m, h_weight, h_threat, g_threat, kind, diag_step=_SQRT2):
    """A* on an (H, W) grid. Returns (parent (H*W,) int32, expanded count, found flag).

    blocked: (H, W) bool; threat: (H, W) float64; start, goal: (i, j) cells; kind: the
    heuristic; diag_step: a diagonal step's length in cells.
    """
    h, w = blocked.shape
    n = h * w
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int32)
    closed = np.zeros(n, dtype=np.bool_)
    cap = 4096
    hf = np.empty(cap)       # heap of (f, h, node), with lazy deletion of stale entries
    hh = np.empty(cap)
    hn = np.empty(cap, dtype=np.int32)
    size = 0
    gi, gj = goal
    s = start[0] * w + start[1]
    goal_node = gi * w + gj
    g[s] = 0.0
    h0 = h_weight * cell_m * _heur(start[0], start[1], gi, gj, kind) + h_threat * threat[start[0], start[1]]
    hf[0], hh[0], hn[0] = h0, h0, s
    size = 1
    expanded = 0
    while size > 0:
        f0, node = hf[0], hn[0]
        size -= 1                                   # pop: move last to root, sift down
        if size > 0:
            lf, lh, ln = hf[size], hh[size], hn[size]
            k = 0
            while True:
                c = 2 * k + 1
                if c >= size:
                    break
                if c + 1 < size and _less(hf[c + 1], hh[c + 1], hf[c], hh[c]):
                    c += 1
                if not _less(hf[c], hh[c], lf, lh):
                    break
                hf[k], hh[k], hn[k] = hf[c], hh[c], hn[c]
                k = c
            hf[k], hh[k], hn[k] = lf, lh, ln
        if closed[node]:
            continue
        closed[node] = True
        expanded += 1
        if node == goal_node:
            return parent, expanded, True
        i, j = node // w, node % w
        for d in range(8):
            ni, nj = i + _DI[d], j + _DJ[d]
            if ni < 0 or nj < 0 or ni >= h or nj >= w or blocked[ni, nj]:
                continue
            m = ni * w + nj
            if closed[m]:
                continue
            step = diag_step if _DI[d] != 0 and _DJ[d] != 0 else 1.0
            ng = g[node] + step * cell_m + g_threat * threat[ni, nj] * step
            if ng < g[m]:
                g[m] = ng
                parent[m] = node
                hv = h_weight * cell_m * _heur(ni, nj, gi, gj, kind) + h_threat * threat[ni, nj]
                fv = ng + hv
                if size == cap:                     # grow the heap
                    cap *= 2
                    hf2, hh2, hn2 = np.empty(cap), np.empty(cap), np.empty(cap, dtype=np.int32)
                    hf2[:size], hh2[:size], hn2[:size] = hf[:size], hh[:size], hn[:size]
                    hf, hh, hn = hf2, hh2, hn2
                k = size                            # push: sift up
                size += 1
                while k > 0:
                    p = (k - 1) // 2
                    if not _less(fv, hv, hf[p], hh[p]):
                        break
                    hf[k], hh[k], hn[k] = hf[p], hh[p], hn[p]
                    k = p
                hf[k], hh[k], hn[k] = fv, hv, m
    return parent, expanded, False


@njit(cache=True)
def trace(parent, goal_node, w):
    """Walk parents back from the goal: (k, 2) int64 cells, start first."""
    count = 1
    node = goal_node
    while parent[node] >= 0:
        node = parent[node]
        count += 1
    out = np.empty((count, 2), dtype=np.int64)
    node = goal_node
    for k in range(count - 1, -1, -1):
        out[k, 0] = node // w
        out[k, 1] = node % w
        node = parent[node]
    return out
