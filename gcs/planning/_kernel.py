"""The compiled A* search core (numba, cached on disk), shared by every planner mode.

f(n) = g(n) + h_weight * H(n) + h_threat * T(n)      H: octile, Manhattan or Chebyshev
g(n') = g(n) + step_m + g_threat * T(n') * step_cells

plain: h_weight 1, octile, no threat.  paper (eq. 6): h_weight m_a, Manhattan,
h_threat 1 - m_a.  cost (docs/paper-reading.md §3): octile, g_threat 1 - m_a.  gcs.planning.reference
is the same search in plain Python, short enough to read against the paper.

For speed:
- the grid is padded with a ring of blocked cells (no bounds checks);
- a cell's flags and the step that reached it share one byte, the search tree (g is
  never cleared: it is read only where the cell has been seen);
- the open list is two-level (below): it pops exactly the entries, in exactly the
  (f, h) order, that one binary heap would, but its heap stays small, though eq. 6's
  half-weight heuristic keeps most of the grid open at once;
- no array is reallocated inside the search (numba would count references to it on
  every step): when the heap or the lists fill up, search() runs it again with twice
  the room, which it keeps for the thread.
"""

from __future__ import annotations

import threading

import numpy as np
from numba import njit

from gcs._jitcache import use_versioned_cache

use_versioned_cache("planning")          # before the first @njit: one cache folder for every kernel (gcs._jitcache)

_SQRT2 = np.sqrt(2.0)
MANHATTAN, OCTILE, CHEBYSHEV = 0, 1, 2   # heuristic kinds (Chebyshev: benchmarks against
                                         # grids whose diagonal step costs 1, like pyastar2d)
_FREE, _BLOCKED, _CLOSED, _SEEN, _ROOT = 0, 1, 2, 4, 64   # cell flags (_SEEN: g is valid)
_DIR_SHIFT = 3                                  # bits 3-5 of a cell's byte: the step d that reached it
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
    # Order by f, ties broken towards the smaller heuristic (deeper nodes first); without
    # branches, so the heap's child choice compiles to a select
    return (fa < fb) | ((fa == fb) & (ha < hb))


_work = threading.local()                       # per thread: the search's arrays, reused

# The open list: entries whose f lies in bucket `cur` or below (bucket = floor(f / width))
# are in a binary heap ordered by (f, h); later buckets are unsorted linked lists. When
# the heap empties, the next non-empty bucket is moved into it. Every heap entry has a
# smaller f than every listed one, so the heap's top is the open list's minimum: the
# order is exact, whatever the width. The width only sets the heap's size (eq. 6's f
# values come in long runs of exact ties, which the heap orders by h).
BUCKETS_PER_CELL = 128                          # bucket width: cell_m / 128
SPAN_CELLS = 4                                  # buckets for f up to 4 (H + W) cells' length ...
MAX_BUCKETS = 1 << 22                           # ... or this many; past them the last one (still exact)
MIN_ROWS = 1 << 12                              # first room of the heap and of the lists: at least
ROWS_PER_CELL = 1 / 16                          # this many, or this many a cell of the grid
_DONE, _HEAP_FULL, _LISTS_FULL = 0, 1, 2        # how _search ended


