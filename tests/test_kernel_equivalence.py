"""The compiled control step and tracking stage (gcs.control._kernel, the product's only
implementation) against the numpy oracle written from the paper and docs
(tests/oracle/control.py), and proof that the comparison catches a change to either side.

The states are random swarms plus cases aimed at every branch: the progress search's
window edges, the path's end, far off the path, each obstacle kind near and inside its
radii, two vehicles closing, every cap binding, and the degenerate states where a floor
decides. Then every constant the kernel imports (found from its source) is
changed on the oracle's side only, and each gain and switch on the compiled side only, and
the comparison must fail for every one of them (a mutation test of the equivalence test).
"""

import ast
import importlib
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest

from gcs.control import _kernel, avoid, pathfollow
from gcs.control.step import CtrlState, Gains, Obstacles, control_step
from gcs.control.track import track
from gcs.mission import geometry
from gcs.planning.formation import follower_tables
from gcs.planning.hermite import HermitePath
from tests.oracle import control as oracle

ATOL = 1e-9
LEADER = HermitePath.through(np.array([[0.0, 0.0], [60.0, 40.0], [150.0, 60.0], [220.0, 160.0]]))
OFFSETS = np.array([[0.0, 0.0], [-10.0, -15.0], [-10.0, 15.0]])
TABLES = follower_tables(LEADER, OFFSETS)
N_S = TABLES.points_m.shape[1]
BASE = dict(v_des=5.0, v_min=0.0, v_max=10.0, a_max=5.0, delta_v=2.0, l1_m=15.0, coord_gain_1_m=1.0, rep_b=1.0,
            rep_c_m=5.0, rep_r_min_m=5.0, rep_r_max_m=15.0, obs_b=1.0, obs_c_m=10.0, mov_b=50.0, mov_c_m=10.0,
            leak_tau_s=1.0, mass_factor=1.0, kp_traditional=0.5, catch_up_1_s=0.5, join_kp=1.0, track_kp=0.8,
            track_ki_1_s=0.4)
# the settings each case runs under: (method, rule, turn, guard, evade, speed rule, separation)
CONFIGS = (("improved", "front", "behind", True, True, "shared_rate", 6.0),
           ("improved", "printed", "printed", False, False, "shared_rate", 0.0),
           ("traditional", "front", "printed", False, True, "constant", 0.0),
           ("traditional", "printed", "behind", True, False, "shared_rate", 9.0))
NO_OBSTACLES = Obstacles(np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0),
                         np.zeros(0))


def _obstacles(static=(), moving=()):
    """static: (centre, r_min, r_max); moving: (start, velocity, r_min, r_max)."""
    st, mv = list(static), list(moving)
    return Obstacles(np.array([s[0] for s in st], float).reshape(-1, 2), np.array([s[1] for s in st], float),
                     np.array([s[2] for s in st], float), np.array([m[0] for m in mv], float).reshape(-1, 2),
                     np.array([m[1] for m in mv], float).reshape(-1, 2), np.array([m[2] for m in mv], float),
                     np.array([m[3] for m in mv], float))


def _on_paths(k, rng, spread_m=1.0):
    """Every vehicle near sample k of its path, flying along it at about 5 m/s."""
    pos = TABLES.points_m[:, k] + rng.normal(0, spread_m, (3, 2))
    vel = 5.0 * TABLES.tangents[:, k] + rng.normal(0, 0.5, (3, 2))
    return pos, vel


def _state(idx, vel, rng):
    course = np.arctan2(vel[:, 1], vel[:, 0]) + rng.normal(0, 0.2, len(vel))
    return CtrlState(np.asarray(idx, np.int64), course, rng.normal(0, 0.5, (len(vel), 2)), vel.copy(),
                     course[::-1].copy())   # a held heading of no draw of its own: the cases' draws stay as they were


