"""One control tick for the whole swarm: V_out for every vehicle (eq. 17-25, docs/paper-reading.md §7-10).

The laws' inputs (Gains, Obstacles, the controller state CtrlState, the path tables as
KernelPaths) and the calls into their one implementation, the compiled kernel
(gcs.control._kernel): control_step is a pure function of (time, measured state arrays,
controller state, path tables, obstacles, gains); gcs.sim and gcs fly both call it.
Shapes: n vehicles, positions and velocities (n, 2) in the mission's NED frame.
tests/oracle/control.py is the same tick written in numpy from the paper and docs, which
the kernel is held to.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, fields, replace
from functools import cached_property
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from gcs.mission import geometry
from gcs.planning.formation import PathTables

if TYPE_CHECKING:
    from gcs.mission import Mission, MovingObstacle, Obstacle

METHODS = ("improved", "traditional")
# the setpoint slews at this fraction of a_max: PX4's tracking transient and SIH's drag
# (5 m/s2 at 5 m/s) add to a ramp, and the safety monitor judges a_max (docs/safety.md)
TRACK_SLEW_FRACTION = 0.8
SEPARATION_MARGIN_M = 1.0      # the separation guard stops this far outside safety.min_separation_m
OBSTACLE_BRAKE_FRACTION = 0.5  # the guard brakes for an obstacle at this fraction of a_max (docs/avoidance.md §2)
SEPARATION_BRAKE_FRACTION = 0.25  # and for another vehicle at this: both brake, each half of it


@dataclass(frozen=True, kw_only=True)
class Gains:
    v_des: float                   # desired speed, m/s
    v_min: float
    v_max: float
    a_max: float
    delta_v: float                 # coordinator authority (eq. 18-19)
    l1_m: float
    coord_gain_1_m: float = 1.0    # scale of the along-track error inside f (eq. 19); 1 as printed
    rep_b: float                   # eq. 20 between vehicles
    rep_c_m: float
    rep_r_min_m: float
    rep_r_max_m: float
    obs_b: float                   # eq. 20 for static obstacles
    obs_c_m: float
    mov_b: float                   # eq. 20 for moving obstacles
    mov_c_m: float
    leak_tau_s: float              # leak of the avoidance integral (docs/paper-reading.md §8)
    mass_factor: float             # f_m of eq. 25
    kp_traditional: float          # the baseline's position gain (docs/paper-reading.md §10)
    predict_s: float = 2.0         # path prediction for moving obstacles (section 3.2), s; 0: none
    arrive_m: float = 10.0         # speed tapers to zero over the last arrive_m of the path
    moving_rule: str = "front"     # eq. 23 reading, docs/paper-reading.md §8
    guard: bool = True             # braking guard on static obstacles (docs/avoidance.md §2)
    speed_rule: str = "shared_rate"  # |V_d| before the coordinator: v_des * ds_i/ds ("shared_rate"), or v_des
    response_s: float = 0.8        # the vehicles' velocity response time, for the guard
    track_kp: float = 0.0          # velocity tracking around the vehicle's loop (gcs.control.track)
    track_ki_1_s: float = 0.0
    track_slew_m_s2: float = 4.0   # the setpoint's slew limit: a margin under a_max, which the monitor checks
    track_max_m_s: float = 3.0     # the tracking correction's authority
    evade: bool = True             # predicted conflicts with moving obstacles evaded (docs/avoidance.md §1)
    moving_turn: str = "behind"    # eq. 24 reading, docs/paper-reading.md §8
    separation_m: float = 6.0      # the braking guard between every pair of vehicles (0: off)
    guard_recover_1_s: float = 2.0  # the guard's outward command per m inside its gap (docs/avoidance.md §2)
    speed_scale: float = 1.0       # the formation's speed (V_d and the coordinator's dv) as a fraction of
                                   # the plan's: gcs fly ramps it to zero to stop on the paths, avoidance on
    catch_up_1_s: float = 0.0      # the coordinator's proportional term beyond coordinate.CATCH_FREE_M (0: eq. 19)
    join_kp: float = 0.0           # a follower off its slot flies at it with this gain, 1/s (0: eq. 19 alone)
    pace: float = 1.0              # the shared path parameter's speed as a fraction of the plan's, the
                                   # formation's timing (gcs.control.formation_level); lagging vehicles keep catching up
    carry: float = 0.0             # 1: a follower's slot moves with the leader's displacement off its path (the
                                   # formation level left a conflict to the per-vehicle layers); 0: the planned slot

    def __post_init__(self) -> None:
        if self.moving_rule not in ("front", "printed"):
            raise ValueError(f"unknown moving-obstacle rule {self.moving_rule!r} (front or printed)")
        if self.moving_turn not in ("behind", "printed"):
            raise ValueError(f"unknown moving-obstacle turn {self.moving_turn!r} (behind or printed)")

    def printed(self) -> Gains:
        """The paper's laws exactly as printed (docs/paper-reading.md §7-8): no conflict
        prediction, no braking or separation guard, no leak on eq. 25's integral, no arrival
        taper, eq. 23-24 as printed, |V_d| = v_des (eq. 18), eq. 19 with no catch-up term,
        no joining, no tracking stage, the formation's pace 1."""
        return replace(self, evade=False, guard=False, separation_m=0.0, leak_tau_s=PRINTED_LEAK_TAU_S,
                       arrive_m=PRINTED_ARRIVE_M, moving_rule="printed", moving_turn="printed", speed_rule="constant",
                       catch_up_1_s=0.0, join_kp=0.0, track_kp=0.0, track_ki_1_s=0.0, pace=1.0,
                       carry=0.0)

    @cached_property
    def record(self) -> np.ndarray:
        """The gains as the compiled kernels take them: a (1,) record of GAINS_DTYPE, every
        number by its name and the string settings as flags."""
        rec = np.zeros(1, GAINS_DTYPE)
        for name in GAINS_DTYPE.names or ():
            rec[0][name] = _FLAGS[name](self) if name in _FLAGS else getattr(self, name)
        return rec

    @classmethod
    def of(cls, mission: Mission) -> Gains:
        lim, c = mission.limits, mission.control
        r = c.vehicle_repulsion
        return cls(v_des=lim.desired_speed_m_s, v_min=lim.v_min_m_s, v_max=lim.v_max_m_s, a_max=lim.a_max_m_s2,
                   delta_v=lim.delta_v_m_s, l1_m=c.l1_m, rep_b=r.b, rep_c_m=r.c_m, rep_r_min_m=r.r_min_m,
                   rep_r_max_m=r.r_max_m, obs_b=c.obstacle_b, obs_c_m=c.obstacle_c_m, mov_b=c.moving_obstacle_b,
                   mov_c_m=c.moving_obstacle_c_m, leak_tau_s=c.leak_tau_s, mass_factor=c.mass_factor,
                   kp_traditional=c.traditional_kp, guard=c.obstacle_guard, response_s=c.response_s,
                   speed_rule=c.speed_rule, track_kp=c.track_kp, track_ki_1_s=c.track_ki_1_s,
                   track_max_m_s=c.track_max_m_s, track_slew_m_s2=TRACK_SLEW_FRACTION * lim.a_max_m_s2,
                   moving_rule=c.moving_rule, moving_turn=c.moving_turn, evade=c.moving_evasion,
                   separation_m=mission.safety.min_separation_m + SEPARATION_MARGIN_M if c.separation_guard else 0.0,
                   guard_recover_1_s=c.guard_recover_1_s, catch_up_1_s=c.catch_up_1_s, join_kp=c.join_kp)