def search(blocked: np.ndarray, threat: np.ndarray, start: np.ndarray, goal: np.ndarray, cell_m: float, h_weight: float,
           h_threat: float, g_threat: float, kind: int, diag_step: float = _SQRT2) -> tuple[np.ndarray, int, bool]:
    """A* on an (H, W) grid. Returns (tree, expanded count, found flag); pass tree to
    trace() for the path. tree is indexed on the padded grid and valid only until the
    next search() in the same thread: the arrays are kept from call to call (none needs
    clearing, so a search touches only the pages of the cells it reaches).

    blocked: (H, W) bool; threat: (H, W) float64; start, goal: (i, j) cells; kind: the
    heuristic; diag_step: a diagonal step's length in cells.
    """
    h, w = blocked.shape
    n = (h + 2) * (w + 2)
    # buckets for f up to SPAN_CELLS (H + W) cells' length, whatever the mode, so that the
    # modes share them; past that the last bucket takes everything (one heap, still exact)
    nb = min(MAX_BUCKETS, BUCKETS_PER_CELL * SPAN_CELLS * (h + w))
    ws = getattr(_work, "arrays", None)
    if ws is None or len(ws["state"]) < n:
        ws = _work.arrays = {"state": np.empty(n, np.uint8), "g": np.empty(n), "threat": np.empty(n),
                             "head": np.full(nb, -1, np.int32), "rows": [max(MIN_ROWS, int(n * ROWS_PER_CELL))] * 2}
    if len(ws["head"]) < nb:
        ws["head"] = np.full(nb, -1, np.int32)
    rows = ws["rows"]                           # room of the heap and of the lists
    while True:
        expanded, found, status = _search(blocked, threat, start, goal, cell_m, h_weight, h_threat, g_threat, kind,
                                          diag_step, ws["state"][:n], ws["g"][:n], ws["threat"][:n],
                                          ws["head"][:nb], cell_m / BUCKETS_PER_CELL, rows[0], rows[1])
        if status == _DONE:
            return ws["state"][:n], expanded, found
        rows[status - 1] *= 2                   # rare; bounded, as a cell enters the lists at most 8 times


@njit(cache=True, inline="always")
def _heap_push(heap, size, f, hv, node):
    """Sift (f, hv, node) up from slot size (the caller has checked the room and counts it)."""
    k = size
    while k > 0:
        p = (k - 1) // 2
        if not _less(f, hv, heap[p, 0], heap[p, 1]):
            break
        heap[k, 0], heap[k, 1], heap[k, 2] = heap[p, 0], heap[p, 1], heap[p, 2]
        k = p
    heap[k, 0], heap[k, 1], heap[k, 2] = f, hv, node


@njit(cache=True, inline="always")
def _heap_pop(heap, size):
    """Remove the top of a heap of size + 1 entries; returns its node. Bottom-up: the hole
    goes down to a leaf along the smaller children (one branch-free comparison a level),
    then the last entry sifts up from there, which is short: it came from a leaf."""
    node = int(heap[0, 2])
    if size == 0:
        return node
    lf, lh, ln = heap[size, 0], heap[size, 1], heap[size, 2]
    k = 0
    while True:
        c = 2 * k + 1
        if c + 1 < size:
            c += _less(heap[c + 1, 0], heap[c + 1, 1], heap[c, 0], heap[c, 1])
        elif c >= size:
            break
        heap[k, 0], heap[k, 1], heap[k, 2] = heap[c, 0], heap[c, 1], heap[c, 2]
        k = c
    _heap_push(heap, k, lf, lh, ln)
    return node


