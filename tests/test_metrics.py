"""gcs.sim.metrics on hand-made runs: convergence that holds, clearance to safe radii
(negative inside), violations named, accelerations before any cap."""

from types import SimpleNamespace

import numpy as np

from gcs.sim import metrics
from tests.conftest import PAPER


def test_convergence_is_the_time_after_which_the_error_stays_under_the_threshold():
    t = np.arange(0.0, 10.0, 1.0)
    err = np.array([5, 1, 1, 1, 3, 1, 1, 1, 1, 1], float)      # under at 1 s, back over at 4 s
    assert metrics.convergence_time(t, err) == 1.0                # the old reading: first 2 s under
    assert metrics.convergence_after(t, err) == 5.0               # the honest one: under for good from 5 s
    assert metrics.convergence_after(t, np.r_[err[:-1], 4.0]) is None


def _run(m, pos, moving=None):
    t = np.arange(len(pos)) * 0.1
    vel = np.gradient(pos, 0.1, axis=0)
    return SimpleNamespace(t_s=t, pos_m=pos, vel_m_s=vel, cmd_m_s=vel, zeta_m=np.zeros_like(pos),
                           cross_m=np.zeros(pos.shape[:2]), moving_m=np.zeros((len(t), len(m.moving_obstacles), 2))
                           if moving is None else moving, avoid_m_s=None, max_accel_m_s2=np.zeros(pos.shape[1]),
                           events=[], control_rate_hz=10.0, seed=0)


def test_clearance_is_to_the_safe_radius_and_a_violation_is_named():
    from gcs import mission

    m = mission.load(PAPER)
    o1 = next(o for o in m.obstacles if o.id == "O1")
    n = len(m.vehicles)
    pos = np.tile(np.array([[[10.0, 190.0]]]), (20, n, 1)) + np.arange(n)[None, :, None] * np.array([0.0, -30.0])
    pos[10, 0] = np.asarray(o1.center_m) + [o1.safe_radius_m - 1.5, 0.0]      # UAV1 1.5 m inside O1's safe radius
    res = _run(m, pos)
    c = metrics.clearances(res, m)
    assert abs(c["O1"][0] + 1.5) < 1e-9
    assert all(c["O1"][1:] > 0)
    found = metrics.violations(res, m)
    assert found == ["UAV1 inside O1's safe radius by 1.50 m"]
    summary = metrics.method_metrics(res, m, settle_s=0.0)
    assert summary["violations"] == 1
    assert summary["vehicles"]["UAV1"]["clearance_m"]["O1"] == -1.5
    # the jump into O1 and out again is an acceleration nobody capped, and it shows
    assert summary["vehicles"]["UAV1"]["max_achieved_accel_m_s2"] > 100.0


def test_a_flight_shorter_than_a_second_has_no_steady_leg_and_no_error():
    """An abort 0.9 s into the formation (a fault test's flight) still gets its metrics."""
    from gcs import mission

    m = mission.load(PAPER)
    n = len(m.vehicles)
    pos = np.tile(np.array([[[10.0, 190.0]]]), (46, n, 1)) + np.arange(n)[None, :, None] * np.array([0.0, -30.0])
    res = _run(m, pos)
    res.t_s = np.arange(46) * 0.02
    assert not metrics.steady(res, m).any()
    assert metrics.method_metrics(res, m, settle_s=0.0)["vehicles"]["UAV1"]["steady_error_max_m"] is None


def test_a_run_that_ends_before_settling_has_no_settled_figures_and_is_not_an_error(paper_mission):
    """A sweep cut short (--duration 5 with the default 10 s settling) used to end in a
    traceback: the max over no samples. The after-settling figures are None, the row is fine."""
    from gcs.sim import simulate, sweep

    res = simulate(paper_mission, "improved", duration_s=5.0)
    v = metrics.method_metrics(res, paper_mission, settle_s=10.0)["vehicles"]["UAV2"]
    assert v["formation_error_rms_m"] is None and v["formation_error_max_m"] is None and v["cross_track_rms_m"] is None
    assert v["formation_error_rms_whole_m"] > 0
    row = sweep.run_one(sweep.RunSpec(str(PAPER), 0, "improved", duration_s=5.0))
    assert row["error"] == "" and row["arrived"] == 0 and row["follower_err_rms_whole_m"] > 0
