"""Velocity tracking: the setpoint sent to the vehicle so that its measured velocity
follows V_out (not part of the paper; docs/px4-behaviour.md, "Velocity tracking in the ground station").

PX4's velocity loop undershoots a step and creeps to it for seconds (its integrator
against drag; docs/px4-behaviour.md): a vehicle commanded 5 m/s flies about 3.2 m/s for
the first seconds. The paper's laws assume the vehicle flies V_out (eq. 1-2), so the
ground station closes a PI loop on the measured speed along V_out around PX4's:

    e = |V_out| - v . u,   V_sp = V_out + (k_p e + I) u,   I' = k_i e,   u = V_out / |V_out|

Only the speed is tracked: the direction is closed by L1 on the measured positions, and a
correction across V_out in a turn would add its authority to the turn's own lateral
acceleration. The correction is capped at track_max_m_s (the undershoot it makes up is
about a third of the speed); when V_out is too small to have a direction (a stop) the
whole velocity vector is tracked, proportional only; none is applied for a vehicle whose velocity sample is
stale (acting on an old velocity winds the loop up and commands a reversal); then
|V_sp| <= v_max, slewed at most track_slew_m_s2 (0.8 a_max) per second; the integral is
held (conditional anti-windup) while any limit binds. Arrays (n, 2) NED m/s; I (n,).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from gcs.control.step import Gains

MIN_SPEED_M_S = 0.1          # below this V_out has no direction to track along


def track(v_out: np.ndarray, vel: np.ndarray, integ: np.ndarray, sp_prev: np.ndarray, g: Gains,
          dt_s: float, fresh: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(setpoint (n, 2), next integral (n,)) for V_out (n, 2), measured velocity vel
    (n, 2) and the last setpoint sp_prev (n, 2); gains g.track_kp, g.track_ki_1_s, caps
    g.track_max_m_s and g.v_max, slew g.track_slew_m_s2 (gcs.control.step.Gains); fresh
    (n,) bool: whose velocity sample is fresh (default all). Gains of zero send V_out,
    slewed. Compiled (gcs.control._kernel.track_kernel), the loop gcs.sim runs too."""
    from gcs.control._kernel import track_kernel

    n = len(v_out)
    sp = np.array(sp_prev, float, order="C")
    out_i = np.array(integ, float, order="C")
    ok = np.ones(n, np.bool_) if fresh is None else np.ascontiguousarray(fresh, np.bool_)
    track_kernel(np.ascontiguousarray(v_out, float), np.ascontiguousarray(vel, float), out_i, g.record, float(dt_s),
                 ok, sp)
    return sp, out_i
