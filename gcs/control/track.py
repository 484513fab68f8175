"""Velocity tracking: the setpoint sent to the vehicle so that its measured velocity
follows V_out (not part of the paper; docs/px4-behaviour.md, "Velocity tracking in the ground station").

PX4's velocity loop undershoots a step and creeps to it for seconds (its integrator
against drag; docs/px4-behaviour.md): a vehicle commanded 5 m/s flies about 3.2 m/s for
the first seconds. The paper's laws assume the vehicle flies V_out (eq. 1-2), so the
ground station closes a PI loop on the measured velocity around PX4's:

    V_sp = V_out + k_p (V_out - v) + I,    I' = k_i (V_out - v)

capped to |V_sp| <= v_max, with the integral held (conditional anti-windup) while the
cap binds, then slewed at most a_max per second from the last setpoint: PX4 does not
limit a step's acceleration (its tilt limit allows about 9 m/s2 and more with drag), so
the ground station's setpoints must. Arrays (n, 2), NED m/s.
"""

from __future__ import annotations

import numpy as np


def track(v_out: np.ndarray, vel: np.ndarray, integ: np.ndarray, sp_prev: np.ndarray, g,
          dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(setpoint (n, 2), next integral (n, 2)) for V_out (n, 2), measured velocity vel
    (n, 2) and the last setpoint sp_prev (n, 2); gains g.track_kp, g.track_ki_1_s, cap
    g.v_max, slew g.a_max (gcs.control.step.Gains). Gains of zero send V_out, slewed."""
    err = v_out - vel
    sp = v_out + g.track_kp * err + integ
    s = np.linalg.norm(sp, axis=1, keepdims=True)
    over = s > g.v_max
    sp = np.where(over, sp * (g.v_max / np.maximum(s, 1e-9)), sp)
    integ = np.where(over, integ, integ + g.track_ki_1_s * err * dt_s)
    step = sp - sp_prev
    n = np.linalg.norm(step, axis=1, keepdims=True)
    sp = sp_prev + step * np.minimum(1.0, g.a_max * dt_s / np.maximum(n, 1e-12))
    return sp, integ