def _case(name, pos, vel, st, obs=NO_OBSTACLES, tables=TABLES, offsets=OFFSETS, t_s=5.0, gains=None, leader=0):
    adj = np.ones((len(pos), len(pos))) - np.eye(len(pos))
    return dict(name=name, t_s=t_s, pos=pos, vel=vel, st=st, tables=tables, obs=obs, offsets=offsets, adj=adj,
                leader=leader, gains=gains or {})


def _aimed_cases():
    rng = np.random.default_rng(7)
    cases = []
    k = 330
    pos, vel = _on_paths(k, rng)
    cases.append(_case("window ahead: found 220 samples on", pos, vel, _state([k - 220, k, k], vel, rng)))
    pos, vel = _on_paths(100, rng, 0.1)
    cases.append(_case("window behind: found 15 samples back", pos, vel, _state([115, 100, 100], vel, rng)))
    pos, vel = _on_paths(N_S - 12, rng, 1.5)
    pos[1] = TABLES.points_m[1, -1] + 4.0 * TABLES.tangents[1, -1]          # past its path's end
    cases.append(_case("arriving at the end", pos, vel, _state([N_S - 14] * 3, vel, rng)))
    cases.append(_case("arriving, v_min above the taper", pos, vel, _state([N_S - 14] * 3, vel, rng),
                       gains=dict(v_min=1.0)))
    pos, vel = _on_paths(200, rng)
    pos[0] += 20.0 * np.array([-TABLES.tangents[0, 200, 1], TABLES.tangents[0, 200, 0]])
    st = _state([200, 200, 200], vel, rng)
    st = st._replace(course_rad=st.course_rad + np.array([3.0, 0.0, -2.0]))  # facing away: past 90 degrees
    cases.append(_case("far off the path, facing away", pos, vel, st))
    pos, vel = _on_paths(260, rng)
    t260 = TABLES.tangents[0, 260]
    c = pos[0] + 5.0 * t260 + 12.0 * np.array([-t260[1], t260[0]])
    far = pos[2] + 14.0 * TABLES.tangents[2, 260]
    obs = _obstacles(static=[(c, 7.0, 30.0), (far, 6.0, 25.0)])
    vel[2] = 8.0 * TABLES.tangents[2, 260]                                  # at speed for the second one
    cases.append(_case("static obstacles: mid-field, braking", pos, vel, _state([260] * 3, vel, rng), obs))
    pos[1] = c + np.array([7.2, 0.1])                                       # inside the guard's gap
    cases.append(_case("static obstacle: inside the gap", pos, vel, _state([260] * 3, vel, rng), obs))
    pos, vel = _on_paths(150, rng, 0.2)
    t0 = TABLES.tangents[0, 150]
    head_on = (pos[0] + 40.0 * t0 - 5.0 * 4.0 * -t0 + 0.3 * np.array([-t0[1], t0[0]]), -4.0 * t0, 8.0, 35.0)
    cases.append(_case("moving: head-on", pos, vel, _state([150] * 3, vel, rng), _obstacles(moving=[head_on])))
    side = np.array([-t0[1], t0[0]])
    crossing = (pos[0] + 25.0 * t0 - 25.0 * side - 5.0 * 4.0 * side, 4.0 * side, 8.0, 35.0)
    cases.append(_case("moving: crossing", pos, vel, _state([150] * 3, vel, rng), _obstacles(moving=[crossing])))
    behind = (pos[0] - 20.0 * t0 - 5.0 * 6.0 * t0, 6.0 * t0, 8.0, 35.0)
    cases.append(_case("moving: overtaking from behind", pos, vel, _state([150] * 3, vel, rng),
                       _obstacles(moving=[behind])))
    inside = (pos[2] + 3.0 * side - 5.0 * 2.0 * side, 2.0 * side, 8.0, 35.0)
    cases.append(_case("moving: a vehicle inside its radius", pos, vel, _state([150] * 3, vel, rng),
                       _obstacles(moving=[inside])))
    slower = (pos[0] + 8.0 * t0 - 5.0 * 4.0 * t0 + 1.0 * side, 4.0 * t0, 8.0, 35.0)
    cases.append(_case("moving: closing slowly, far ahead in time", pos, 5.2 * TABLES.tangents[:, 150],
                       _state([150] * 3, 5.2 * TABLES.tangents[:, 150], rng)._replace(
                           w_avoid_m_s=np.zeros((3, 2)), v_out_m_s=5.2 * TABLES.tangents[:, 150]),
                       _obstacles(moving=[slower])))
    end = TABLES.points_m[:, -1] + 0.2
    cases.append(_case("stopped at the slots, v_min above the taper", end, np.zeros((3, 2)),
                       CtrlState(np.full(3, N_S - 1), np.zeros(3), np.zeros((3, 2)), np.full((3, 2), -0.74),
                                 np.zeros(3)),
                       gains=dict(v_min=1.0)))
    pos, vel = _on_paths(300, rng, 0.2)
    pos[1] = pos[0] + np.array([4.0, 6.0])
    vel[1] = vel[0] - 3.0 * np.array([4.0, 6.0]) / np.hypot(4.0, 6.0)       # closing on the leader
    cases.append(_case("two vehicles closing", pos, vel, _state([300] * 3, vel, rng)))
    pos, vel = _on_paths(120, rng)
    st = _state([120] * 3, vel, rng)
    st = st._replace(w_avoid_m_s=np.array([[9.0, 2.0], [-1.0, 0.5], [0.2, 0.1]]),
                     v_out_m_s=np.array([[0.0, 0.0], [-6.0, 2.0], [5.0, 5.0]]))
    cases.append(_case("caps: over v_max, the rate limit", pos, vel, st))
    pos, vel = _on_paths(180, rng, 3.0)
    vel[0] *= 0.1                                                           # the leader slow: its heading held
    cases.append(_case("the formation waits: pace 0.2, followers off their slots", pos, vel,
                       _state([180, 170, 190], vel, rng), gains=dict(pace=0.2)))
    cases.append(_case("the formation hurries: pace 1.4", pos, vel, _state([180, 190, 170], vel, rng),
                       gains=dict(pace=1.4)))
    t180 = TABLES.tangents[:, 180]
    near = TABLES.points_m[:, 184] + 0.3 * np.stack([-t180[:, 1], t180[:, 0]], axis=1)   # joining a little, off path
    near[0] = TABLES.points_m[0, 180]
    cases.append(_case("the formation waits: followers just beside their paths, a little ahead", near,
                       1.0 * t180, _state([180, 184, 184], 1.0 * t180, rng), gains=dict(pace=0.2)))
    pos, vel = _on_paths(220, rng, 0.3)
    pos[0] += 6.0 * np.array([-TABLES.tangents[0, 220, 1], TABLES.tangents[0, 220, 0]])   # the leader evading
    cases.append(_case("a conflict left to the vehicles: the slots carry the leader's displacement", pos, vel,
                       _state([220] * 3, vel, rng), gains=dict(carry=1.0)))
    cases += _degenerate_cases(rng)
    return cases


