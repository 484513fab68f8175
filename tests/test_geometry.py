"""The shapes every layer measures (gcs.mission.geometry), against brute force on random polygons,
convex and concave: the signed distance, the nearest point, inside, the circle the
controller sees, the outline drawn on maps, and the validation of a polygon."""

import math

import numpy as np
import pytest

from gcs.mission import geometry


def brute_distance(p, poly):
    """Distance from p to the polygon's boundary, edge by edge in plain Python, and
    whether p is inside (by the winding number, not the crossing number the code uses)."""
    best, q_best = math.inf, None
    winding = 0.0
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ab = (b[0] - a[0], b[1] - a[1])
        ll = ab[0] ** 2 + ab[1] ** 2
        t = max(0.0, min(1.0, ((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / ll))
        q = (a[0] + t * ab[0], a[1] + t * ab[1])
        d = math.hypot(p[0] - q[0], p[1] - q[1])
        if d < best:
            best, q_best = d, q
        th_a = math.atan2(a[1] - p[1], a[0] - p[0])
        th_b = math.atan2(b[1] - p[1], b[0] - p[0])
        winding += (th_b - th_a + math.pi) % (2 * math.pi) - math.pi
    return best, abs(winding) > math.pi, q_best


def random_polygon(rng, concave: bool, centre=(0.0, 0.0)):
    """A star-shaped polygon (concave) or a convex hull of random points (convex)."""
    if concave:
        th = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(5, 12))))
        r = rng.uniform(5, 30, len(th))
        return np.asarray(centre) + np.column_stack([r * np.cos(th), r * np.sin(th)])
    return geometry.convex_hull(np.asarray(centre) + rng.uniform(-30, 30, (12, 2)))


POLYGONS = [random_polygon(np.random.default_rng(s), concave=s % 2 == 0) for s in range(12)]


@pytest.mark.parametrize("poly", POLYGONS, ids=[f"{'concave' if k % 2 == 0 else 'convex'}{k}" for k in range(12)])
def test_the_signed_distance_and_nearest_point_are_brute_forces(poly):
    rng = np.random.default_rng(len(poly))
    pts = rng.uniform(-45, 45, (400, 2))
    vert, first = geometry.cores([poly, np.array([[3.0, -4.0]])])        # a polygon and a point core
    sd = geometry.signed_distance(pts, vert, first)
    q, sd2 = geometry.nearest(pts, vert, first)
    for p, d, d2, qq in zip(pts, sd, sd2, q, strict=True):
        b, inside, q_b = brute_distance(tuple(p), [tuple(v) for v in poly])
        assert d[0] == pytest.approx(-b if inside else b, abs=1e-9)
        assert d2[0] == pytest.approx(d[0], abs=1e-12)
        assert math.hypot(qq[0, 0] - q_b[0], qq[0, 1] - q_b[1]) < 1e-6 or abs(
            math.hypot(*(p - qq[0])) - b) < 1e-9                             # a tie: any nearest point
        assert d[1] == pytest.approx(math.hypot(p[0] - 3.0, p[1] + 4.0), abs=1e-12)
    assert (geometry.inside(pts, poly) == (sd[:, 0] < 0)).all()


def test_a_polygon_seen_from_a_vehicle_is_a_circle_with_the_same_distance_and_way_out():
    """The controller's view of a polygon (Obstacles.seen_from, compiled) and the oracle's,
    against the brute-force distance and way out."""
    from gcs.control.step import Obstacles
    from tests.oracle import control as oracle

    poly = POLYGONS[0]
    pts = np.random.default_rng(3).uniform(-45, 45, (300, 2))
    vert, first = geometry.cores([poly])
    obs = Obstacles(vert, np.zeros(1), np.zeros(1), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0), first)
    seen = [obs.seen_from(p, 0) for p in pts]
    centre, shift = np.array([c for c, _ in seen]), np.array([s for _, s in seen])
    o_centre, o_shift = oracle.virtual_centres(pts, vert, first)
    np.testing.assert_allclose(o_centre[:, 0], centre, atol=1e-9)
    np.testing.assert_allclose(o_shift[:, 0], shift, atol=1e-9)
    sd = geometry.signed_distance(pts, vert, first)
    for p, c, s, d in zip(pts, centre, shift, sd[:, 0], strict=True):
        b, inside, q = brute_distance(tuple(p), [tuple(v) for v in poly])
        assert math.hypot(*(p - c)) - s == pytest.approx(d, abs=1e-9)
        out = (p - c) / max(math.hypot(*(p - c)), 1e-12)                   # the circle's way out ...
        way = np.subtract(p, q) / max(b, 1e-12) * (-1.0 if inside else 1.0)  # ... is the polygon's
        if b > 1e-6:
            assert out @ way == pytest.approx(1.0, abs=1e-6)


def test_the_outline_of_a_safe_margin_is_at_that_distance():
    for poly in POLYGONS[:4]:
        ring = geometry.outline(poly, 4.0)
        d = np.array([brute_distance(tuple(p), [tuple(v) for v in poly])[0] for p in ring])
        assert np.abs(d - 4.0).max() < 0.2              # traced on a 0.5 m grid: within a fraction of a cell
    circle = geometry.outline(np.array([[10.0, 20.0]]), 7.0)
    assert np.allclose(np.linalg.norm(circle - [10.0, 20.0], axis=1), 7.0)


def test_self_crossing_polygons_are_found_and_simple_ones_pass():
    assert geometry.self_crossing(np.array([[0, 0], [10, 10], [10, 0], [0, 10]], float)) is not None
    assert geometry.self_crossing(np.array([[0, 0], [10, 0], [5, 5], [10, 10], [0, 10]], float)) is None
    for poly in POLYGONS:
        assert geometry.self_crossing(poly) is None
    touching = np.array([[0, 0], [10, 0], [10, 10], [5, 0.0], [0, 10]], float)   # a vertex on another edge
    assert geometry.self_crossing(touching) is not None


def test_the_convex_hull_holds_every_vertex_and_an_inscribed_circle_polygon_stays_inside():
    for poly in POLYGONS:
        hull = geometry.convex_hull(poly)
        assert (geometry.signed_distance(poly, *geometry.cores([hull]))[:, 0] <= 1e-9).all()
    ring = geometry.circle_polygon((5.0, 5.0), 40.0)
    assert np.allclose(np.linalg.norm(ring - 5.0, axis=1), 40.0)
    assert geometry.area_m2(ring) < math.pi * 40.0 ** 2
