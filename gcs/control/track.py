"""Velocity tracking: the setpoint sent to the vehicle so that its measured velocity
follows V_out (not part of the paper; docs/px4-behaviour.md, "Velocity tracking in the ground station").

PX4's velocity loop undershoots a step and creeps to it for seconds (its integrator
against drag; docs/px4-behaviour.md): a vehicle commanded 5 m/s flies about 3.2 m/s for
the first seconds. The paper's laws assume the vehicle flies V_out (eq. 1-2), so the
ground station closes a PI loop on the measured velocity around PX4's:

    V_sp = V_out + k_p (V_out - v) + I,    I' = k_i (V_out - v)

with the correction k_p (V_out - v) + I capped at track_max_m_s (the undershoot it has to
make up is about a third of the speed; a larger one means a bad or stale measurement),
and none at all for a vehicle whose velocity sample is stale (then V_sp = V_out: acting on
an old velocity winds the loop up and commands a reversal); then |V_sp| <= v_max, and
slewed at most track_slew_m_s2 (0.8 a_max) per second; the integral held (conditional
anti-windup) while any limit binds: PX4 does not
limit a step's acceleration (its tilt limit allows about 9 m/s2 and more with drag), so
the ground station's setpoints must. Arrays (n, 2), NED m/s.
"""

from __future__ import annotations

import numpy as np


def track(v_out: np.ndarray, vel: np.ndarray, integ: np.ndarray, sp_prev: np.ndarray, g,
          dt_s: float, fresh: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(setpoint (n, 2), next integral (n, 2)) for V_out (n, 2), measured velocity vel
    (n, 2) and the last setpoint sp_prev (n, 2); gains g.track_kp, g.track_ki_1_s, caps
    g.track_max_m_s and g.v_max, slew g.track_slew_m_s2 (gcs.control.step.Gains); fresh
    (n,) bool: whose velocity sample is fresh (default all). Gains of zero send V_out, slewed."""
    err = v_out - vel
    corr = g.track_kp * err + integ
    c = np.linalg.norm(corr, axis=1, keepdims=True)
    held = c > g.track_max_m_s
    corr = np.where(held, corr * (g.track_max_m_s / np.maximum(c, 1e-9)), corr)
    if fresh is not None:
        stale = ~np.asarray(fresh, bool)[:, None]
        corr, held = np.where(stale, 0.0, corr), held | stale
    sp = v_out + corr
    s = np.linalg.norm(sp, axis=1, keepdims=True)
    over = held | (s > g.v_max)
    sp = np.where(s > g.v_max, sp * (g.v_max / np.maximum(s, 1e-9)), sp)
    step = sp - sp_prev
    n = np.linalg.norm(step, axis=1, keepdims=True)
    slewed = n > g.track_slew_m_s2 * dt_s
    sp = sp_prev + step * np.minimum(1.0, g.track_slew_m_s2 * dt_s / np.maximum(n, 1e-12))
    integ = np.where(over | slewed, integ, integ + g.track_ki_1_s * err * dt_s)   # held while either limit binds
    return sp, integ
