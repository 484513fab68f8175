"""gcs.control.velocity_bias: the reported velocity less the velocity the positions show."""

import numpy as np

from gcs.control.velocity_bias import MAX_M_S, VelocityBias


def _fly(bias_m_s, tau_s, seconds, dt_s=0.02, fix_every=None, seed=0):
    """Two vehicles flying curved tracks whose reported velocity is the truth plus bias_m_s
    (2, 2); fix_every: each tick a fix is new with this probability, else the last one is
    dead-reckoned on with its reported velocity, as gcs fly's tick gives it. Returns the filter."""
    rng = np.random.default_rng(seed)
    vb = VelocityBias(2, tau_s)
    pos, fix, v_fix, age = np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), 0.0
    for k in range(int(seconds / dt_s)):
        t = k * dt_s
        v_true = np.array([[4.0, 0.5 * np.sin(t / 3.0)], [-1.0, 3.0 * np.cos(t / 5.0)]])
        pos = pos + v_true * dt_s
        age += dt_s
        if fix_every is None or rng.random() < fix_every:
            fix, v_fix, age = pos.copy(), v_true + bias_m_s, 0.0
        vb.update(fix + v_fix * age, v_fix, dt_s, np.ones(2, bool))
    return vb


def test_a_constant_error_is_found_however_the_fixes_fall_on_the_ticks():
    b = np.array([[0.3, -0.2], [-0.1, 0.4]])
    for fix_every in (None, 0.5):
        vb = _fly(b, tau_s=2.0, seconds=20.0, fix_every=fix_every)
        assert np.allclose(vb.bias_m_s, b, atol=0.03), (fix_every, vb.bias_m_s)


def test_off_it_stays_zero_and_a_stale_vehicle_keeps_its_estimate():
    assert np.all(_fly(np.full((2, 2), 0.3), tau_s=0.0, seconds=5.0).bias_m_s == 0.0)
    vb = _fly(np.full((2, 2), 0.3), tau_s=1.0, seconds=10.0)
    held = vb.bias_m_s.copy()
    pos = vb.last_pos_m
    vb.update(pos + 1.0, np.zeros((2, 2)), 0.02, np.array([False, True]))   # a jump: learnt from by the fresh one only
    assert np.array_equal(vb.bias_m_s[0], held[0]) and not np.allclose(vb.bias_m_s[1], held[1])


def test_the_estimate_is_capped():
    vb = _fly(np.full((2, 2), 5.0), tau_s=0.5, seconds=10.0)
    assert np.allclose(np.linalg.norm(vb.bias_m_s, axis=1), MAX_M_S)
