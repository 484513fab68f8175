"""gcs.safety.response: a predicted violation is corrected unless the vehicle can no
longer stop short of the limit; an actual one always goes to the policy."""

import numpy as np
import pytest

from gcs import safety
from gcs.safety.response import correct, stop_distance_m, unavoidable


@pytest.fixture
def lim(paper_mission):
    return safety.Limits.of(paper_mission)


def _state(p_ne, v_ne, alt=10.0):
    p = np.array([[*p_ne, -alt]], float)
    v = np.array([[*v_ne, 0.0]], float)
    return p, v


def test_stop_distance_is_the_lag_then_the_braking():
    assert stop_distance_m(0.0, 5.0, 0.8) == 0.0
    assert stop_distance_m(4.0, 5.0, 0.8) == pytest.approx(4.0 * 0.8 + 16.0 / 10.0)
    assert stop_distance_m(-3.0, 5.0, 0.8) == 0.0                     # opening: nothing to stop


def test_a_grazing_prediction_is_corrected_and_a_late_one_is_not(lim):
    o1 = np.asarray(lim.static_centre_m[0])                            # O1, safe radius 7
    # 12 m out, closing at 4 m/s: stop distance 4.8 m < gap 5 m, so avoidable
    p, v = _state(o1 + [-12.0, 0.0], [4.0, 0.0])
    cmd = np.array([[8.0, 0.0, 0.0]])                                  # 1 s ahead it would be 6.3 m out
    found = [x for x in safety.check(None, p, v, cmd, None, lim) if x.kind == "obstacle"]
    assert found and all(x.predicted for x in found)
    assert not unavoidable(found[0], p, v, lim, None, 5.0)
    fixed = correct(cmd, found, p, v, lim, None)
    assert fixed[0, 0] == pytest.approx(0.0) and fixed[0, 2] == 0.0     # the closing part removed, nothing else
    assert not [x for x in safety.check(None, p, v, fixed, None, lim) if x.kind == "obstacle"]
    # 9 m out closing at 8 m/s: 6.4 + 6.4 m to stop > 2 m gap: unavoidable, the policy acts
    p2, v2 = _state(o1 + [-9.0, 0.0], [8.0, 0.0])
    late = [x for x in safety.check(None, p2, v2, np.array([[8.0, 0.0, 0.0]]), None, lim) if x.kind == "obstacle"]
    assert late and unavoidable(late[0], p2, v2, lim, None, 5.0)


def test_an_actual_violation_is_always_unavoidable(lim):
    o1 = np.asarray(lim.static_centre_m[0])
    p, v = _state(o1 + [-6.0, 0.0], [0.0, 0.0])
    actual = [x for x in safety.check(None, p, v, np.zeros((1, 3)), None, lim) if not x.predicted]
    assert actual and all(unavoidable(x, p, v, lim, None, 5.0) for x in actual)


def test_separation_correction_stops_both_closing(paper_mission):
    lim = safety.Limits.of(paper_mission)
    p = np.array([[100.0, 100.0, -10.0], [100.0, 108.0, -10.0]])
    v = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    cmd = np.array([[1.0, 3.0, 0.0], [1.0, -3.0, 0.0]])
    found = [x for x in safety.check(None, p, v, cmd, None, lim) if x.kind == "separation"]
    assert found and found[0].predicted and not unavoidable(found[0], p, v, lim, None, 5.0)
    fixed = correct(cmd, found, p, v, lim, None)
    np.testing.assert_allclose(fixed[:, 1], [0.0, 0.0], atol=1e-12)     # no closing left
    np.testing.assert_allclose(fixed[:, 0], [1.0, 1.0])                 # the tangential part kept


def test_moving_obstacle_correction_is_relative_to_its_velocity(paper_mission):
    lim = safety.Limits.of(paper_mission)
    m = lim.moving_start_m[0]
    vb = lim.moving_vel_m_s[0]
    n = vb / np.linalg.norm(vb)                                         # the vehicle just ahead of M1
    p = np.array([[*(m + 27.0 * n), -10.0]])
    v = np.array([[0.0, 0.0, 0.0]])
    cmd = np.array([[0.0, 0.0, 0.0]])                                   # standing still: M1 closes at 4 m/s
    found = [x for x in safety.check(0.0, p, v, cmd, None, lim) if x.kind == "obstacle" and x.what == "M1"]
    assert found
    fixed = correct(cmd, found, p, v, lim, 0.0)
    assert fixed[0, :2] @ n == pytest.approx(np.linalg.norm(vb))       # moves away at least as fast as it comes
