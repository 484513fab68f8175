"""Property tests on random maps: grid validity and optimality against an independent
Dijkstra (scipy.sparse.csgraph), and the compiled core against the Python reference."""

import contextlib
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from gcs.errors import PlanningError
from gcs.mission import Area, Obstacle
from gcs.planning import _kernel, build_grid, plan, reference
from gcs.planning.astar import weights


@st.composite
def maps(draw):
    h, w = draw(st.integers(4, 24)), draw(st.integers(4, 24))
    cell = draw(st.sampled_from([1.0, 2.5, 10.0]))
    k = draw(st.integers(0, 6))
    obs = []
    for i in range(k):
        c = (draw(st.floats(0, h * cell)), draw(st.floats(0, w * cell)))
        r = draw(st.floats(0.2, 3.0)) * cell
        obs.append(Obstacle(id=f"O{i}", center_m=c, radius_m=r, safe_radius_m=r,
                            influence_m=r + draw(st.floats(0, 8)) * cell, threat_weight=draw(st.floats(0, 3))))
    grid = build_grid(Area(size_m=(h * cell, w * cell), cells=(h, w)), obs)
    free = np.argwhere(~grid.blocked)
    if len(free) < 2:
        return grid, None, None
    a = draw(st.integers(0, len(free) - 1))
    b = draw(st.integers(0, len(free) - 1))
    return grid, free[a], free[b]


def _edge_graph(grid, g_threat):
    """Directed 8-connected graph with the step cost of _kernel (entering cell v)."""
    h, w = grid.shape
    rows, cols, vals = [], [], []
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == dj == 0:
                continue
            step = math.sqrt(2) if di and dj else 1.0
            for i in range(h):
                for j in range(w):
                    ni, nj = i + di, j + dj
                    if 0 <= ni < h and 0 <= nj < w and not grid.blocked[i, j] and not grid.blocked[ni, nj]:
                        rows.append(i * w + j)
                        cols.append(ni * w + nj)
                        vals.append(step * grid.cell_m + g_threat * grid.threat[ni, nj] * step)
    return coo_matrix((vals, (rows, cols)), shape=(h * w, h * w)).tocsr()


def _cells_cost(grid, cells, g_threat):
    d = np.abs(np.diff(cells, axis=0))
    step = np.where(d.sum(axis=1) == 2, math.sqrt(2), 1.0)
    t = grid.threat[cells[1:, 0], cells[1:, 1]]
    return float(np.sum(step * grid.cell_m + g_threat * t * step))


SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(maps(), st.sampled_from(["plain", "paper", "cost"]))
def test_paths_valid_on_random_maps(m, mode):
    grid, a, b = m
    if a is None:
        return
    start, goal = grid.centres_m(a[None])[0], grid.centres_m(b[None])[0]
    try:
        r = plan(grid, start, goal, mode, 0.5)
    except PlanningError:
        dist = dijkstra(_edge_graph(grid, 0.0), indices=a[0] * grid.shape[1] + a[1])
        assert np.isinf(dist[b[0] * grid.shape[1] + b[1]])          # really unreachable
        return
    assert not grid.blocked[r.cells[:, 0], r.cells[:, 1]].any()
    steps = np.abs(np.diff(r.cells, axis=0))
    assert (steps.max(axis=1, initial=1) == 1).all() and (steps.sum(axis=1) >= 1).all()   # 8-neighbours
    assert tuple(r.cells[0]) == tuple(a) and tuple(r.cells[-1]) == tuple(b)
    assert r.collision_free


@SETTINGS
@given(maps(), st.sampled_from([("plain", 0.0), ("cost", 0.5)]))
def test_plain_and_cost_are_optimal_for_their_cost(m, mode_and_g):
    mode, g_threat = mode_and_g
    grid, a, b = m
    if a is None:
        return
    dist = dijkstra(_edge_graph(grid, g_threat), indices=a[0] * grid.shape[1] + a[1])[b[0] * grid.shape[1] + b[1]]
    start, goal = grid.centres_m(a[None])[0], grid.centres_m(b[None])[0]
    if np.isinf(dist):
        with pytest.raises(PlanningError):
            plan(grid, start, goal, mode, 0.5)
        return
    r = plan(grid, start, goal, mode, 0.5)
    assert _cells_cost(grid, r.cells, g_threat) == pytest.approx(dist, rel=1e-9, abs=1e-9)


# The core's open list is exact whatever its bucket width, bucket count and first room
# (gcs.planning._kernel): each setting must find what the reference finds.
CORE_SETTINGS = [{}, {"MAX_BUCKETS": 1}, {"MAX_BUCKETS": 3}, {"BUCKETS_PER_CELL": 1}, {"BUCKETS_PER_CELL": 4096},
                 {"MIN_ROWS": 1, "ROWS_PER_CELL": 0}]


@contextlib.contextmanager
def core_settings(**values):
    saved = {k: getattr(_kernel, k) for k in values}
    _kernel._work.arrays = None                 # the workspace is sized by these settings
    try:
        for k, v in values.items():
            setattr(_kernel, k, v)
        yield
    finally:
        for k, v in saved.items():
            setattr(_kernel, k, v)
        _kernel._work.arrays = None


def _reference_cells(rparent, goal):
    node, rcells = tuple(goal), [tuple(goal)]
    while node in rparent:
        node = rparent[node]
        rcells.append(node)
    return np.array(rcells[::-1])


@settings(max_examples=30, deadline=None)
@given(maps(), st.sampled_from(["plain", "paper", "cost"]), st.sampled_from(CORE_SETTINGS))
def test_compiled_core_matches_python_reference(m, mode, setting):
    grid, a, b = m
    if a is None:
        return
    w = weights(mode, 0.5)
    args = (grid.blocked, grid.threat, np.asarray(a, np.int64), np.asarray(b, np.int64), grid.cell_m,
            w.h_weight, w.h_threat, w.g_threat, w.heuristic)
    with core_settings(**setting):
        tree, expanded, found = _kernel.search(*args)
        cells = _kernel.trace(tree, np.asarray(b, np.int64), grid.shape[1]) if found else None
        assert (_kernel._work.arrays["head"] == -1).all()      # every bucket left empty
    rparent, rexpanded, rfound = reference.search(*args)
    assert found == rfound
    if found:
        g_t = w.g_threat
        assert cells[0].tolist() == list(a) and cells[-1].tolist() == list(b)
        assert _cells_cost(grid, cells, g_t) == pytest.approx(_cells_cost(grid, _reference_cells(rparent, b), g_t),
                                                              rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("mode", ["plain", "paper", "cost"])
def test_core_that_outgrows_its_room_searches_again_with_more(mode):
    rng = np.random.default_rng(7)
    obs = [Obstacle(id=f"O{k}", center_m=tuple(rng.uniform(20, 180, 2)), radius_m=8.0, safe_radius_m=9.0,
                    influence_m=40.0, threat_weight=1.0) for k in range(6)]
    grid = build_grid(Area(size_m=(200.0, 200.0), cells=(80, 80)), obs)
    start, goal = grid.centres_m(np.array([[1, 1], [78, 78]]))
    want = plan(grid, start, goal, mode, 0.5)
    with core_settings(MIN_ROWS=1, ROWS_PER_CELL=0):
        got = plan(grid, start, goal, mode, 0.5)
        assert min(_kernel._work.arrays["rows"]) > 1           # both the heap and the lists grew
    assert got.length_m == pytest.approx(want.length_m, rel=1e-12)
    assert got.threat_cost == pytest.approx(want.threat_cost, rel=1e-12)
