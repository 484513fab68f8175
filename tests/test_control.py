"""Each control law on its own (eq. 17-25): the laws' properties on the numpy oracle
(tests/oracle/control.py, held to the compiled kernel by tests/test_kernel_equivalence.py),
and the product's step, guard and tracking stage where they are called whole."""

import numpy as np
import pytest

from gcs.control import avoid
from gcs.control.step import CtrlState, Gains, Obstacles, control_step, initial_state
from gcs.planning.formation import follower_tables, from_sf
from gcs.planning.hermite import HermitePath
from tests.oracle import control as oracle


def fly_l1(points, pos, course, speed=5.0, l1=15.0, a_max=5.0, dt=0.02, seconds=40.0):
    """A point vehicle that flies exactly its commanded course (the L1 law alone)."""
    tab = points[None]
    idx = np.array([0])
    pos = np.array([pos], float)
    course = np.array([course], float)
    track = []
    for _ in range(int(seconds / dt)):
        idx, cross = oracle.progress(tab, pos, idx)
        ref = oracle.l1_point(tab, pos, idx, cross, l1)
        course = course + oracle.course_rate(course, np.array([speed]), pos, ref, a_max) * dt
        pos = pos + speed * dt * np.stack([np.cos(course), np.sin(course)], axis=1)
        track.append((pos[0].copy(), cross[0]))
    return track


def test_l1_converges_onto_a_straight_line_from_an_offset():
    line = np.stack([np.linspace(0, 400, 801), np.zeros(801)], axis=1)     # due north along east = 0
    track = fly_l1(line, (0.0, 12.0), course=0.3)
    east = np.array([p[1] for p, _ in track])                              # the true offset from the line
    assert east[0] > 10 and np.abs(east[-200:]).max() < 0.1


def test_l1_converges_onto_a_circle_from_an_offset():
    r = 40.0
    a = np.linspace(0, 4 * np.pi, 2000)
    circle = np.stack([r * np.sin(a), r - r * np.cos(a)], axis=1)         # clockwise from above
    track = fly_l1(circle, (0.0, -8.0), course=0.0, seconds=60.0)
    late = np.array([p for p, _ in track[-500:]])
    radius = np.linalg.norm(late - [0.0, r], axis=1)
    assert np.abs(radius - r).max() < 1.0                                  # on the circle (L1 cuts a little)