PRINTED_LEAK_TAU_S = 1e12     # eq. 25's integral with no leak (Gains.printed)
PRINTED_ARRIVE_M = 1e-6       # and no arrival taper: the speed is v_des to the path's last sample

# the compiled kernels' view of Gains: the string settings become flags
_FLAGS = {"shared_rate": lambda g: g.speed_rule == "shared_rate", "printed_rule": lambda g: g.moving_rule == "printed",
          "turn_printed": lambda g: g.moving_turn == "printed"}
GAINS_DTYPE = np.dtype([(f.name, np.bool_ if f.type in (bool, "bool") else np.float64) for f in fields(Gains)
                        if f.type not in (str, "str")] + [(name, np.bool_) for name in _FLAGS])


_POINTS = np.zeros(0, np.int64)     # Obstacles.static_first when every static core is a point


class Obstacles(NamedTuple):
    """What the controller avoids: static obstacles (k,), each a core (a point, a circle's
    centre, or a polygon: gcs.mission.geometry) with radii from it, and constant-velocity movers
    (m,). A named tuple, so that the compiled kernels take it as it is."""
    static_centre_m: np.ndarray    # (V, 2) the cores' vertices; with static_first empty, (k, 2) points
    static_r_min_m: np.ndarray     # (k,) safe radius
    static_r_max_m: np.ndarray     # (k,) influence radius
    moving_start_m: np.ndarray     # (m, 2)
    moving_vel_m_s: np.ndarray     # (m, 2)
    moving_r_min_m: np.ndarray     # (m,)
    moving_r_max_m: np.ndarray     # (m,)
    static_first: np.ndarray = _POINTS   # (k + 1,) int: core j is static_centre_m[first[j]:first[j + 1]]

    @classmethod
    def of(cls, static: Iterable[Obstacle], moving: Iterable[MovingObstacle], clearance_m: float = 0.0) -> Obstacles:
        """clearance_m: how far outside every safe radius the controller aims (its R_min is
        the safe radius plus this), so that a lagging vehicle's overshoot stays outside."""
        st, mv = list(static), list(moving)
        vert, first = geometry.cores([o.core_m for o in st])
        return cls(vert, np.array([o.safe_radius_m for o in st], float) + clearance_m,
                   np.array([o.influence_m for o in st], float),
                   np.array([o.start_m for o in mv], float).reshape(-1, 2),
                   np.array([o.velocity_ne_m_s for o in mv], float).reshape(-1, 2),
                   np.array([o.safe_radius_m for o in mv], float) + clearance_m,
                   np.array([o.influence_m for o in mv], float),
                   _POINTS if all(not o.polygon_m for o in st) else first)

    def seen_from(self, p: np.ndarray, k: int) -> tuple[np.ndarray, float]:
        """Static obstacle k as the circle the controller sees from the point p (2,): its
        centre (2,) and the shift to add to its radii (a polygon's virtual centre,
        docs/zones.md; the compiled gcs.control._kernel.static_seen, the one the laws use)."""
        from gcs.control._kernel import static_seen

        cx, cy, shift = static_seen(float(p[0]), float(p[1]), self.contiguous(), int(k))
        return np.array([cx, cy]), float(shift)

    def moving_at(self, t_s: float) -> np.ndarray:
        """(m, 2) centres of the moving obstacles at t_s (constant velocity, eq. 23's model)."""
        out: np.ndarray = self.moving_start_m + t_s * self.moving_vel_m_s
        return out

    def contiguous(self) -> Obstacles:
        """Every array C-contiguous float64, as the compiled kernels were compiled for
        (itself when they are, as Obstacles.of makes them)."""
        if all(a.dtype == (np.int64 if k == len(self) - 1 else np.float64) and a.flags.c_contiguous
               for k, a in enumerate(self)):
            return self
        floats = [np.ascontiguousarray(a, np.float64) for a in self[:-1]]
        return Obstacles(floats[0], floats[1], floats[2], floats[3], floats[4], floats[5], floats[6],
                         np.ascontiguousarray(self.static_first, np.int64))


