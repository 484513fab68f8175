"""gcs.sim.simulate's loop in numpy: px4wire.physics.step on the 1 ms physics step, the
numpy control tick of tests/oracle/control.py every control period, the tracking stage and
the guards on the setpoint, from the same set-up and the same draws (gcs.sim.prepare_run).
tests/test_sim.py holds the compiled loop (gcs.sim._kernel) to it."""

from __future__ import annotations

import numpy as np

from gcs.sim import prepare_run
from gcs.sim.result import SimResult
from px4wire import physics
from tests.oracle import control as oracle


def simulate(mission, method: str = "improved", **kw) -> SimResult:
    """gcs.sim.simulate's result (the same arguments), flown by this loop."""
    r = prepare_run(mission, method, **kw)
    n, leader, m = len(r.alt), r.leader, r.mission
    rec: dict[str, list] = {k: [] for k in ("t", "pos", "vel", "cmd", "zeta", "cross", "moving", "avoid")}
    max_acc = np.zeros(n)
    pos_sp = np.column_stack([np.full((n, 2), np.nan), -r.alt])        # altitude held, velocity flown
    sig_p, sig_v = r.sigmas
    sp, integ = r.v_out.copy(), np.zeros(n)
    dt_ctrl = r.every * r.dt
    for k in range(r.steps + 1):
        t = k * r.dt
        if k % r.every == 0:
            r.events_until(t)                                            # pop-ups known: re-plan
            if (k // r.every) % r.level_every == 0:
                r.cst, arrived = r.decide(t, r.state.pos_ned_m[:, :2].copy(), r.state.vel_ned_m_s[:, :2].copy(), r.cst)
                if arrived:
                    break
            meas_p = r.state.pos_ned_m[:, :2] + r.rng.normal(0.0, sig_p, (n, 2))   # the draws: positions,
            meas_v = r.state.vel_ned_m_s[:, :2] + r.rng.normal(0.0, sig_v, (n, 2))  # then velocities
            r.v_out, r.cst, diag = oracle.step(t, meas_p, meas_v, r.cst, r.tables, r.obs, r.g, m.adjacency,
                                               r.offsets, leader, dt_ctrl, r.method)
            true_p = r.state.pos_ned_m[:, :2]
            rec["t"].append(t)
            rec["pos"].append(true_p.copy())
            rec["vel"].append(r.state.vel_ned_m_s[:, :2].copy())
            rec["cmd"].append(r.v_out.copy())
            rec["zeta"].append(oracle.zeta_of(true_p, leader, r.tables.tangents[leader, r.cst.idx[leader]],
                                              r.offsets, m.adjacency))
            rec["cross"].append(diag.cross_track_m.copy())
            rec["moving"].append(r.obs.moving_at(t))
            rec["avoid"].append(np.linalg.norm(r.cst.w_avoid_m_s, axis=1))
            sp, integ = oracle.track(r.v_out, meas_v, integ, sp, r.g, dt_ctrl)    # the setpoint sent,
            sp = oracle.guard(t, sp, meas_p, meas_v, r.obs, r.g)                   # guarded again
        if k == r.steps:
            break
        new = physics.step(r.state, physics.Command(pos_sp, np.column_stack([sp, np.zeros(n)])), r.dt, r.vp,
                           wind_ned_m_s=r.wind)
        max_acc = np.maximum(max_acc, np.linalg.norm(new.vel_ned_m_s[:, :2] - r.state.vel_ned_m_s[:, :2], axis=1)
                             / r.dt)
        r.state = new
    res = r.res
    res.t_s = np.array(rec["t"])
    for key, attr in (("pos", "pos_m"), ("vel", "vel_m_s"), ("cmd", "cmd_m_s"), ("zeta", "zeta_m"),
                      ("cross", "cross_m"), ("moving", "moving_m"), ("avoid", "avoid_m_s")):
        setattr(res, attr, np.array(rec[key]))
    res.max_accel_m_s2 = max_acc
    return res
