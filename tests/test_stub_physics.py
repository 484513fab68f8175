"""sitl_stub.physics: the double integrator under a PX4-like velocity controller."""

import numpy as np
import pytest

from sitl_stub.physics import Command, State, VehicleParams, measure, step


def run(state, cmd, seconds, dt=0.004, **kw):
    speeds, accs = [], []
    for _ in range(int(round(seconds / dt))):
        new = step(state, cmd, dt, **kw)
        accs.append(np.linalg.norm((new.vel_ned_m_s - state.vel_ned_m_s)[:, :2], axis=1) / dt)
        speeds.append(np.linalg.norm(new.vel_ned_m_s[:, :2], axis=1))
        state = new
    return state, np.array(speeds), np.array(accs)


def airborne(n, alt=10.0):
    s = State.at_rest(n)
    s.pos_ned_m[:, 2] = -alt
    return s


def test_tracks_velocity_setpoint_within_limits():
    p = VehicleParams()
    s, speeds, accs = run(airborne(2), Command.velocity(np.array([[3.0, 0, 0], [0, 20.0, 0]])), 10.0)
    np.testing.assert_allclose(s.vel_ned_m_s[0], [3.0, 0, 0], atol=1e-3)
    assert speeds.max() <= p.v_max_m_s + 1e-9                       # 20 m/s asked, 10 allowed
    assert accs.max() <= p.a_max_m_s2 * (1 + 1e-6)
    assert s.pos_ned_m[0, 2] == pytest.approx(-10.0, abs=1e-6)        # altitude kept


def test_response_is_smooth_like_px4():
    """PX4-OFFBOARD.md: from hover a 3 m/s setpoint reaches about 2.5 m/s after 5 s in SIH;
    the stub's response is in the same range (within a few seconds, not instant)."""
    s, speeds, _ = run(airborne(1), Command.velocity(np.array([[3.0, 0, 0]])), 5.0)
    t = np.arange(1, len(speeds) + 1) * 0.004
    assert speeds[t <= 0.25].max() < 1.5                              # not a step change
    assert 2.4 <= speeds[-1, 0] <= 3.0


def test_position_hold_and_takeoff_and_landing():
    s = State.at_rest(1)
    takeoff = Command(np.array([[0.0, 0.0, -10.0]]), np.zeros((1, 3)))
    s, _, _ = run(s, takeoff, 20.0)
    np.testing.assert_allclose(s.pos_ned_m[0], [0, 0, -10], atol=0.05)
    land = Command(np.full((1, 3), np.nan), np.array([[0.0, 0.0, 1.0]]))
    s, _, _ = run(s, land, 15.0)
    assert s.pos_ned_m[0, 2] == 0.0 and s.on_ground[0]


def test_disarmed_vehicle_falls_and_rests():
    s, _, _ = run(airborne(1, 2.0), Command.velocity(np.zeros((1, 3))), 2.0, armed=np.array([False]))
    assert s.pos_ned_m[0, 2] == 0.0 and np.all(s.vel_ned_m_s == 0)


def test_wind_pushes_when_enabled():
    p = VehicleParams(wind_drag_1_s=0.3)
    s, _, _ = run(airborne(1), Command.velocity(np.zeros((1, 3))), 5.0, p=p, wind_ned_m_s=np.array([0.0, 5.0, 0.0]))
    assert s.pos_ned_m[0, 1] > 0.5


def test_noise_is_seeded_with_the_papers_sigmas():
    s = airborne(1000)
    a = measure(s, np.random.default_rng(7))
    b = measure(s, np.random.default_rng(7))
    np.testing.assert_array_equal(a.pos_ned_m, b.pos_ned_m)
    assert np.std(a.pos_ned_m - s.pos_ned_m) == pytest.approx(0.2, rel=0.05)
    assert np.std(a.vel_ned_m_s - s.vel_ned_m_s) == pytest.approx(0.1, rel=0.05)