def test_coordinator_slows_a_vehicle_ahead_and_speeds_one_behind():
    v_d = np.array([[5.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    v_r = oracle.coordinated(v_d, np.array([3.0, -3.0, 0.0]), 2.0)
    speeds = np.linalg.norm(v_r, axis=1)
    assert speeds[0] < 5.0 < speeds[1] and speeds[2] == pytest.approx(5.0)
    assert speeds[0] > 3.0 and speeds[1] < 7.0                             # within (v - dv, v + dv), eq. 19
    np.testing.assert_allclose(v_r[:, 0] * v_d[:, 1] - v_r[:, 1] * v_d[:, 0], 0.0)   # along V_d
    f = oracle.sigmoid(np.array([-50.0, -1.0, 0.0, 1.0, 50.0]))
    assert f[2] == 0.0 and np.all(np.diff(f) > 0) and np.all(np.abs(f) <= 1.0)


def test_repulsion_is_the_negative_gradient_of_eq20():
    rng = np.random.default_rng(3)
    for _ in range(50):
        delta = rng.uniform(-14, 14, 2)
        d = np.linalg.norm(delta)
        if not 5.3 < d < 14.7:
            continue
        f = oracle.field(delta, 5.0, 15.0, 1.5, 4.0)
        h = 1e-6
        grad = np.array([(oracle.potential(delta + e, 5.0, 15.0, 1.5, 4.0) - oracle.potential(delta - e, 5.0, 15.0, 1.5,
                                                                                            4.0))
                         / (2 * h) for e in (np.array([h, 0]), np.array([0, h]))])
        np.testing.assert_allclose(f, -grad, rtol=1e-5, atol=1e-9)
    assert np.all(oracle.field(np.array([16.0, 0.0]), 5.0, 15.0, 1.0, 4.0) == 0)


def test_ninety_degree_rule_crossing_sends_the_vehicle_behind():
    """Obstacle moving east; the vehicle south of it and a little ahead along its track,
    heading north for a target far north."""
    v_b = np.array([0.0, 4.0])
    rel = np.array([[-30.0, 5.0]])                                        # vehicle - obstacle
    u = oracle.field(rel, 25.0, 40.0, 1.0, 10.0)
    assert u[0] @ v_b > 0                                                  # plain: pushed along the track
    for rule in ("front", "printed"):
        un = oracle.rule_of_90_degrees(u, np.array([[5.0, 0.0]]), v_b, np.array([[1.0, 0.0]]), rule, "behind")
        assert un[0] @ v_b < 0, rule                                      # behind the obstacle
        assert np.linalg.norm(un) == pytest.approx(np.linalg.norm(u))
    # eq. 24's own angle test turns it the other way here: along the track, in front
    printed = oracle.rule_of_90_degrees(u, np.array([[5.0, 0.0]]), v_b, np.array([[1.0, 0.0]]), "front", "printed")
    assert printed[0] @ v_b > 0


def test_ninety_degree_rule_head_on_sidesteps_where_the_printed_test_does_not():
    v_b = np.array([-4.0, 0.0])                                           # coming south, at the vehicle
    for side in (3.0, -3.0):
        rel = np.array([[-35.0, side]])
        u = oracle.field(rel, 25.0, 40.0, 1.0, 10.0)
        along = u[0] @ v_b / (np.linalg.norm(u) * 4.0)
        assert along > 0.99                                                # plain: shoved back along the track
        un = oracle.rule_of_90_degrees(u, np.array([[5.0, 0.0]]), v_b, np.array([[1.0, 0.0]]), "front", "behind")
        assert abs(un[0] @ v_b) / (np.linalg.norm(un) * 4.0) < 0.1          # sideways ...
        assert np.sign(un[0, 1]) == np.sign(side)                          # ... away from the track
        printed = oracle.rule_of_90_degrees(u, np.array([[5.0, 0.0]]), v_b, np.array([[1.0, 0.0]]), "printed")
        np.testing.assert_allclose(printed, u)                             # eq. 23 as printed never acts here


def test_the_formation_error_is_eq15_one_vehicle_at_a_time():
    """The compiled eq. 15-16 (gcs.control._kernel.formation_error, what gcs fly and gcs sim
    record) and the oracle's, against the sum written out per vehicle."""
    from gcs.control._kernel import formation_error

    rng = np.random.default_rng(8)
    n = 7
    pos = rng.uniform(-50, 50, (n, 2))
    t = np.array([np.cos(0.7), np.sin(0.7)])
    offsets = rng.uniform(-20, 20, (n, 2))
    offsets[0] = 0
    a = (rng.random((n, n)) < 0.6).astype(float)
    np.fill_diagonal(a, 0)
    a[np.arange(n), (np.arange(n) + 1) % n] = 1.0                           # everybody hears somebody
    zeta = np.empty((n, 2))
    formation_error(pos, 0, float(t[0]), float(t[1]), offsets, a, zeta)
    np.testing.assert_allclose(oracle.zeta_of(pos, 0, t, offsets, a), zeta, atol=1e-9)
    for i in range(n):                                                     # eq. 15, one vehicle at a time
        def D(k):
            return np.array([(pos[k] - pos[0]) @ t, (pos[k] - pos[0]) @ np.array([-t[1], t[0]])])

        s = sum(a[i, j] * (D(j) - (offsets[j] - offsets[i])) for j in range(n))
        np.testing.assert_allclose(zeta[i], D(i) - s / a[i].sum(), atol=1e-9)
    np.testing.assert_allclose(from_sf(pos @ oracle.sf_frame(t).T, t), pos, atol=1e-9)   # eq. 13's R(lambda) inverts it


def _gains(**kw):
    base = dict(v_des=5.0, v_min=0.0, v_max=10.0, a_max=5.0, delta_v=2.0, l1_m=15.0, coord_gain_1_m=1.0,
                rep_b=1.0, rep_c_m=5.0, rep_r_min_m=5.0, rep_r_max_m=15.0, obs_b=1.0, obs_c_m=10.0, mov_b=50.0,
                mov_c_m=10.0, leak_tau_s=1.0, mass_factor=1.0, kp_traditional=0.5)
    base.update(kw)
    return Gains(**base)


def test_control_step_is_per_vehicle_independent_of_ordering_and_respects_limits():
    """The vectorised step equals itself on a permuted swarm (no vehicle sees another's row
    except through the declared couplings), and V_out keeps the speed and rate limits."""
    leader = HermitePath.through(np.array([[0.0, 0.0], [60.0, 40.0], [150.0, 60.0], [220.0, 160.0]]))
    offsets = np.array([[0.0, 0.0], [0.0, -20.0], [0.0, 20.0], [-20.0, 0.0]])
    tables = follower_tables(leader, offsets)
    rng = np.random.default_rng(4)
    pos = tables.points_m[:, 40] + rng.normal(0, 3, (4, 2))
    vel = rng.normal(0, 2, (4, 2)) + [3, 2]
    obs = Obstacles(np.array([[60.0, 60.0]]), np.array([5.0]), np.array([30.0]), np.array([[80.0, 20.0]]),
                    np.array([[-2.0, 2.0]]), np.array([25.0]), np.array([40.0]))
    g = _gains()
    adj = np.ones((4, 4)) - np.eye(4)
    st = initial_state(tables, pos, vel)
    v1, st1, d1 = control_step(3.0, pos, vel, st, tables, obs, g, adj, offsets, 0, 0.02)
    perm = np.array([2, 0, 3, 1])
    tab_p = type(tables)(tables.points_m[perm], tables.tangents[perm], tables.s_m, tables.leader,
                         tuple(tables.curves[k] for k in perm), tables.folded[perm])
    st_p = CtrlState(*(a[perm] for a in st))
    v2, _, d2 = control_step(3.0, pos[perm], vel[perm], st_p, tab_p, obs, g, adj[np.ix_(perm, perm)],
                             offsets[perm], int(np.flatnonzero(perm == 0)[0]), 0.02)
    np.testing.assert_allclose(v2, v1[perm], atol=1e-9)
    np.testing.assert_allclose(d2.zeta_sf_m, d1.zeta_sf_m[perm], atol=1e-9)
    assert np.all(np.linalg.norm(v1, axis=1) <= g.v_max + 1e-9)
    assert np.all(np.linalg.norm(v1 - st.v_out_m_s, axis=1) <= g.a_max * 0.02 + 1e-9)
    vt, _, _ = control_step(3.0, pos, vel, st, tables, obs, g, adj, offsets, 0, 0.02, "traditional")
    assert vt.shape == (4, 2) and np.all(np.isfinite(vt))
    with pytest.raises(ValueError, match="unknown method"):
        control_step(3.0, pos, vel, st, tables, obs, g, adj, offsets, 0, 0.02, "magic")


def test_follower_paths_share_the_parameter_and_smooth_a_fold():
    # a 30 m radius turn to the right: the +40 m (inside) offset would fold
    a = np.linspace(0, np.pi, 40)
    pts = np.stack([30 * np.sin(a), 30 - 30 * np.cos(a)], axis=1)
    pts = np.vstack([[[-60.0, 0.0]], pts, [[-60.0, 60.0]]])
    leader = HermitePath.through(pts)
    tables = follower_tables(leader, np.array([[0.0, 0.0], [0.0, -20.0], [0.0, 40.0]]))
    assert tables.points_m.shape[:2] == (3, len(tables.s_m))
    k = len(tables.s_m) // 5
    straight = ~tables.folded[2]
    lead_pt, lead_t = tables.points_m[0, k], tables.tangents[0, k]
    np.testing.assert_allclose(oracle.sf_frame(lead_t) @ (tables.points_m[1, k] - lead_pt), [0, -20], atol=1e-6)
    assert tables.folded[2].any() and not tables.folded[1].any()
    step = np.diff(tables.points_m[2], axis=0)
    assert straight.sum() > 0 and np.linalg.norm(step, axis=1).max() < 5.0   # no jump
    turn = np.einsum("ij,ij->i", step[1:], step[:-1])
    assert np.all(turn > 0)                                                # no reversal: the loop is gone
    raw = tables.points_m[0] + from_sf(np.array([[0.0, 40.0]]), tables.tangents[0])
    raw_step = np.diff(raw, axis=0)
    assert np.any(np.einsum("ij,ij->i", raw_step[1:], raw_step[:-1]) < 0) or \
        np.any(np.einsum("ij,ij->i", raw_step, tables.tangents[0, 1:]) < 0)   # unsmoothed, it would loop


def test_braking_guard_stops_a_vehicle_at_v_max_before_the_safe_radius():
    """Straight at an obstacle at 10 m/s through the stub's velocity loop (tau 0.8 s,
    a_max 5): the guarded command keeps the vehicle outside the safe radius, and a
    vehicle passing tangentially keeps its speed."""
    from px4wire import physics

    centre, r_safe = np.array([[50.0, 0.0]]), np.array([7.0])
    vp = physics.VehicleParams.paper(a_max_m_s2=5.0, v_max_m_s=10.0)
    st = physics.State(np.array([[0.0, 0.0, -10.0]]), np.array([[10.0, 0.0, 0.0]]))
    cmd_prev = np.array([[10.0, 0.0]])
    closest = np.inf
    for _ in range(400):                                   # 8 s at 50 Hz
        v = oracle.brake(np.array([[10.0, 0.0]]), st.pos_ned_m[:, :2], st.vel_ned_m_s[:, :2], centre, r_safe,
                                2.5, 0.8)
        cmd_prev = cmd_prev + oracle.cap(v - cmd_prev, 5.0 * 0.02)
        for _ in range(20):
            st = physics.step(st, physics.Command.velocity(np.column_stack([cmd_prev, [0.0]])), 0.001, vp)
        closest = min(closest, np.linalg.norm(st.pos_ned_m[0, :2] - centre[0]))
    assert 7.0 < closest < 9.0, closest                   # stopped outside, and not far off
    side = oracle.brake(np.array([[0.0, -10.0]]), np.array([[50.0, -8.0]]), np.array([[0.0, -10.0]]), centre,
                               r_safe, 2.5, 0.8)
    assert np.allclose(side, [[0.0, -10.0]])             # moving away: untouched
    graze = oracle.brake(np.array([[10.0, 0.0]]), np.array([[42.0, -9.0]]), np.array([[10.0, 0.0]]), centre,
                                r_safe, 2.5, 0.8)
    assert np.linalg.norm(graze) > 5.0 and graze[0, 1] < 0.0     # slides round, not stopped


def test_the_shared_rate_is_each_paths_arc_length_per_leader_metre():
    """On a circle of radius 60 m turning right, an offset path 20 m to the right (inside)
    runs at 40/60 of the leader's arc length per metre, one 20 m to the left at 80/60:
    the speeds that keep the shared parameter together (speed_rule "shared_rate")."""
    a = np.linspace(0.0, np.pi / 2, 40)
    circle = np.column_stack([60.0 * np.sin(a), 60.0 * (1.0 - np.cos(a))])      # north, east: turning right
    tables = follower_tables(HermitePath.through(circle), np.array([[0.0, 0.0], [0.0, 20.0], [0.0, -20.0]]))
    mid = tables.rate[:, 20:-20]
    np.testing.assert_allclose(mid[0], 1.0, atol=0.02)
    np.testing.assert_allclose(mid[1], 40.0 / 60.0, atol=0.03)
    np.testing.assert_allclose(mid[2], 80.0 / 60.0, atol=0.03)


@pytest.mark.parametrize("tail_m", [3.0, 12.0, 40.0])
def test_a_fold_near_the_end_is_bridged_forward_without_a_hook(tail_m):
    # a 15 m radius right turn, then tail_m of straight to the goal: the +20 m (inside)
    # offset folds, and past the fold comes back behind where it folded
    a = np.linspace(0, np.pi / 2, 20)
    arc = np.stack([50 + 15 * np.sin(a), 15 - 15 * np.cos(a)], axis=1)
    pts = np.vstack([[[0.0, 0.0]], arc, [[65.0, 15.0 + tail_m]]])
    tables = follower_tables(HermitePath.through(pts), np.array([[0.0, 0.0], [0.0, 20.0]]))
    assert tables.folded[1].any()

    def turning_deg(p):                          # total heading change along a polyline
        d = np.diff(p, axis=0)
        d = d[np.linalg.norm(d, axis=1) > 1e-9]
        return np.degrees(np.abs(np.diff(np.unwrap(np.arctan2(d[:, 1], d[:, 0])))).sum())

    assert turning_deg(tables.points_m[0]) == pytest.approx(90, abs=5)
    # a hook back adds about 180 degrees of turning, a loop 360; with the goal slot 3 m
    # behind the approach line some extra turning is geometry's, not a hook
    assert turning_deg(tables.points_m[1]) < (135 if tail_m < 10 else 110)


def test_the_guard_on_the_setpoint_takes_out_the_approach_the_tracking_stage_adds(paper_mission):
    """A vehicle sliding past an obstacle, slower than V_out: the tracking stage's speed
    correction along V_out scales V_out's (guarded) approach up with it; the guard on
    the setpoint (gcs.control.step.guard, and the oracle's alike) takes it back to what
    the braking distance allows, and leaves the part along the obstacle's edge."""
    from dataclasses import replace

    from gcs.control.step import guard
    from gcs.control.track import track

    g = replace(Gains.of(paper_mission), separation_m=0.0)
    obs = Obstacles(np.array([[0.0, 11.0]]), np.array([9.0]), np.array([30.0]), np.zeros((0, 2)), np.zeros((0, 2)),
                    np.zeros(0), np.zeros(0))
    pos, vel = np.array([[0.0, 0.0]]), np.array([[3.0, 0.5]])        # the obstacle's centre is east, 11 m
    v_out = guard(0.0, np.array([[6.0, 3.0]]), pos, vel, obs, g)
    allowed = v_out[0, 1]                                           # the approach the guard allows here
    assert 0.0 < allowed < 3.0
    sp, integ = v_out.copy(), np.zeros(1)
    for _ in range(25):                                             # 0.5 s of a vehicle that lags
        sp, integ = track(v_out, vel, integ, sp, g, 0.02)
    assert sp[0, 1] > allowed + 0.3                                  # tracking adds approach
    for which in (guard, oracle.guard):
        out = which(0.0, sp, pos, vel, obs, g)
        assert out[0, 1] <= allowed + 1e-9 and out[0, 0] == pytest.approx(sp[0, 0]), which


def test_inside_its_gap_the_guard_commands_the_way_out():
    """Inside the guard's gap (safe radius + 0.5 m) the approach allowed is negative: the
    command gets an outward part of guard_recover_1_s per metre inside, at most
    RECOVER_MAX_M_S; the gap counts from the nearer of where the vehicle is and where it
    will be (a vehicle held on the edge while it slides along it is not let off because
    its tangent leaves the circle); outside the gap nothing changes."""
    centre, r = np.array([[0.0, 0.0]]), np.array([9.0])
    along = np.array([[0.0, 4.0]])                                 # square to the radius
    pos = np.array([[-9.0, 0.0]])                                  # 9 m south: 0.5 m inside the gap
    for k in (0.0, 2.0):
        out = oracle.brake(along, pos, np.zeros((1, 2)), centre, r, 2.5, 0.8, recover_1_s=k)
        assert out[0] == pytest.approx([-0.5 * k, 4.0])             # outward is -north here
    deep = oracle.brake(along, np.array([[-4.0, 0.0]]), np.zeros((1, 2)), centre, r, 2.5, 0.8, recover_1_s=2.0)
    assert deep[0] == pytest.approx([-avoid.RECOVER_MAX_M_S, 4.0])
    sliding = oracle.brake(along, pos, np.array([[0.0, 6.0]]), centre, r, 2.5, 0.8, recover_1_s=2.0)
    assert sliding[0] == pytest.approx([-1.0, 4.0])                 # its tangent point is 10.2 m out: the edge counts
    clear = oracle.brake(along, np.array([[-12.0, 0.0]]), np.zeros((1, 2)), centre, r, 2.5, 0.8, recover_1_s=2.0)
    assert clear[0] == pytest.approx(along[0])


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_guard_equals_the_oracles(seed):
    """gcs.control.step.guard (compiled) against the oracle's: random swarms among static and
    moving obstacles, separation on and off, guard off a no-op."""
    from dataclasses import replace

    from gcs.control.step import guard

    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(2, 9))
    pos, vel, v = rng.normal(0, 15, (n, 2)), rng.normal(0, 4, (n, 2)), rng.normal(0, 6, (n, 2))
    obs = Obstacles(rng.normal(0, 20, (3, 2)), rng.uniform(3, 8, 3), rng.uniform(20, 40, 3), rng.normal(0, 30, (2, 2)),
                    rng.normal(0, 3, (2, 2)), np.array([25.0, 10.0]), np.array([40.0, 30.0]))
    for sep, on, recover in ((6.0, True, 2.0), (0.0, True, 0.0), (6.0, False, 2.0), (6.0, True, 50.0)):
        g = replace(_gains(), separation_m=sep, guard=on, guard_recover_1_s=recover)
        a = oracle.guard(3.0, v, pos, vel, obs, g)
        b = guard(3.0, v, pos, vel, obs, g)
        np.testing.assert_allclose(b, a, atol=1e-9)
        assert on or np.array_equal(a, v)
    assert not np.allclose(guard(3.0, v, pos, vel, obs, replace(_gains(), separation_m=6.0)), v)   # it acts
    resp = rng.uniform(0.5, 2.5, n)                       # one response time per vehicle (gcs.control.response)
    a = oracle.guard(3.0, v, pos, vel, obs, _gains(), response_s=resp)
    np.testing.assert_allclose(guard(3.0, v, pos, vel, obs, _gains(), response_s=resp), a, atol=1e-9)
    for i in range(n):                                    # each vehicle's row is the guard at its own time
        one = oracle.guard(3.0, v, pos, vel, obs, replace(_gains(), response_s=float(resp[i])))
        np.testing.assert_allclose(a[i], one[i], atol=1e-9)


def test_velocity_tracking_gets_the_px4_vehicle_to_v_out_and_slews_at_a_max(paper_mission):
    """gcs.control.track around the PX4-like vehicle: 4 s after V_out steps to 5 m/s the
    vehicle flies within 0.25 m/s of it (PX4's own loop alone: about 4.1 m/s), and the
    setpoint never changes faster than its slew limit, under a_max."""
    from dataclasses import replace

    from gcs.control.track import track
    from px4wire import physics

    g = Gains.of(paper_mission)
    speeds = {}
    for name, gains in (("tracked", g), ("plain", replace(g, track_kp=0.0, track_ki_1_s=0.0))):
        st = physics.cruising(physics.State(np.array([[0.0, 0.0, -10.0]]), np.zeros((1, 3))), physics.VehicleParams())
        sp, integ, steps = np.zeros((1, 2)), np.zeros(1), []
        for _ in range(200):                                    # 4 s at 50 Hz
            new_sp, integ = track(np.array([[5.0, 0.0]]), st.vel_ned_m_s[:, :2], integ, sp, gains, 0.02)
            steps.append(np.linalg.norm(new_sp - sp) / 0.02)
            sp = new_sp
            for _ in range(5):
                st = physics.step(st, physics.Command.velocity(np.column_stack([sp, [0.0]])), 0.004)
        speeds[name] = st.vel_ned_m_s[0, 0]
        assert max(steps) <= g.track_slew_m_s2 * (1 + 1e-9) and g.track_slew_m_s2 < g.a_max
        assert np.linalg.norm(sp) <= g.v_max + 1e-9
    assert abs(speeds["tracked"] - 5.0) < 0.25, speeds
    assert speeds["plain"] < 4.6, speeds


def test_velocity_tracking_does_not_act_on_a_stale_velocity(paper_mission):
    """A stale sample (a vehicle that seems stuck at 5.7 m/s while V_out is 0) gets no
    correction: the setpoint slews to V_out and the integral stays; a fresh one is capped
    at track_max_m_s, never the reversal that a wound-up loop would command."""
    from gcs.control.track import track

    g = Gains.of(paper_mission)
    v_out, vel, sp = np.zeros((2, 2)), np.array([[5.7, 3.0], [5.7, 3.0]]), np.array([[5.7, 3.0], [5.7, 3.0]])
    integ = np.zeros(2)
    for _ in range(100):                                        # 2 s of the same sample
        sp, integ = track(v_out, vel, integ, sp, g, 0.02, fresh=np.array([False, True]))
    np.testing.assert_allclose(sp[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(integ[0], 0.0)
    assert np.linalg.norm(sp[1]) <= g.track_max_m_s + 1e-9


def _fly_px4(command, pos0, vel0, seconds: float, obstacle=None):
    """PX4-like vehicles (px4wire.physics) under the tracking stage at 50 Hz, commanded
    command(t, pos (n, 2), vel (n, 2)) -> V_out (n, 2), which is rate-limited at a_max as
    control_step does; (T, n, 2) positions and the (T, 2) obstacle track (obstacle =
    (start, velocity) or None)."""
    from gcs.control.track import track
    from px4wire import physics

    g = _gains(track_kp=1.0, track_ki_1_s=1.0, track_slew_m_s2=4.0, track_max_m_s=3.0)
    vp = physics.VehicleParams()
    n = len(pos0)
    st = physics.cruising(physics.State(np.column_stack([pos0, np.full(n, -10.0)]),
                                        np.column_stack([vel0, np.zeros(n)])), vp)
    v_out, integ = np.array(vel0, float), np.zeros(n)
    sp = v_out.copy()
    dt, every = 0.01, 2                         # the stub's 100 Hz physics, 50 Hz control
    track_p, track_o = [], []
    for k in range(int(seconds / dt)):
        t = k * dt
        if k % every == 0:
            p, v = st.pos_ned_m[:, :2], st.vel_ned_m_s[:, :2]
            v_out = v_out + oracle.cap(command(t, p, v) - v_out, 5.0 * dt * every)
            sp, integ = track(v_out, v, integ, sp, g, dt * every)
            track_p.append(p.copy())
            track_o.append(np.zeros(2) if obstacle is None else obstacle[0] + t * obstacle[1])
        st = physics.step(st, physics.Command(np.column_stack([np.full((n, 2), np.nan), np.full(n, -10.0)]),
                                              np.column_stack([sp, np.zeros(n)])), dt, vp)
    return np.array(track_p), np.array(track_o)


ENCOUNTERS = {                   # obstacle (start, velocity) against a vehicle flying north at 5 m/s from 0
    "head_on": (np.array([200.0, 0.5]), np.array([-4.0, 0.0])),
    "cross_90": (np.array([100.0, -80.0]), np.array([0.0, 4.0])),
    "cross_135": (np.array([156.6, -56.6]), np.array([-2.83, 2.83])),
    "cross_45": (np.array([40.0, -60.0]), np.array([2.83, 2.83])),
}


@pytest.mark.parametrize("name", sorted(ENCOUNTERS))
def test_evasion_keeps_a_lagging_px4_vehicle_outside_the_safe_radius(name):
    """The conflict prediction (docs/avoidance.md §1) on the PX4-like vehicle: the conflict is seen early enough for
    a_max to clear R_min (25 m + the 2 m clearance); without it the vehicle flies through."""
    start, v_b = ENCOUNTERS[name]
    r_safe = 25.0

    def path(t, p, v):                         # fly north, back onto the line east = 0
        return np.column_stack([np.full(len(p), 5.0), -0.3 * p[:, 1]])

    def evading(t, p, v):
        return oracle.evade(path(t, p, v), p, start + t * v_b, v_b, r_safe + 2.0, 5.0, 0.8)

    for cmd, inside in ((path, True), (evading, False)):
        pos, obs = _fly_px4(cmd, np.zeros((1, 2)), np.array([[5.0, 0.0]]), 30.0, (start, v_b))
        closest = np.linalg.norm(pos[:, 0] - obs, axis=1).min()
        assert (closest < r_safe) == inside, (name, cmd.__name__, closest)


def test_evasion_passes_behind_a_crossing_obstacle_and_right_of_a_head_on_one():
    """The cone edge taken is the one behind the obstacle (the 90-degree rule's intent): in
    the 90-degree crossing the vehicle crosses the obstacle's track after it has gone by;
    head-on, where neither edge is behind, it turns right (east, flying north)."""
    def run(name):
        start, v_b = ENCOUNTERS[name]
        return _fly_px4(lambda t, p, v: oracle.evade(np.column_stack([np.full(len(p), 5.0), -0.3 * p[:, 1]]),
                                                           p, start + t * v_b, v_b, 27.0, 5.0, 0.8),
                        np.zeros((1, 2)), np.array([[5.0, 0.0]]), 30.0, (start, v_b))

    pos, obs = run("cross_90")
    k = np.flatnonzero(pos[:, 0, 0] >= ENCOUNTERS["cross_90"][0][0])[0]    # the vehicle reaches the track
    assert obs[k, 1] > pos[k, 0, 1] + 25.0                                 # the obstacle is past, to the east
    pos, obs = run("head_on")
    k = np.argmin(np.linalg.norm(pos[:, 0] - obs, axis=1))
    assert pos[k, 0, 1] - obs[k, 1] > 10.0                                 # passed it on the east side


def test_the_separation_guard_stops_two_vehicles_that_are_not_neighbours():
    """Eq. 22 repels graph neighbours only: two vehicles flying at each other with no edge
    between them close to 1 m without the guard, and stop outside the separation with it."""
    def command(guard):
        def c(t, p, v):
            want = np.array([[5.0, 0.0], [-5.0, 0.0]])
            if not guard:
                return want
            return oracle.brake(want, p, v, p, np.full(2, 6.0), 0.25 * 5.0, 0.8, obs_vel=v)
        return c

    for guard in (False, True):
        pos, _ = _fly_px4(command(guard), np.array([[0.0, 0.0], [80.0, 0.5]]), np.array([[5.0, 0.0], [-5.0, 0.0]]),
                          20.0)
        closest = np.linalg.norm(pos[:, 0] - pos[:, 1], axis=1).min()
        assert (closest > 5.0) == guard, (guard, closest)


@pytest.mark.parametrize("scenario, field, value, gain, expect", [
    ("v_of_5", "moving_rule", "printed", "moving_rule", "printed"),
    ("line_of_7", "moving_turn", "printed", "moving_turn", "printed"),
    ("v_of_5", "moving_evasion", False, "evade", False),
    ("line_of_7", "separation_guard", False, "separation_m", 0.0),   # abreast, 12 m apart
])
def test_each_reading_is_a_mission_option_that_reaches_the_compiled_loop(scenario, field, value, gain, expect):
    """The paper's printed readings (docs/paper-reading.md §8) and the layers added to it are chosen in the
    mission's control section; each reaches Gains, and with it the compiled simulation
    (tests/test_kernel_equivalence.py holds the compiled laws to the oracle under each)."""
    import json
    from pathlib import Path

    from gcs import mission
    from gcs.sim import simulate

    doc = json.loads((Path(__file__).resolve().parents[1] / f"missions/scenarios/{scenario}.json").read_text())
    doc["control"]["formation_level"] = "off"      # the per-vehicle layers acting (the formation level keeps them idle)
    base = mission.parse(doc)
    doc["control"][field] = value
    m = mission.parse(doc)
    assert getattr(Gains.of(m), gain) == expect
    a = simulate(base, "improved", duration_s=35.0)
    b = simulate(m, "improved", duration_s=35.0)
    assert np.abs(a.pos_m - b.pos_m).max() > 0.1, field


def test_a_hovering_vehicle_starts_towards_its_path_not_along_its_velocity_noise():
    """At the formation's start a vehicle in a hover has a velocity of noise (on PX4 one
    pointed UAV1 west, off the fence it started on): V_d starts towards the L1 reference;
    a vehicle already under way keeps its own course."""
    leader = HermitePath.through(np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 50.0]]))
    tables = follower_tables(leader, np.array([[0.0, 0.0], [0.0, 20.0]]))
    pos = np.array([[-5.0, 0.0], [-5.0, 20.0]])
    hover = np.array([[-0.05, -0.05], [0.0, -0.08]])                  # drifting south-west, west
    st = initial_state(tables, pos, hover)
    np.testing.assert_allclose(np.cos(st.course_rad), 1.0, atol=0.01)   # north, along the paths
    st = initial_state(tables, pos, np.array([[0.0, 3.0], [3.0, 3.0]]))
    np.testing.assert_allclose(st.course_rad, [np.pi / 2, np.pi / 4])


@pytest.mark.parametrize("across_m", [-3.0, -0.3, 0.0, 0.3, 3.0])
def test_an_offset_path_through_an_obstacle_goes_round_one_side(across_m):
    """A follower 20 m right of a straight leader, an obstacle on its line (or across_m
    off it) that the leader clears: its path goes round the obstacle on one side, outside
    safe radius + margin, the side most of it was on, no sample more than 2 m from the one
    before (the table's step is 0.5 m). Pushed straight out from the centre, the samples
    either side of the middle went to either side, and the smoothing pulled them back in:
    1.1 m from the centre, the margin's circle at 10 m."""
    from gcs.planning.grid import ObstacleArrays

    leader = HermitePath.through(np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]]))
    centre = np.array([100.0, 20.0 + across_m])
    obs = ObstacleArrays.circles(centre[None], np.array([8.0]), np.array([20.0]), np.array([1.0]))
    p = follower_tables(leader, np.array([[0.0, 0.0], [0.0, 20.0]]), obstacles=obs, margin_m=2.0,
                        shift=False).points_m[1]
    assert np.linalg.norm(p - centre, axis=1).min() >= 10.0 - 1e-6
    near = np.abs(p[:, 0] - centre[0]) < 9.0
    sides = np.sign(p[near, 1] - centre[1])
    assert (sides == sides[0]).all()
    if across_m:
        assert sides[0] == -np.sign(across_m)     # the path was on the other side of the centre
    assert np.linalg.norm(np.diff(p, axis=0), axis=1).max() < 2.0