class CtrlState(NamedTuple):
    idx: np.ndarray                # (n,) progress on the shared leader arc-length grid
    course_rad: np.ndarray         # (n,) course of V_d (the L1 integral, eq. 18)
    w_avoid_m_s: np.ndarray        # (n, 2) the avoidance integral of eq. 25
    v_out_m_s: np.ndarray          # (n, 2) last command (for the acceleration limit)
    lead_heading_rad: np.ndarray   # (n,) the leader's heading as each vehicle holds it (the baseline's
                                   # slot frame): its velocity's angle, held while it is slower than
                                   # TRADITIONAL_HEADING_MIN_M_S


class Diag(NamedTuple):
    zeta_sf_m: np.ndarray          # (n, 2) formation error in the leader's SF frame
    cross_track_m: np.ndarray      # (n,) distance to own path
    ref_m: np.ndarray              # (n, 2) L1 reference points


class KernelPaths(NamedTuple):
    """PathTables as the compiled kernels take them (gcs.planning.formation.PathTables's arrays)."""
    points_m: np.ndarray           # (n, N, 2)
    tangents: np.ndarray           # (n, N, 2)
    s_m: np.ndarray                # (N,)
    rate: np.ndarray               # (n, N)
    arc_m: np.ndarray              # (n, N) each path's arc length from its first sample

    @classmethod
    def of(cls, tables: PathTables) -> KernelPaths:
        return cls(tables.points_m, tables.tangents, tables.s_m, tables.rate, tables.arc_m)