def _degenerate_cases(rng):
    """States where the laws' floors decide: a vehicle exactly at its path's end at rest (a
    zero L1 vector, zero velocities), one with no neighbours (degree 0), a moving obstacle
    flying with a vehicle (no relative motion), a vehicle half a metre outside a polygon, one
    on a polygon's vertex."""
    cases = []
    pos = TABLES.points_m[:, -1].copy()
    st = CtrlState(np.full(3, N_S - 1), np.zeros(3), np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(3))
    case = _case("degenerate: at the end at rest, one vehicle with no neighbours", pos, np.zeros((3, 2)), st)
    case["adj"][2, :] = case["adj"][:, 2] = 0.0
    cases.append(case)
    pos, vel = _on_paths(150, rng, 0.2)
    w = np.array([1e-4, 0.0])                   # |w|^2 = 1e-8: still, though its closest approach is 1 s away
    along = (pos[1] - w - 5.0 * (vel[1] + w), vel[1] + w, 8.0, 35.0)
    cases.append(_case("degenerate: an obstacle on a vehicle, flying with it", pos, vel,
                       _state([150] * 3, vel, rng), _obstacles(moving=[along])))
    square = pos[2] + np.array([[0.5, -5.0], [10.5, -5.0], [10.5, 5.0], [0.5, 5.0]])   # its edge 0.5 m off
    vert, first = geometry.cores([square])
    obs = Obstacles(vert, np.array([0.2]), np.array([25.0]), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0),
                    np.zeros(0), first)
    vel = vel.copy()
    vel[2] = [6.0, 0.5]                         # heading into it
    cases.append(_case("degenerate: half a metre outside a polygon, heading in", pos, vel,
                       _state([150] * 3, vel, rng), obs))
    corner = pos[1] + np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])   # a vertex on vehicle 1
    vert, first = geometry.cores([corner])
    obs = Obstacles(vert, np.array([0.2]), np.array([25.0]), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0),
                    np.zeros(0), first)
    cases.append(_case("degenerate: on a polygon's vertex (no way out to divide by)", pos, vel,
                       _state([150] * 3, vel, rng), obs))
    return cases