@pytest.mark.parametrize("turn_deg", [130.0, 160.0, 175.0])
def test_a_hairpin_is_bridged_near_its_corner_not_across_the_whole_route(turn_deg):
    """A turn over 120 degrees has no bridge chord within 60 degrees of both end tangents:
    the bridge takes the best chord within FOLD_REACH_OFFSETS offsets of the fold (before,
    it widened to the path's ends, and the inside follower of an imported zigzag flew a
    bridge from start to goal, the formation stalled for 900 s). Away from the corner the
    inside path is the rigid offset again, and the bridge does not run backwards."""
    from gcs.planning.formation import FOLD_REACH_OFFSETS

    h = np.radians(180.0 - turn_deg)
    corner = np.array([100.0, 0.0])
    a = np.linspace(0.0, 100.0, 21)
    leg2 = corner + a[1:, None] * np.array([-np.cos(h), np.sin(h)])
    pts = np.vstack([np.stack([a, np.zeros_like(a)], axis=1), leg2])
    leader = HermitePath.through(pts)
    y_in = 10.0 if np.sin(h) > 0 else -10.0                    # the turn's inside (right: y > 0)
    tables = follower_tables(leader, np.array([[0.0, 0.0], [0.0, y_in]]))
    assert tables.folded[1].any()
    rigid = tables.points_m[0] + from_sf(np.array([[0.0, y_in]]), tables.tangents[0])
    moved = np.linalg.norm(tables.points_m[1] - rigid, axis=1) > 1e-6
    s_corner = tables.s_m[np.argmin(np.linalg.norm(tables.points_m[0] - corner, axis=1))]
    reach = FOLD_REACH_OFFSETS * 10.0 + 10.0                   # the reach plus the run and its margin
    assert np.all(np.abs(tables.s_m[moved] - s_corner) < reach)
    assert moved.sum() < len(moved) / 2
    step = np.diff(tables.points_m[1], axis=0)
    step = step[np.linalg.norm(step, axis=1) > 1e-9]
    assert np.all(np.einsum("ij,ij->i", step[1:], step[:-1]) > 0)           # no reversal
