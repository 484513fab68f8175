"""gcs.control.response: the in-flight fit of each vehicle's velocity response, and the
response time the guards count from it."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.control import response as R

RATE = 50.0


def _steps(rng, seconds: float, n: int) -> np.ndarray:
    """(ticks, n, 2) setpoints: a new random velocity every 2 s, as a formation's turns give."""
    every = int(2 * RATE)
    held = rng.normal(0, 3, (int(seconds * RATE) // every + 1, n, 2))
    return np.repeat(held, every, axis=0)[: int(seconds * RATE)]


def _fit_first_order(tau_s: np.ndarray, sigma: float, seconds: float = 40.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    n = len(tau_s)
    sp = _steps(rng, seconds, n)
    v, fit = np.zeros((n, 2)), R.ResponseFit.empty(n, RATE)
    for k in range(len(sp)):                                # as gcs fly: measure, send, the vehicle moves
        fit = R.update(fit, sp[k], v + rng.normal(0, sigma, (n, 2)), 1.0 / RATE)
        v = v + (sp[k] - v) * (1.0 - np.exp(-1.0 / (RATE * tau_s)))[:, None]
    return fit


def test_the_fit_finds_a_first_order_lag_through_sensor_noise():
    """A first-order vehicle (tau 0.8, 1.5 and 3 s), exact and with the paper's velocity
    noise (0.1 m/s): within 5 % and 10 %, never long (the window's mean setpoint stands
    for a step inside it, and noise in v(t) is on both sides of the fit)."""
    tau = np.array([0.8, 1.5, 3.0])
    for sigma, tol in ((0.0, 0.05), (0.1, 0.10)):
        got = R.tau_s(_fit_first_order(tau, sigma), RATE)
        assert np.all(np.abs(got / tau - 1.0) < tol) and np.all(got < tau * 1.01), (sigma, got)


def test_no_fit_before_enough_samples_or_without_a_gap_to_learn_from():
    fit = R.ResponseFit.empty(2, RATE)
    v = np.array([[3.0, 0.0], [0.0, 2.0]])
    for _ in range(int(30 * RATE)):                         # steady flight: setpoint = velocity
        fit = R.update(fit, v, v, 1.0 / RATE)
    assert np.isnan(R.tau_s(fit, RATE)).all()
    short = _fit_first_order(np.array([1.0]), 0.0, seconds=R.MIN_SEEN_S - 1.0)
    assert np.isnan(R.tau_s(short, RATE)).all()


def test_a_stale_sample_adds_nothing():
    fit = _fit_first_order(np.array([1.0, 1.0]), 0.0)
    after = R.update(fit, np.array([[9.0, 9.0], [9.0, 9.0]]), np.zeros((2, 2)), 1.0 / RATE,
                     fresh=np.array([False, True]))
    assert after.s_xy[0] == fit.s_xy[0] and after.s_xx[0] == fit.s_xx[0]
    assert after.s_xx[1] != fit.s_xx[1]


def test_the_guards_count_the_nominal_time_up_to_the_reference_then_the_fit_without_a_jump():
    nominal = 0.8
    tau = np.array([np.nan, 1.2, R.REFERENCE_S, R.REFERENCE_S + R.RAMP_S, 4.0])
    g = R.guard_response_s(tau, nominal)
    np.testing.assert_allclose(g[:3], nominal)
    np.testing.assert_allclose(g[3:], nominal * tau[3:] / R.TYPICAL_S)
    ramp = R.guard_response_s(np.linspace(R.REFERENCE_S - 0.1, R.REFERENCE_S + R.RAMP_S + 0.1, 200), nominal)
    assert np.all(np.diff(ramp) >= 0) and np.max(np.diff(ramp)) < 0.02        # monotone, continuous


@pytest.mark.parametrize("p_acc, slow", [(1.8, False), (0.4, True)])
def test_on_the_stubs_px4_model_only_a_slowed_velocity_loop_moves_the_guards(p_acc, slow):
    """px4wire.physics with PX4's default MPC_XY_VEL_P_ACC fits under REFERENCE_S (the
    guards keep response_s, as gcs sim assumes); at 0.4 above REFERENCE_S, and
    the guards count more. Setpoints as the tracking stage sends them: steps, slewed at
    4 m/s2."""
    from px4wire import physics
    from sitl_stub import params

    vals = params.model_values(params.ParamTable({"MPC_XY_VEL_P_ACC": p_acc}))
    vp = physics.VehicleParams(**{k: v for k, v in vals.items() if k in physics.VehicleParams.__dataclass_fields__})
    rng = np.random.default_rng(1)
    target = _steps(rng, 30.0, 2)
    st = physics.State(np.array([[0.0, 0.0, -10.0], [0.0, 20.0, -10.0]]), np.zeros((2, 3)))
    sp, fit = np.zeros((2, 2)), R.ResponseFit.empty(2, RATE)
    for k in range(len(target)):
        step = target[k] - sp
        sp = sp + step * np.minimum(1.0, 4.0 / RATE / np.maximum(np.linalg.norm(step, axis=1), 1e-9))[:, None]
        fit = R.update(fit, sp, st.vel_ned_m_s[:, :2], 1.0 / RATE)
        for _ in range(20):
            st = physics.step(st, physics.Command.velocity(np.column_stack([sp, np.zeros(2)])), 1e-3, vp)
    tau = R.tau_s(fit, RATE)
    if slow:
        assert np.all(tau > R.REFERENCE_S), tau
        assert np.all(R.guard_response_s(tau, 0.8) > 1.2), R.guard_response_s(tau, 0.8)
    else:
        assert np.all(tau < R.REFERENCE_S), tau
        np.testing.assert_allclose(R.guard_response_s(tau, 0.8), 0.8)


def test_gcs_fly_names_a_vehicle_fitted_slower_once():
    g = R.GuardResponse(["A", "B"], 0.8, RATE)
    g.fit = _fit_first_order(np.array([1.0, 3.5]), 0.0)
    sp = v = np.zeros((2, 2))
    notes = g.step(sp, v, 1.0 / RATE) + g.step(sp, v, 1.0 / RATE)
    assert len(notes) == 1 and notes[0].startswith("B: velocity response fitted at 3.")
    assert g.response_s[0] == 0.8 and g.response_s[1] > 2.0
    assert g.summary()["B"]["fitted_s"] > 3.0
