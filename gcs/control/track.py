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

from gcs.control.avoid import EPS, cap_norm

if TYPE_CHECKING:
    from gcs.control.step import Gains

MIN_SPEED_M_S = 0.1          # below this V_out has no direction to track along


def track(v_out: np.ndarray, vel: np.ndarray, integ: np.ndarray, sp_prev: np.ndarray, g: Gains,
          dt_s: float, fresh: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(setpoint (n, 2), next integral (n,)) for V_out (n, 2), measured velocity vel
    (n, 2) and the last setpoint sp_prev (n, 2); gains g.track_kp, g.track_ki_1_s, caps
    g.track_max_m_s and g.v_max, slew g.track_slew_m_s2 (gcs.control.step.Gains); fresh
    (n,) bool: whose velocity sample is fresh (default all). Gains of zero send V_out, slewed."""
    speed = np.linalg.norm(v_out, axis=1)
    moving = speed > MIN_SPEED_M_S
    u = np.where(moving[:, None], v_out / np.where(moving, speed, 1.0)[:, None], 0.0)
    err = np.where(moving, speed - np.sum(vel * u, axis=1), 0.0)
    raw = g.track_kp * err + integ
    corr = np.clip(raw, -g.track_max_m_s, g.track_max_m_s)
    held = (raw != corr) | ~moving
    if fresh is not None:
        stale = ~np.asarray(fresh, bool)
        corr, held = np.where(stale, 0.0, corr), held | stale
    sp = v_out + corr[:, None] * u
    # V_out too small to give a direction (a stop): the whole velocity is tracked, P only;
    # else PX4's integrator, wound up against drag, creeps the vehicle on for seconds
    still = ~moving if fresh is None else ~moving & ~stale
    stop = cap_norm(g.track_kp * (v_out - vel), g.track_max_m_s)
    sp = np.where(still[:, None], v_out + stop, sp)
    s = np.linalg.norm(sp, axis=1)
    over = s > g.v_max
    sp = np.where(over[:, None], sp * (g.v_max / np.maximum(s, EPS))[:, None], sp)
    step = sp - sp_prev
    n = np.linalg.norm(step, axis=1)
    slewed = n > g.track_slew_m_s2 * dt_s
    sp = sp_prev + step * np.minimum(1.0, g.track_slew_m_s2 * dt_s / np.maximum(n, EPS))[:, None]
    integ = np.where(held | over | slewed, integ, integ + g.track_ki_1_s * err * dt_s)
    return sp, integ