# the A* loop as one compiled function (its heap and neighbour steps inline), as the paper's
# Fig. 3 draws it: split, each expansion would pay calls in the inner loop
@njit(cache=True, error_model="numpy")
def _search(blocked, threat, start, goal, cell_m, h_weight, h_threat, g_threat, kind,  # noqa: C901
            diag_step, state, g, tpad, head, width, heap_rows, list_rows):
    """The search; returns (expanded, found, status). head must be all -1, and is left so."""
    h, w = blocked.shape
    pw = w + 2                                   # padded width
    state[:] = _BLOCKED
    state.reshape(h + 2, pw)[1:h + 1, 1:w + 1] = blocked       # True -> _BLOCKED (1), False -> _FREE (0)
    use_threat = h_threat != 0.0 or g_threat != 0.0
    if use_threat:                               # padding cells are never read (blocked)
        tpad.reshape(h + 2, pw)[1:h + 1, 1:w + 1] = threat
    offs = _DI * pw + _DJ
    steps = np.where((_DI != 0) & (_DJ != 0), diag_step, 1.0)
    inv_width = 1.0 / width
    inv_pw = 1.0 / pw
    last = len(head) - 1
    heap = np.empty((heap_rows, 3))              # rows (f, h, node); lazy deletion
    lists = np.empty((list_rows, 3))             # listed entries (f, h, node) ...
    nxt = np.empty(list_rows, np.int32)          # ... and the next one in the same bucket
    free, used = -1, 0                           # list slots: free chain, high-water mark
    gi, gj = goal[0] + 1, goal[1] + 1
    s = (start[0] + 1) * pw + start[1] + 1
    goal_node = gi * pw + gj
    g[s] = 0.0
    state[s] |= _SEEN | _ROOT
    h0 = h_weight * cell_m * _heur(start[0] + 1, start[1] + 1, gi, gj, kind)
    if use_threat:
        h0 += h_threat * tpad[s]
    cur = max(0, min(int(h0 * inv_width), last))
    top = cur                                    # highest bucket listed into
    heap[0, 0], heap[0, 1], heap[0, 2] = h0, h0, s
    size = 1
    expanded = 0
    found = False
    status = _DONE
    while status == _DONE:
        if size == 0:                            # move the next non-empty bucket into the heap
            cur += 1
            while cur <= top and head[cur] < 0:
                cur += 1
            if cur > top:
                break                            # open list empty: unreachable
            e = head[cur]
            head[cur] = -1
            while e >= 0:
                nd = int(lists[e, 2])
                if not (state[nd] & _CLOSED):    # drop entries superseded and closed meanwhile
                    if size == len(heap):
                        status = _HEAP_FULL
                        break
                    _heap_push(heap, size, lists[e, 0], lists[e, 1], nd)
                    size += 1
                e_next = nxt[e]
                nxt[e] = free
                free = e
                e = e_next
            continue
        size -= 1
        node = _heap_pop(heap, size)
        if state[node] & _CLOSED:
            continue
        state[node] |= _CLOSED
        expanded += 1
        if node == goal_node:
            found = True
            break
        i = int((node + 0.5) * inv_pw)          # node // pw, without an integer division
        j = node - i * pw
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
                state[m] = _SEEN | (d << _DIR_SHIFT)    # neither blocked nor closed: no flag to keep
                hv = h_weight * cell_m * _heur(i + _DI[d], j + _DJ[d], gi, gj, kind)
                if use_threat:
                    hv += h_threat * tpad[m]
                fv = ng + hv
                b = min(int(fv * inv_width), last)
                if b <= cur:                     # inside the heap's range (f may fall: eq. 6 is inconsistent)
                    if size == len(heap):
                        status = _HEAP_FULL
                        break
                    _heap_push(heap, size, fv, hv, m)
                    size += 1
                else:                            # listed in its bucket
                    if free >= 0:
                        e = free
                        free = nxt[e]
                    elif used < len(nxt):
                        e = used
                        used += 1
                    else:
                        status = _LISTS_FULL
                        break
                    lists[e, 0], lists[e, 1], lists[e, 2] = fv, hv, m
                    nxt[e] = head[b]
                    head[b] = e
                    top = max(top, b)
    head[cur:top + 1] = -1                       # leave every bucket empty for the next search
    return expanded, found, status


@njit(cache=True)
def trace(tree: np.ndarray, goal: np.ndarray, w: int) -> np.ndarray:
    """Walk the search tree back from goal (i, j) on a grid of width w: (k, 2) int64 cells,
    start first. tree is search()'s first result: each cell's byte holds the step that
    reached it."""
    pw = w + 2
    offs = _DI * pw + _DJ
    node = (goal[0] + 1) * pw + goal[1] + 1
    count = 1
    q = node
    while not tree[q] & _ROOT:
        q -= offs[(tree[q] >> _DIR_SHIFT) & 7]
        count += 1
    out = np.empty((count, 2), dtype=np.int64)
    q = node
    for k in range(count - 1, -1, -1):
        out[k, 0] = q // pw - 1
        out[k, 1] = q % pw - 1
        q -= offs[(tree[q] >> _DIR_SHIFT) & 7]
    return out