def _random_cases():
    """Random swarms near static and moving obstacles and each other (8 seeds; 6 and 7 arriving)."""
    cases = []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(2, 9))
        offsets = np.column_stack([rng.uniform(-30, 0, n), rng.uniform(-30, 30, n)])
        offsets[0] = 0.0
        tables = follower_tables(LEADER, offsets)
        n_s = tables.points_m.shape[1]
        at = int(rng.integers(0, 200)) if seed < 6 else n_s - 4
        pos = tables.points_m[:, at] + rng.normal(0, 6 if seed < 6 else 2, (n, 2))
        vel = rng.normal(0, 3, (n, 2))
        centre = pos.mean(axis=0)
        obs = Obstacles(centre + rng.normal(0, 15, (3, 2)), rng.uniform(3, 8, 3), rng.uniform(20, 40, 3),
                        centre + rng.normal(0, 20, (2, 2)) - 5.0 * rng.normal(0, 1, (2, 2)), rng.normal(0, 3, (2, 2)),
                        np.array([25.0, 10.0]), np.array([40.0, 30.0]))
        st = CtrlState(rng.integers(0, 150, n) if seed < 6 else np.full(n, n_s - 8), rng.uniform(-np.pi, np.pi, n),
                       rng.normal(0, 1, (n, 2)), rng.normal(0, 4, (n, 2)), rng.uniform(-np.pi, np.pi, n))
        case = _case(f"random swarm {seed}", pos, vel, st, obs, tables, offsets, leader=int(rng.integers(0, n)))
        case["adj"] = (rng.random((n, n)) < 0.7).astype(float) * (1.0 - np.eye(n))
        cases.append(case)
    return cases


