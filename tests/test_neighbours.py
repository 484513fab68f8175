"""The neighbour tree (gcs.mission.neighbours) against the scan of every pair, on random
swarms dense and sparse, and the monitor's separation check built on it."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.mission import neighbours


@pytest.mark.parametrize("n, side_m, reach_m", [(30, 50.0, 8.0), (300, 400.0, 20.0), (1000, 3000.0, 25.0),
                                                (200, 10.0, 40.0), (60, 1e4, 1.0)])
def test_the_tree_finds_exactly_the_pairs_the_scan_finds(n, side_m, reach_m):
    rng = np.random.default_rng(n)
    xy = rng.uniform(0, side_m, (n, 2))
    xy[1] = xy[0] + [reach_m, 0.0]              # a pair exactly at the reach: not within it
    got, want = neighbours.pairs_within(xy, reach_m), neighbours.all_pairs_within(xy, reach_m)
    assert len(want[0]) > 0 or side_m > 1e3
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    assert not any(a == 0 and b == 1 for a, b in zip(*got, strict=True))


def test_the_monitor_reports_the_same_separations_as_the_scan_of_every_pair():
    from gcs.safety import _geometry

    rng = np.random.default_rng(7)
    for n in (5, 40, 400):
        p = np.column_stack([rng.uniform(0, 6 * np.sqrt(n), (n, 2)), np.full(n, -10.0)])

        class Lim:
            min_separation_m = 4.0
            geofence_margin_m = 1e9
            area_m = (1e9, 1e9)
            altitude_band_m = (-1e9, 1e9)
            static_safe_m = moving_safe_m = np.zeros(0)
            static_ids = moving_ids = ()

            @staticmethod
            def static_distance(xy):
                return np.zeros((len(xy), 0))

            @staticmethod
            def outside_fence(xy):
                return np.full(len(xy), -1.0)

        active = np.ones(n, bool)
        active[::7] = False
        got = [(v.vehicles, v.value) for v in _geometry(p, None, Lim, active, active, False) if v.kind == "separation"]
        idx = np.flatnonzero(active)
        want = [((int(idx[a]), int(idx[b])), float(np.linalg.norm(p[idx[a], :2] - p[idx[b], :2])))
                for a in range(len(idx)) for b in range(a + 1, len(idx))
                if np.linalg.norm(p[idx[a], :2] - p[idx[b], :2]) < 4.0]
        assert len(want) > 0
        assert [g[0] for g in got] == [w[0] for w in want]
        assert np.allclose([g[1] for g in got], [w[1] for w in want], rtol=0, atol=1e-9)
