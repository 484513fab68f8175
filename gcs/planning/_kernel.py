"""The compiled A* search core (numba, cached on disk), shared by every planner mode.

f(n) = g(n) + h_weight * H(n) + h_threat * T(n)      H: octile, Manhattan or Chebyshev
g(n') = g(n) + step_m + g_threat * T(n') * step_cells

plain: h_weight 1, octile, no threat.  paper (eq. 6): h_weight m_a, Manhattan,
h_threat 1 - m_a.  cost (NOTES 3): octile, g_threat 1 - m_a.  gcs.planning.reference
is the same search in plain Python, short enough to read against the paper.

For speed the grid is padded with a ring of blocked cells (no bounds checks), each
cell's blocked/closed/seen flags share one byte (g is never filled: it is read only
where seen), and a heap entry (f, h, node) is one row.
"""

import threading

import numpy as np
from numba import njit

_SQRT2 = np.sqrt(2.0)
MANHATTAN, OCTILE, CHEBYSHEV = 0, 1, 2   # heuristic kinds (Chebyshev: benchmarks against
                                         # grids whose diagonal step costs 1, like pyastar2d)
_FREE, _BLOCKED, _CLOSED, _SEEN = 0, 1, 2, 4    # cell flags, one byte a cell (_SEEN: g is valid)
_DI = np.array([-1, -1, -1, 0, 0, 1, 1, 1], dtype=np.int64)
_DJ = np.array([-1, 0, 1, -1, 1, -1, 0, 1], dtype=np.int64)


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


_work = threading.local()                       # per thread: the search's cell arrays, reused


def search(blocked, threat, start, goal, cell_m, h_weight, h_threat, g_threat, kind, diag_step=_SQRT2):
    """A* on an (H, W) grid. Returns (parent, expanded count, found flag); pass parent to
    trace() for the path. parent is indexed on the padded grid, valid only along the
    searched tree, and only until the next search() in the same thread: the cell arrays
    are kept from call to call (none needs clearing, so a search touches only the pages
    of the cells it reaches).

    blocked: (H, W) bool; threat: (H, W) float64; start, goal: (i, j) cells; kind: the
    heuristic; diag_step: a diagonal step's length in cells.
    """
    n = (blocked.shape[0] + 2) * (blocked.shape[1] + 2)
    ws = getattr(_work, "arrays", None)
    if ws is None or len(ws[0]) < n:
        ws = _work.arrays = (np.empty(n, np.uint8), np.empty(n), np.empty(n, np.int32), np.empty(n))
    return _search(blocked, threat, start, goal, cell_m, h_weight, h_threat, g_threat, kind, diag_step,
                   ws[0][:n], ws[1][:n], ws[2][:n], ws[3][:n])


@njit(cache=True, error_model="numpy")
def _search(blocked, threat, start, goal, cell_m, h_weight, h_threat, g_threat, kind, diag_step, state, g, par,
            tpad):
    h, w = blocked.shape
    pw = w + 2                                   # padded width
    state[:] = _BLOCKED
    state.reshape(h + 2, pw)[1:h + 1, 1:w + 1] = blocked       # True -> _BLOCKED (1), False -> _FREE (0)
    use_threat = h_threat != 0.0 or g_threat != 0.0
    if use_threat:                               # padding cells are never read (blocked)
        tpad.reshape(h + 2, pw)[1:h + 1, 1:w + 1] = threat
    # g is read only where _SEEN is set and par only along the tree: neither is cleared
    offs = _DI * pw + _DJ
    steps = np.where((_DI != 0) & (_DJ != 0), diag_step, 1.0)
    cap = 4096
    heap = np.empty((cap, 3))                    # rows (f, h, node), lazy deletion
    gi, gj = goal[0] + 1, goal[1] + 1
    s = (start[0] + 1) * pw + start[1] + 1
    goal_node = gi * pw + gj
    g[s] = 0.0
    state[s] |= _SEEN
    par[s] = -1
    h0 = h_weight * cell_m * _heur(start[0] + 1, start[1] + 1, gi, gj, kind)
    if use_threat:
        h0 += h_threat * tpad[s]
    heap[0, 0], heap[0, 1], heap[0, 2] = h0, h0, s
    size = 1
    expanded = 0
    found = False
    while size > 0:
        node = int(heap[0, 2])
        size -= 1                                # pop: move the last entry to the root, sift down
        if size > 0:
            lf, lh, ln = heap[size, 0], heap[size, 1], heap[size, 2]
            k = 0
            while True:
                c = 2 * k + 1
                if c >= size:
                    break
                if c + 1 < size and _less(heap[c + 1, 0], heap[c + 1, 1], heap[c, 0], heap[c, 1]):
                    c += 1
                if not _less(heap[c, 0], heap[c, 1], lf, lh):
                    break
                heap[k, 0], heap[k, 1], heap[k, 2] = heap[c, 0], heap[c, 1], heap[c, 2]
                k = c
            heap[k, 0], heap[k, 1], heap[k, 2] = lf, lh, ln
        if state[node] & _CLOSED:
            continue
        state[node] |= _CLOSED
        expanded += 1
        if node == goal_node:
            found = True
            break
        i, j = node // pw, node % pw
        gn = g[node]
        for d in range(8):
            m = node + offs[d]
            sm = state[m]
            if sm & (_BLOCKED | _CLOSED):        # blocked, padding or closed
                continue
            step = steps[d]
            ng = gn + step * cell_m
            if use_threat:
                ng += g_threat * tpad[m] * step
            if not (sm & _SEEN) or ng < g[m]:
                g[m] = ng
                state[m] = sm | _SEEN
                par[m] = node
                hv = h_weight * cell_m * _heur(i + _DI[d], j + _DJ[d], gi, gj, kind)
                if use_threat:
                    hv += h_threat * tpad[m]
                fv = ng + hv
                if size == cap:                  # grow the heap
                    cap *= 2
                    bigger = np.empty((cap, 3))
                    bigger[:size] = heap[:size]
                    heap = bigger
                k = size                         # push: sift up
                size += 1
                while k > 0:
                    p = (k - 1) // 2
                    if not _less(fv, hv, heap[p, 0], heap[p, 1]):
                        break
                    heap[k, 0], heap[k, 1], heap[k, 2] = heap[p, 0], heap[p, 1], heap[p, 2]
                    k = p
                heap[k, 0], heap[k, 1], heap[k, 2] = fv, hv, m
    return par, expanded, found


@njit(cache=True)
def trace(parent, goal, w):
    """Walk parents back from goal (i, j) on a grid of width w: (k, 2) int64 cells, start first."""
    pw = w + 2
    node = (goal[0] + 1) * pw + goal[1] + 1
    count = 1
    q = node
    while parent[q] >= 0:
        q = parent[q]
        count += 1
    out = np.empty((count, 2), dtype=np.int64)
    q = node
    for k in range(count - 1, -1, -1):
        out[k, 0] = q // pw - 1
        out[k, 1] = q % pw - 1
        q = parent[q]
    return out