def _large_cases():
    """Swarms past the kernel's GRID_FROM, where its pairwise terms visit only grid
    neighbours: a grid formation with vehicles jittered into each other's repulsion and
    guard reach, and a crowd packed inside each other's safe radii (every brake acting)."""
    cases = []
    for seed, n, jitter in ((0, 60, 6.0), (1, 200, 9.0), (2, 48, 0.0)):
        rng = np.random.default_rng(200 + seed)
        side = int(np.ceil(np.sqrt(n)))
        offsets = np.array([[-12.0 * (k // side), 12.0 * (k % side - side / 2)] for k in range(n)])
        offsets[0] = 0.0
        tables = follower_tables(LEADER, offsets)
        at = int(rng.integers(20, 200))
        pos = tables.points_m[:, at] + rng.normal(0, jitter, (n, 2))
        vel = 5.0 * tables.tangents[:, at] + rng.normal(0, 2, (n, 2))
        if n == 200:                                                 # slow: the guard's reach under the swarm's size
            vel = 0.5 * tables.tangents[:, at] + rng.normal(0, 0.2, (n, 2))
        if jitter == 0.0:                                            # the crowd: 48 vehicles within 3 m
            pos = pos[0] + rng.normal(0, 1.5, (n, 2))
            vel = rng.normal(0, 4, (n, 2))
        st = CtrlState(np.full(n, at), rng.uniform(-np.pi, np.pi, n), rng.normal(0, 1, (n, 2)),
                       rng.normal(0, 4, (n, 2)), rng.uniform(-np.pi, np.pi, n))
        case = _case(f"large swarm {seed}, n = {n}", pos, vel, st, NO_OBSTACLES, tables, offsets)
        case["adj"] = (rng.random((n, n)) < 0.5).astype(float) * (1.0 - np.eye(n))
        cases.append(case)
    return cases


def _star(rng, centre, n_vert):
    """A random star-shaped polygon about centre: concave, never self-crossing."""
    th = np.sort(rng.uniform(0, 2 * np.pi, n_vert))
    r = rng.uniform(4, 20, n_vert)
    return centre + np.column_stack([r * np.cos(th), r * np.sin(th)])


def _polygon_cases():
    """Random swarms among polygon obstacles (concave stars) and a circle: vehicles outside,
    on and inside the polygons, so that the kernel's virtual centres meet the numpy ones."""
    cases = []
    for seed in range(6):
        rng = np.random.default_rng(100 + seed)
        n = int(rng.integers(2, 7))
        offsets = np.column_stack([rng.uniform(-30, 0, n), rng.uniform(-30, 30, n)])
        offsets[0] = 0.0
        tables = follower_tables(LEADER, offsets)
        at = int(rng.integers(0, 200))
        pos = tables.points_m[:, at] + rng.normal(0, 6, (n, 2))
        vel = rng.normal(0, 3, (n, 2))
        shapes = [_star(rng, pos[0] + rng.normal(0, 4, 2), 7), _star(rng, pos.mean(axis=0) + rng.normal(0, 12, 2), 5),
                  pos[-1] + rng.normal(0, 10, (1, 2))]
        vert, first = geometry.cores(shapes)
        obs = Obstacles(vert, rng.uniform(1, 6, 3), rng.uniform(20, 40, 3), np.zeros((0, 2)), np.zeros((0, 2)),
                        np.zeros(0), np.zeros(0), first)
        st = CtrlState(rng.integers(0, 150, n), rng.uniform(-np.pi, np.pi, n), rng.normal(0, 1, (n, 2)),
                       rng.normal(0, 4, (n, 2)), rng.uniform(-np.pi, np.pi, n))
        cases.append(_case(f"polygons {seed}", pos, vel, st, obs, tables, offsets))
    return cases


CASES = _aimed_cases() + _random_cases() + _polygon_cases() + _large_cases()


def _gains(config, extra):
    method, rule, turn, guard, evade, speed, sep = config
    return method, Gains(**{**BASE, **extra, "moving_rule": rule, "moving_turn": turn, "guard": guard, "evade": evade,
                            "speed_rule": speed, "separation_m": sep})


def _differs(a, b) -> bool:
    pairs = [(a[0], b[0]), (a[1].course_rad, b[1].course_rad), (a[1].w_avoid_m_s, b[1].w_avoid_m_s),
             (a[1].lead_heading_rad, b[1].lead_heading_rad),
             (a[2].zeta_sf_m, b[2].zeta_sf_m), (a[2].cross_track_m, b[2].cross_track_m), (a[2].ref_m, b[2].ref_m)]
    return not np.array_equal(a[1].idx, b[1].idx) or any(not np.allclose(x, y, atol=ATOL, rtol=0) for x, y in pairs)


def _tracking_calls(v_out, case):
    """The tracking stage's inputs from a case and its V_out: on the last command at a 50 Hz
    tick (the slew binds), on V_out itself at 1 s (it does not: the integral moves), and on a
    stop (V_out under MIN_SPEED_M_S: the whole velocity tracked), every third sample stale."""
    n = len(v_out)
    integ, fresh = np.linspace(-0.6, 0.6, n), np.arange(n) % 3 != 2
    vel = case["vel"]
    return [(v_out, vel, integ, case["st"].v_out_m_s, 0.02, fresh), (v_out, vel, integ, v_out, 1.0, fresh),
            (0.01 * v_out, vel, integ, 0.01 * v_out, 1.0, fresh)]


def _tracking_differs(v_out, case, g, g_kernel) -> bool:
    for v, vel, integ, sp_prev, dt, fresh in _tracking_calls(v_out, case):
        want = oracle.track(v, vel, integ, sp_prev, g, dt, fresh)
        got = track(v, vel, integ, sp_prev, g_kernel, dt, fresh)
        if any(not np.allclose(x, y, atol=ATOL, rtol=0) for x, y in zip(want, got, strict=True)):
            return True
    return False


def first_mismatch(kernel_gains=lambda g: g, cases=CASES):
    """The first (case, config) where the compiled step or tracking stage differs from the
    oracle, or None. kernel_gains maps the oracle's gains to the compiled side's."""
    for case in cases:
        for config in CONFIGS:
            method, g = _gains(config, case["gains"])
            args = (case["t_s"], case["pos"], case["vel"], case["st"], case["tables"], case["obs"])
            rest = (case["adj"], case["offsets"], case["leader"], 0.02, method)
            want = oracle.step(*args, g, *rest)
            got = control_step(*args, kernel_gains(g), *rest)
            if _differs(got, want) or _tracking_differs(want[0], case, g, kernel_gains(g)):
                return case["name"], config
    return None


def test_the_compiled_step_equals_the_oracle_on_every_case():
    assert first_mismatch() is None


def test_the_aimed_cases_reach_their_branches():
    """Each aimed case puts the state where its name says (else a mutation test could pass by luck)."""
    by = {c["name"]: c for c in CASES}
    c = by["window ahead: found 220 samples on"]
    idx, _ = oracle.progress(TABLES.points_m, c["pos"], c["st"].idx)
    assert 200 < idx[0] - c["st"].idx[0] < pathfollow.AHEAD_SAMPLES
    c = by["static obstacle: inside the gap"]
    gap = np.linalg.norm(c["pos"][1] - c["obs"].static_centre_m[0]) - c["obs"].static_r_min_m[0]
    assert 0.0 < gap < avoid.GUARD_MARGIN_M
    c = by["moving: a vehicle inside its radius"]
    assert np.linalg.norm(c["pos"][2] - c["obs"].moving_at(c["t_s"])[0]) < c["obs"].moving_r_min_m[0]
    c = by["arriving at the end"]
    assert (TABLES.s_m[-1] - TABLES.s_m[c["st"].idx] < 10.0).all()


def kernel_constants() -> list[tuple[object, str]]:
    """(module, name) of every module-level numeric constant gcs.control._kernel imports,
    read from its source: a constant added to the laws is mutated below without an edit here."""
    out = []
    for node in ast.parse(Path(_kernel.__file__).read_text()).body:
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("gcs."):
            module = importlib.import_module(node.module)
            for alias in node.names:
                value = getattr(module, alias.name)
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    out.append((module, alias.name))
    return out


def mutations(value):
    """The values a constant is changed to, in turn, until the comparison notices: a floor
    under a division (at most 1e-3) removed, then raised 1e3 and 1e6 fold; any other doubled,
    halved, then x10 and x100 (a constant that acts only past a threshold, such as a
    polygon's virtual-centre distance, is seen only there). Integers stay integers."""
    steps = (0.0, 1e3, 1e6) if 0 < value <= 1e-3 else (2.0, 0.5, 10.0, 100.0)
    out = [type(value)(value * f) if isinstance(value, float) else int(round(value * f)) for f in steps]
    return [v for i, v in enumerate(out) if v != value and v not in out[:i]]


SMALL_CASES = [c for c in CASES if not c["name"].startswith("large swarm")]   # the constants act on 3-8 vehicles


def test_the_mutation_test_finds_every_constant_the_kernel_imports():
    found = {name for _, name in kernel_constants()}
    assert {"EPS", "REPULSION_X_FLOOR", "L1_MIN_M", "DEGREE_FLOOR", "VIRTUAL_MIN_M", "AHEAD_SAMPLES"} <= found
    assert len(found) >= 20 and mutations(240) == [480, 120, 2400, 24000]
    assert mutations(1e-9) == pytest.approx([0.0, 1e-6, 1e-3])


@pytest.mark.parametrize("module, name", kernel_constants(), ids=[n for _, n in kernel_constants()])
def test_a_constant_changed_on_one_side_is_caught(monkeypatch, module, name):
    tried = []
    for value in mutations(getattr(module, name)):
        monkeypatch.setattr(module, name, value)
        with np.errstate(all="ignore"):               # a floor removed divides by zero: that is the point
            if first_mismatch(cases=SMALL_CASES) is not None:
                return
        tried.append(value)
    pytest.fail(f"{module.__name__}.{name} changed to each of {tried} went unnoticed: add a case that reaches it")


# branches of the oracle, changed: the arrival taper scaled, a cap dropped, a rule's turn reversed
def _scaled_taper(tables, pos, remaining, v_d, g, f=oracle.home_in):
    v, taper = f(tables, pos, remaining, v_d, g)
    return v, np.minimum(1.5 * taper, 1.0)


def _farther_slots(v_d, pos, vel, offsets, *rest, f=oracle.traditional_reference):
    return f(v_d, pos, vel, offsets * 1.01, *rest)


def _consensus_alone(*args, f=oracle.coordinated, **kw):
    kw.pop("own_m", None)
    return f(*args[:9], **kw)


BRANCHES = {"the arrival taper x 1.5": (oracle, "home_in", _scaled_taper),
            "a follower's own slot error not read": (oracle, "coordinated", _consensus_alone),
            "no speed band": (oracle, "band", lambda v, lo, hi: v),
            "no rate limit": (oracle, "rate_limit", lambda v, prev, dv: v),
            "the 90-degree turn reversed": (oracle, "turned", lambda v, deg, f=oracle.turned: f(v, -deg)),
            "no evasion": (oracle, "evade", lambda v, *a: v),
            "the slots' velocity not read": (oracle, "slot_velocity", lambda tables, *a: 0.0 * tables.points_m[:, 0]),
            "traditional: the slot 1 % farther": (oracle, "traditional_reference", _farther_slots)}


@pytest.mark.parametrize("what", BRANCHES)
def test_a_branch_changed_on_one_side_is_caught(monkeypatch, what):
    module, name, value = BRANCHES[what]
    monkeypatch.setattr(module, name, value)
    assert first_mismatch() is not None, f"{what} went unnoticed"


# every gain and switch the step and the tracking stage read, changed for the compiled side only
SWAPS = {"moving_rule": {"front": "printed", "printed": "front"},
         "moving_turn": {"behind": "printed", "printed": "behind"},
         "speed_rule": {"shared_rate": "constant", "constant": "shared_rate"}}


def _mutated(name):
    def change(g):
        v = getattr(g, name)
        if name in SWAPS:
            return replace(g, **{name: SWAPS[name][v]})
        if isinstance(v, bool):
            return replace(g, **{name: not v})
        return replace(g, **{name: v * 1.1 if v else 0.3})
    return change


@pytest.mark.parametrize("name", [f.name for f in fields(Gains)])
def test_a_gain_changed_on_one_side_is_caught(name):
    assert first_mismatch(_mutated(name)) is not None, f"{name} changed in the kernel only went unnoticed"


def test_the_kernels_near_lists_hold_every_vehicle_within_reach_and_fewer_than_all():
    from gcs.control._kernel import GRID_CELLS_PER_VEHICLE, GRID_FROM, near_lists

    rng = np.random.default_rng(5)
    for n, side, reach in ((GRID_FROM - 1, 50.0, 10.0), (GRID_FROM, 100.0, 10.0), (500, 400.0, 25.0),
                           (300, 1e5, 1.0), (100, 5.0, 40.0)):
        pos = rng.uniform(0, side, (n, 2))
        pos[1] = pos[0] + [reach, 0.0]
        start, near = near_lists(pos, np.full(n, reach))
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        for i in range(n):
            got = near[start[i]:start[i + 1]]
            assert np.all(np.diff(got) > 0) and i in got
            assert set(np.flatnonzero(d[i] < reach)) <= set(got)
        if n >= GRID_FROM and side > 4 * reach and (side / reach) ** 2 <= GRID_CELLS_PER_VEHICLE * n:
            assert len(near) < n * n / 4                             # a real neighbourhood, not all pairs
            assert all(d[i, j] <= reach * (1 + 1e-6) for i in range(n) for j in near[start[i]:start[i + 1]])
        elif (side / reach) ** 2 > 4 * GRID_CELLS_PER_VEHICLE * n:
            assert len(near) == n * n                                # too spread for a grid: every pair


def test_near_lists_give_each_vehicle_its_own_reach_wide_ones_included():
    from gcs.control._kernel import WIDE_REACH, near_lists

    rng = np.random.default_rng(8)
    for n in (40, 400):
        pos = rng.uniform(0, 300.0, (n, 2))
        reach = rng.uniform(8.0, 14.0, n)
        reach[rng.choice(n, n // 10, replace=False)] *= 3 * WIDE_REACH     # some far wider than the median
        pos[1] = pos[0] + [reach[0], 0.0]                                # on the edge of vehicle 0's reach
        start, near = near_lists(pos, reach)
        d = np.linalg.norm(pos[:, None] - pos[None], axis=2)
        for i in range(n):
            got = near[start[i]:start[i + 1]]
            assert np.all(np.diff(got) > 0)
            assert set(np.flatnonzero(d[i] <= reach[i])) <= set(got) <= set(np.flatnonzero(d[i] <= reach[i] + 1e-6))


def test_the_path_searches_skip_only_what_a_full_scan_would_not_pick():
    """nearest and l1_reference skip samples by the path's arc length; their answers are the
    full window scan's, on paths that double back, stall (repeated samples) and tie."""
    from gcs.control._kernel import l1_reference, nearest
    from gcs.control.pathfollow import AHEAD_SAMPLES, BACK_SAMPLES

    rng = np.random.default_rng(11)
    for trial in range(60):
        n_s = int(rng.integers(5, 600))
        steps = rng.exponential(0.5, (n_s - 1, 2)) * rng.choice([-1.0, 1.0], (n_s - 1, 2))
        steps[rng.random(n_s - 1) < 0.1] = 0.0                         # samples repeated
        pts = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
        if trial % 3 == 0:
            pts = np.round(pts)                                          # a lattice: ties everywhere
        points = pts[None].copy()
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])[None].copy()
        for _ in range(20):
            idx0 = int(rng.integers(0, n_s))
            p = pts[int(rng.integers(0, n_s))] + rng.normal(0, 3.0, 2)
            if trial % 3 == 0:
                p = np.round(p)
            window = np.clip(np.arange(idx0 - BACK_SAMPLES, idx0 + AHEAD_SAMPLES), 0, n_s - 1)
            d2 = np.sum((pts[window] - p) ** 2, axis=1)
            k, cross = nearest(points, arc, 0, float(p[0]), float(p[1]), idx0)
            assert k == window[np.argmin(d2)] and cross == np.sqrt(d2.min())
            l1 = float(rng.uniform(0.5, 20.0))
            ahead = np.minimum(k + np.arange(AHEAD_SAMPLES), n_s - 1)
            far = np.flatnonzero(np.linalg.norm(pts[ahead] - p, axis=1) >= l1)
            want = pts[k] if cross >= l1 else pts[ahead[far[0]] if len(far) else ahead[-1]]
            assert np.array_equal(l1_reference(points, arc, 0, float(p[0]), float(p[1]), k, cross, l1), want)
