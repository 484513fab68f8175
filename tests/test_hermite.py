"""Hermite path: passes through its knots with a continuous tangent; queries are right."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.planning.hermite import HermitePath, tangents_eq7, turning_points


@st.composite
def polylines(draw):
    n = draw(st.integers(2, 12))
    pts = [np.zeros(2)]
    heading = draw(st.floats(-np.pi, np.pi))
    for _ in range(n - 1):
        heading += draw(st.floats(-2.0, 2.0))
        step = draw(st.floats(1.0, 40.0))
        pts.append(pts[-1] + step * np.array([np.cos(heading), np.sin(heading)]))
    return np.array(pts)


@settings(max_examples=80, deadline=None)
@given(polylines())
def test_passes_through_knots_with_continuous_tangent(pts):
    path = HermitePath.through(pts)
    u = path.params.u
    np.testing.assert_allclose(path.position(u), pts, atol=1e-9)
    eps = 1e-7
    inner = u[1:-1]
    left = path.tangent(inner - eps)
    right = path.tangent(inner + eps)
    np.testing.assert_allclose(left, right, atol=1e-4)                  # C1 at every knot
    np.testing.assert_allclose(np.linalg.norm(path.tangent(u), axis=1), 1.0)


def test_tangent_rules_agree_on_equal_chords_and_bisect_turns():
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    for rule in ("bisector", "midpoint"):
        np.testing.assert_allclose(tangents_eq7(pts, rule)[1], np.array([1.0, 1.0]) / np.sqrt(2))
    uneven = np.array([[0.0, 0.0], [1.0, 0.0], [11.0, 1.0]])            # slight turn, chords 1 and 10
    t_bis = tangents_eq7(uneven, "bisector")[1]
    t_mid = tangents_eq7(uneven, "midpoint")[1]
    assert t_bis[0] > 0.99                                             # still along the path
    assert t_mid[0] < 0.3                                              # the printed formula tilts away
    collinear = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0]])
    np.testing.assert_allclose(tangents_eq7(collinear)[1], [1.0, 0.0])


def test_turning_points_drop_collinear_runs():
    staircase = np.array([[0, 0], [1, 0], [2, 0], [3, 1], [4, 2], [4, 3]], float)
    assert turning_points(staircase).tolist() == [0, 2, 4, 5]


def test_queries_on_a_quarter_circle():
    r = 20.0
    a = np.linspace(0, np.pi / 2, 9)
    pts = np.stack([r * np.sin(a), r - r * np.cos(a)], axis=1)           # north then turning east
    tang = np.stack([np.cos(a), np.sin(a)], axis=1)
    path = HermitePath.through(pts, tang)
    assert path.length_m == pytest.approx(np.pi * r / 2, rel=1e-3)
    u_mid = path.u_at(path.length_m / 2)
    assert path.heading_rad(u_mid) == pytest.approx(np.pi / 4, abs=1e-2)
    assert path.curvature(u_mid) == pytest.approx(1 / r, rel=2e-2)      # positive: turning clockwise
    q = np.array([[r * np.sin(0.3) * 1.2, r - r * np.cos(0.3) * 1.2 + 0.0]])
    u = path.nearest(q)
    foot = path.position(u)[0]
    assert np.linalg.norm(foot - pts[0] - (q[0] - pts[0])) > 0               # a real projection
    np.testing.assert_allclose(path.tangent(u)[0] @ (q[0] - foot), 0.0, atol=0.05)
    ahead = path.point_ahead(u_mid, 5.0)
    assert path.arc_length(ahead) - path.arc_length(u_mid) == pytest.approx(5.0, abs=1e-6)
    assert path.point_ahead(u_mid, 1e6) == pytest.approx(path.u_range[1])


def test_nearest_with_hint_keeps_its_place_on_a_hairpin():
    pts = np.array([[0.0, 0.0], [40.0, 0.0], [40.0, 6.0], [0.0, 6.0]])
    path = HermitePath.through(pts)
    q = np.array([[10.0, 3.1]])                                         # between the two legs
    u_out = path.nearest(q, u_hint=np.array([path.u_at(8.0)]), window_m=15.0)
    assert path.position(u_out)[0][1] < 1.0                             # stays on the outbound leg
    far = path.length_m - 8.0
    u_back = path.nearest(q, u_hint=np.array([path.u_at(far)]), window_m=15.0)
    assert path.position(u_back)[0][1] > 5.0


@settings(max_examples=40, deadline=None)
@given(polylines(), st.floats(0.0, 1.0), st.floats(0.5, 200.0))
def test_window_is_the_exact_sub_curve(pts, frac, length):
    path = HermitePath.through(pts)
    u0 = path.u_at(frac * path.length_m)
    win = HermitePath(path.window(u0, length).params)
    uu = np.linspace(*win.u_range, 50)
    np.testing.assert_allclose(win.position(uu), path.position(uu), atol=1e-8)
    expect = min(length, path.length_m - path.arc_length(u0))
    assert win.length_m == pytest.approx(expect, abs=1e-2) or expect < 1e-5
