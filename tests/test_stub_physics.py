"""px4wire.physics: PX4's velocity loop over the SIH quadrotor (default), and the paper's
double integrator (eq. 1-2)."""

import numpy as np
import pytest

from px4wire.physics import G_M_S2, Command, State, VehicleParams, cruising, measure, step


def run(state, cmd, seconds, dt=0.004, **kw):
    speeds, accs = [], []
    for _ in range(int(round(seconds / dt))):
        new = step(state, cmd, dt, **kw)
        accs.append(np.linalg.norm((new.vel_ned_m_s - state.vel_ned_m_s)[:, :2], axis=1) / dt)
        speeds.append(np.linalg.norm(new.vel_ned_m_s[:, :2], axis=1))
        state = new
    return state, np.array(speeds), np.array(accs)


def airborne(n, alt=10.0, p=None):
    p = VehicleParams() if p is None else p
    s = State.at_rest(n)
    s.pos_ned_m[:, 2] = -alt
    s.vel_ned_m_s[:, 2] = 0.0
    return cruising(s, p)


def test_px4_model_is_fast_then_creeps_and_the_integrator_finishes():
    """As PX4 (docs/px4-behaviour.md): a 5 m/s step reaches ~3 m/s within a second, is still
    short of it after 4 s, and the integrator brings it there in the end; altitude held."""
    s, speeds, _ = run(airborne(1), Command.velocity(np.array([[5.0, 0, 0]])), 40.0)
    t = np.arange(1, len(speeds) + 1) * 0.004
    assert 2.5 < speeds[np.searchsorted(t, 1.0), 0] < 3.8
    assert speeds[np.searchsorted(t, 4.0), 0] < 4.6
    assert s.vel_ned_m_s[0, 0] == pytest.approx(5.0, abs=0.05)
    assert s.pos_ned_m[0, 2] == pytest.approx(-10.0, abs=0.05)


def test_px4_model_acceleration_is_the_tilt_limit_plus_drag():
    """A +10 -> -10 m/s reversal: thrust at most g tan(tilt), drag on top (up to ~18 m/s2),
    far beyond the paper's a_max of 5: PX4 does not limit a step to MPC_ACC_HOR."""
    p = VehicleParams()
    s = airborne(1, p=p)
    s, _, _ = run(s, Command.velocity(np.array([[10.0, 0, 0]])), 20.0)
    _, _, accs = run(s, Command.velocity(np.array([[-10.0, 0, 0]])), 3.0)
    assert 9.0 < accs.max() <= G_M_S2 * np.tan(np.radians(p.tilt_max_deg)) + p.drag_1_s * 10.5


def test_paper_model_tracks_within_its_limits():
    p = VehicleParams.paper()
    s, speeds, accs = run(airborne(2, p=p), Command.velocity(np.array([[3.0, 0, 0], [0, 20.0, 0]])), 10.0, p=p)
    np.testing.assert_allclose(s.vel_ned_m_s[0], [3.0, 0, 0], atol=1e-3)
    assert speeds.max() <= p.v_max_m_s + 1e-9                       # 20 m/s asked, 10 allowed
    assert accs.max() <= p.a_max_m_s2 * (1 + 1e-6)


@pytest.mark.parametrize("p", [VehicleParams(), VehicleParams.paper()], ids=["px4", "paper"])
def test_position_hold_and_takeoff_and_landing(p):
    s = State.at_rest(1)
    takeoff = Command(np.array([[0.0, 0.0, -10.0]]), np.zeros((1, 3)))
    s, _, _ = run(s, takeoff, 25.0, p=p)
    np.testing.assert_allclose(s.pos_ned_m[0], [0, 0, -10], atol=0.1)
    land = Command(np.full((1, 3), np.nan), np.array([[0.0, 0.0, 1.0]]))
    s, _, _ = run(s, land, 15.0, p=p)
    assert s.pos_ned_m[0, 2] == 0.0 and s.on_ground[0]


def test_per_vehicle_gains_change_only_that_vehicle():
    """A PARAM_SET on one stub vehicle makes its gain an (n,) array; the other is unchanged."""
    slow = VehicleParams(vel_p_acc_1_s=np.array([2.005, 0.5]))
    a, _, _ = run(airborne(2), Command.velocity(np.array([[5.0, 0, 0], [5.0, 0, 0]])), 1.0, p=slow)
    b, _, _ = run(airborne(2), Command.velocity(np.array([[5.0, 0, 0], [5.0, 0, 0]])), 1.0)
    assert a.vel_ned_m_s[0, 0] == pytest.approx(b.vel_ned_m_s[0, 0])
    assert a.vel_ned_m_s[1, 0] < b.vel_ned_m_s[1, 0] - 0.5


def test_disarmed_vehicle_falls_and_rests():
    s, _, _ = run(airborne(1, 2.0), Command.velocity(np.zeros((1, 3))), 2.0, armed=np.array([False]))
    assert s.pos_ned_m[0, 2] == 0.0 and np.all(s.vel_ned_m_s == 0)


def test_wind_pushes_the_px4_vehicle_until_its_integrator_holds():
    """Drag acts on the air-relative velocity: a 5 m/s wind first drifts the vehicle, then
    the velocity loop's integral holds it (ground speed back near zero)."""
    wind = np.array([0.0, 5.0, 0.0])
    s, speeds, _ = run(airborne(1), Command.velocity(np.zeros((1, 3))), 30.0, wind_ned_m_s=wind)
    assert s.pos_ned_m[0, 1] > 0.5 and speeds[:500].max() > 1.0
    assert abs(s.vel_ned_m_s[0, 1]) < 0.1


def test_wind_pushes_the_paper_vehicle_when_enabled():
    p = VehicleParams.paper(wind_drag_1_s=0.3)
    s, _, _ = run(airborne(1, p=p), Command.velocity(np.zeros((1, 3))), 5.0, p=p, wind_ned_m_s=np.array([0.0, 5.0,
                                                                                                         0.0]))
    assert s.pos_ned_m[0, 1] > 0.5


def test_noise_is_seeded_with_the_papers_sigmas():
    s = airborne(1000)
    a = measure(s, np.random.default_rng(7))
    b = measure(s, np.random.default_rng(7))
    np.testing.assert_array_equal(a.pos_ned_m, b.pos_ned_m)
    assert np.std(a.pos_ned_m - s.pos_ned_m) == pytest.approx(0.2, rel=0.05)
    assert np.std(a.vel_ned_m_s - s.vel_ned_m_s) == pytest.approx(0.1, rel=0.05)