MOVING_START_M_S = 1.0         # slower than this at the start, V_d starts towards the L1 reference


def initial_state(tables: PathTables, pos: np.ndarray, vel: np.ndarray, l1_m: float = 15.0) -> CtrlState:
    """Progress found over the whole table; V_d starts along each vehicle's velocity, or,
    for a vehicle hovering (under MOVING_START_M_S), towards its L1 reference: a hover's
    velocity is noise, and on real PX4 one pointed UAV1 at the west fence it started on."""
    d2 = np.sum((tables.points_m - pos[:, None, :]) ** 2, axis=-1)
    idx = np.argmin(d2, axis=1)
    cross = np.sqrt(d2[np.arange(len(pos)), idx])
    from gcs.control._kernel import l1_reference

    points = np.ascontiguousarray(tables.points_m, float)
    ref = np.array([l1_reference(points, tables.arc_m, i, float(pos[i, 0]), float(pos[i, 1]), int(idx[i]),
                                 float(cross[i]), l1_m) for i in range(len(pos))]).reshape(-1, 2)
    to_ref = ref - pos
    moving = np.linalg.norm(vel, axis=1) > MOVING_START_M_S
    course = np.where(moving, np.arctan2(vel[:, 1], vel[:, 0]), np.arctan2(to_ref[:, 1], to_ref[:, 0]))
    t_plan = tables.leader.tangent(tables.leader.u_at(tables.s_m[idx]))   # (n, 2) the route's at each progress
    heading = np.arctan2(t_plan[:, 1], t_plan[:, 0])                      # held until the leader moves
    return CtrlState(idx, course, np.zeros_like(pos), vel.copy(), heading)


def resync(tables: PathTables, pos: np.ndarray, st: CtrlState) -> CtrlState:
    """After a re-plan: everybody's progress found again on the new tables (docs/paper-reading.md §4)."""
    d2 = np.sum((tables.points_m - pos[:, None, :]) ** 2, axis=-1)
    return CtrlState(np.argmin(d2, axis=1), st.course_rad, st.w_avoid_m_s, st.v_out_m_s, st.lead_heading_rad)


def control_step(t_s: float, pos: np.ndarray, vel: np.ndarray, st: CtrlState, tables: PathTables,
                 obs: Obstacles, g: Gains, adjacency: np.ndarray, offsets_sf_m: np.ndarray, leader: int,
                 dt_s: float, method: str = "improved") -> tuple[np.ndarray, CtrlState, Diag]:
    """V_out (n, 2) for every vehicle, the next controller state and diagnostics, from the
    compiled laws (gcs.control._kernel.control_kernel; tests/oracle/control.py is the same
    tick in numpy, written from the paper and docs, that the kernel is tested against).
    The tick: L1 path following (eq. 17-18), the formation error (eq. 15-16), the
    coordinator (eq. 19), the avoidance field with the 90-degree rule (eq. 20-24), eq. 25's
    leaky integral, the conflict prediction and braking guards (docs/avoidance.md), eq. 25's
    speed band and the acceleration limit."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r} (expected one of {', '.join(METHODS)})")
    from gcs.control._kernel import control_kernel

    n = len(pos)
    out = empty_state(n)
    diag = Diag(np.empty((n, 2)), np.empty(n), np.empty((n, 2)))
    control_kernel(float(t_s), np.ascontiguousarray(pos, float), np.ascontiguousarray(vel, float), typed_state(st),
                   *kernel_inputs(tables, obs, g), method == "traditional", np.ascontiguousarray(adjacency, float),
                   np.ascontiguousarray(offsets_sf_m[:, :2], float), leader, float(dt_s), out, diag)
    return out.v_out_m_s, out, diag


# the baseline reads the leader's heading from its velocity only above this speed, and holds the
# last one below it: at rest the velocity's angle is sensor noise (0.1 m/s), and a slot frame read
# from it spun the baseline's followers round a leader hovering at the goal (26-55 m "error at the end")
TRADITIONAL_HEADING_MIN_M_S = 1.0
# a follower's joining fades in from its slot and is whole from JOIN_SPAN_M off it, inside the
# gathering's 2 m bar (docs/paper-reading.md §7): near the slot it adds to L1, which closes a
# cross-track error under 1 m slowly (real PX4's V of five: 0.62-0.68 m RMS with eq. 19
# alone within 0.5 m, 0.43-0.60 m with this)
JOIN_SPAN_M = 1.5
JOIN_BRAKE_FRACTION = 0.4  # the joining closes no faster than it can stop from at this fraction of a_max
SLOT_SPAN_M = 5.0          # a slot's velocity is read over this much of the leader's path (PathTables.rate's)


def guard(t_s: float, v: np.ndarray, pos: np.ndarray, vel: np.ndarray, obs: Obstacles, g: Gains,
          response_s: np.ndarray | None = None) -> np.ndarray:
    """The braking guards (docs/avoidance.md §2-3; not in the paper), compiled
    (gcs.control._kernel.guard_kernel), on velocities v (n, 2) of vehicles at pos, flying
    vel (n, 2): every static obstacle, every moving one (relative to its velocity) and, when
    g.separation_m > 0, every other vehicle. No-op when g.guard is off. control_step applies
    it to V_out; gcs fly and gcs sim apply it again to the setpoint after the tracking stage
    (gcs.control.track), whose speed correction along V_out scales V_out's approach
    component with it (UAV1 came to 1.4 m of O1's safe radius in sim, 0.6 m on PX4, against
    the 2.5 m the guard aims at). response_s (n,): each vehicle's response time, s (default
    g.response_s for all; gcs fly gives a vehicle slower than the model its fitted one,
    gcs.control.response)."""
    if not g.guard:
        return v
    from gcs.control._kernel import guard_kernel

    resp = np.full(len(v), g.response_s) if response_s is None else np.ascontiguousarray(response_s, float)
    out = np.array(v, float, order="C")
    guard_kernel(float(t_s), np.ascontiguousarray(pos, float), np.ascontiguousarray(vel, float), out,
                 obs.contiguous(), g.record, resp)
    return out


def empty_state(n: int) -> CtrlState:
    """A CtrlState of n vehicles' uninitialised arrays, typed as the compiled kernels write them."""
    return CtrlState(np.empty(n, np.int64), np.empty(n), np.empty((n, 2)), np.empty((n, 2)), np.empty(n))


def typed_state(st: CtrlState) -> CtrlState:
    """st with every array typed and laid out as the compiled kernels take it (a copy where it was not)."""
    return CtrlState(st.idx.astype(np.int64), np.asarray(st.course_rad, float).copy(),
                     np.ascontiguousarray(st.w_avoid_m_s, float).copy(),
                     np.ascontiguousarray(st.v_out_m_s, float).copy(),
                     np.asarray(st.lead_heading_rad, float).copy())


def kernel_inputs(tables: PathTables, obs: Obstacles, g: Gains) -> tuple[KernelPaths, Obstacles, np.ndarray]:
    """The paths, obstacles and gains as the compiled kernels take them (typed records)."""
    return KernelPaths.of(tables), obs.contiguous(), g.record
