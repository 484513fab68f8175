"""Metrics of a flown or simulated mission, the same keys for `gcs sim --json` and
`gcs fly`'s metrics.json. Pure functions of recorded arrays."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gcs.mission import geometry

if TYPE_CHECKING:
    from gcs.mission import Mission
    from gcs.sim.result import SimResult

CONVERGED_M = 2.0             # |zeta| below this, and staying below for HOLD_S, counts as converged
HOLD_S = 2.0
FINAL_WINDOW_S = 1.0          # final_error_m: the median over the last this long


def convergence_time(t_s: np.ndarray, err_m: np.ndarray, threshold_m: float = CONVERGED_M) -> float | None:
    """First time after which err stays below threshold_m for HOLD_S; None if never."""
    below = err_m < threshold_m
    for k in np.flatnonzero(below & ~np.concatenate([[False], below[:-1]])):
        end = np.searchsorted(t_s, t_s[k] + HOLD_S)
        if end <= len(t_s) and below[k:end].all() and t_s[min(end, len(t_s) - 1)] - t_s[k] >= HOLD_S - 1e-9:
            return float(t_s[k])
    return None


def convergence_after(t_s: np.ndarray, err_m: np.ndarray, threshold_m: float = CONVERGED_M) -> float | None:
    """The time after which err stays below threshold_m to the end (the
    honest reading of convergence); None if it is above it at the end."""
    above = np.flatnonzero(err_m >= threshold_m)
    if len(above) == 0:
        return float(t_s[0])
    return None if above[-1] == len(t_s) - 1 else float(t_s[above[-1] + 1])


STEADY_AFTER_S = 10.0         # a straight, obstacle-free leg counts as steady this long after it began
STRAIGHT_RATE_RAD_S = 0.02    # the leader's course changes slower than this on a straight leg
AVOID_QUIET_M_S = 0.1         # eq. 25's avoidance term under this for every vehicle on a steady leg


def steady(res: SimResult, mission: Mission) -> np.ndarray:
    """(T,) bool: the samples of a steady straight leg, where the bar is under 1 m of
    formation error: the leader under way (over 1 m/s) on a straight course (its course
    rate, smoothed over 1 s, under STRAIGHT_RATE_RAD_S, and so for the L1 look-ahead's
    time ahead), every vehicle outside every
    obstacle's influence radius, with the avoidance term (eq. 25's w: the field reaches
    past the influence radius through section 3.2's path prediction, and in overtake held
    the leader 43 m behind a 40 m radius) under AVOID_QUIET_M_S where it was recorded, on
    no predicted conflict with a moving obstacle (gcs.control._kernel.conflict on its measured
    velocity: the conflict prediction starts an evasion up to 65 m out, before the
    influence radius; counted as steady, the start of the evasions in cross_90, large_area
    and overtake read as a 1.3-2.7 m "overshoot"), and all of that for the last
    STEADY_AFTER_S."""
    t = res.t_s
    if len(t) < 3:
        return np.zeros(len(t), bool)
    lead = res.vel_m_s[:, mission.leader_index]
    course = np.unwrap(np.arctan2(lead[:, 1], lead[:, 0]))
    dt = float(np.median(np.diff(t)))
    k = max(1, int(round(1.0 / dt)))
    if len(t) <= k:                                   # shorter than the smoothing window: nothing steady
        return np.zeros(len(t), bool)
    rate = np.abs(course[k:] - course[:-k]) / (k * dt)
    rate = np.concatenate([np.full(k, np.inf), rate])
    straight = rate < STRAIGHT_RATE_RAD_S
    # straight ahead too, for the L1 look-ahead (docs/paper-reading.md §7's L1, at the desired speed): the
    # vehicles begin a turn that far before the leader's course does (city_block: 2.3 m
    # while the leader's own course was still straight, 17 m before a waypoint)
    ahead = int(round(mission.control.l1_m / mission.limits.desired_speed_m_s / dt))
    if ahead > 0:
        bent = np.concatenate([~straight, np.ones(ahead, bool)])
        straight &= ~np.lib.stride_tricks.sliding_window_view(bent, ahead + 1).any(axis=1)
    ok = (np.linalg.norm(lead, axis=1) > 1.0) & straight
    for o in mission.obstacles_known_at(np.inf):
        ok &= (geometry.distance_to(res.pos_m, o.core_m) > o.influence_m).all(axis=1)
    for j, mv in enumerate(mission.moving_obstacles):
        ok &= (np.linalg.norm(res.pos_m - res.moving_m[:, j][:, None, :], axis=2) > mv.influence_m).all(axis=1)
    ok &= ~_in_conflict(res, mission)
    if res.avoid_m_s is not None:
        ok &= (res.avoid_m_s < AVOID_QUIET_M_S).all(axis=1)
    # held for STEADY_AFTER_S: the time since the last sample that was not ok
    last_bad = np.maximum.accumulate(np.where(ok, -np.inf, t))
    return ok & (t - last_bad >= STEADY_AFTER_S)


def _in_conflict(res: SimResult, mission: Mission) -> np.ndarray:
    """(T,) bool: some vehicle, flying its measured velocity, is on a conflict the
    controller's prediction would evade (gcs.control._kernel.conflict)."""
    from gcs.control._kernel import conflicts
    from gcs.control.step import Gains, Obstacles

    g, obs = Gains.of(mission), Obstacles.of([], mission.moving_obstacles, mission.control.clearance_m)
    T, n = res.pos_m.shape[:2]
    out = np.zeros(T, bool)
    for j in range(len(mission.moving_obstacles)):
        centre = np.repeat(res.moving_m[:, j], n, axis=0)            # (T n, 2), vehicle-major within a sample
        vb = obs.moving_vel_m_s[j]
        vel, pos = (np.ascontiguousarray(a.reshape(-1, 2)) for a in (res.vel_m_s, res.pos_m))
        hit = conflicts(vel, pos, np.ascontiguousarray(centre), float(vb[0]), float(vb[1]),
                        float(obs.moving_r_min_m[j]), g.a_max, g.response_s)
        out |= hit.reshape(T, n).any(axis=1)
    return out


def clearances(res: SimResult, mission: Mission) -> dict[str, np.ndarray]:
    """{obstacle id: (n,) smallest distance of each vehicle to that obstacle's safe radius
    over the whole run} (m; negative = inside it). Static and pop-up obstacles are judged
    over the whole run (they are there before they are known), moving ones along their track."""
    out = {}
    for o in mission.obstacles_known_at(np.inf):
        d = geometry.distance_to(res.pos_m, o.core_m).min(axis=0)      # from the centre, or a polygon's boundary
        out[o.id] = d - o.safe_radius_m
    for j, mv in enumerate(mission.moving_obstacles):
        d = np.linalg.norm(res.pos_m - res.moving_m[:, j][:, None, :], axis=2).min(axis=0)
        out[mv.id] = d - mv.safe_radius_m
    return out


def separations(res: SimResult) -> np.ndarray:
    """(n, n) smallest distance between every pair of vehicles over the run (m; inf on the diagonal)."""
    d = np.linalg.norm(res.pos_m[:, :, None, :] - res.pos_m[:, None, :, :], axis=3).min(axis=0)
    np.fill_diagonal(d, np.inf)
    return d


def fence_clearance(res: SimResult, mission: Mission) -> np.ndarray:
    """(n,) how far inside the geofence plus safety.geofence_margin_m each vehicle stayed
    at its worst, m (negative: beyond it): the fence polygons (gcs.mission.Mission.fence_m),
    or the area's rectangle, as the safety monitor judges them."""
    p = res.pos_m                                                # (T, n, 2)
    margin = mission.safety.geofence_margin_m
    if mission.fence_m:
        vert, first = geometry.cores([np.asarray(f, float) for f in mission.fence_m])
        inside = np.max(-geometry.signed_distance(p, vert, first), axis=-1)
    else:
        size = np.asarray(mission.area.size_m, float)
        inside = np.minimum(np.min(p, axis=-1), np.min(size - p, axis=-1))
    return (inside + margin).min(axis=0)


def violations(res: SimResult, mission: Mission, clear: dict[str, np.ndarray] | None = None) -> list[str]:
    """Every safe radius entered, every vehicle beyond the geofence (fence_clearance) and
    every pair closer than safety.min_separation_m, named;
    clear: clearances(res, mission) if already computed."""
    ids = [v.id for v in mission.vehicles]
    clear = clearances(res, mission) if clear is None else clear
    out = [f"{ids[i]} inside {oid}'s safe radius by {-c[i]:.2f} m" for oid, c in clear.items()
           for i in np.flatnonzero(c < 0)]
    fence = fence_clearance(res, mission)
    margin = mission.safety.geofence_margin_m
    out += [f"{ids[i]} beyond the geofence by {-fence[i]:.2f} m (past its {margin:g} m margin)"
            for i in np.flatnonzero(fence < 0)]
    sep = separations(res)
    lim = mission.safety.min_separation_m
    out += [f"{ids[i]} and {ids[j]} {sep[i, j]:.2f} m apart (< {lim:g} m)"
            for i in range(len(ids)) for j in range(i + 1, len(ids)) if sep[i, j] < lim]
    return out


def method_metrics(res: SimResult, mission: Mission, settle_s: float = 10.0) -> dict:
    """Per-vehicle figures for one SimResult (docs/commands.md, "gcs sim", names each key)."""
    ids = [v.id for v in mission.vehicles]
    err = np.linalg.norm(res.zeta_m, axis=2)                     # (T, n)
    sel = res.t_s >= settle_s
    speed = np.linalg.norm(res.vel_m_s, axis=2)
    static = mission.obstacles_known_at(np.inf)
    clear = clearances(res, mission)
    dt = np.diff(res.t_s)
    # before any cap: the command's own rate of change, and the achieved acceleration at the record rate
    cmd_acc = np.linalg.norm(np.diff(res.cmd_m_s, axis=0), axis=2) / dt[:, None] if len(dt) else np.zeros((1, len(ids)))
    ach_acc = np.linalg.norm(np.diff(res.vel_m_s, axis=0), axis=2) / dt[:, None] if len(dt) else np.zeros((1, len(ids)))
    cmd_speed = np.linalg.norm(res.cmd_m_s, axis=2)
    quiet = steady(res, mission)
    split = phases(res, mission)
    hold = holding(res, mission)                                # the same samples as split's holding figures
    # the final error: the median over the last FINAL_WINDOW_S, since one noisy progress sample
    # at the path's end turns the leader's frame (1 m at a 20 m offset for 3 degrees)
    last = res.t_s >= res.t_s[-1] - FINAL_WINDOW_S
    out = {}
    for i, vid in enumerate(ids):
        others = [np.linalg.norm(res.pos_m[:, i] - res.pos_m[:, j], axis=1).min() for j in range(len(ids)) if j != i]
        obs_d = {o.id: round(float(geometry.distance_to(res.pos_m[:, i], o.core_m).min()), 3) for o in static}
        for j, o in enumerate(mission.moving_obstacles):
            obs_d[o.id] = round(float(np.linalg.norm(res.pos_m[:, i] - res.moving_m[:, j], axis=1).min()), 3)
        conv = convergence_time(res.t_s, err[:, i])
        # the after-settling figures are None for a run that ends before settle_s
        settled = sel.any()
        out[vid] = {
            "formation_error_rms_m": round(float(np.sqrt(np.mean(err[sel, i] ** 2))), 4) if settled else None,
            "formation_error_rms_whole_m": round(float(np.sqrt(np.mean(err[:, i] ** 2))), 4),
            "formation_error_max_whole_m": round(float(err[:, i].max()), 4),
            "formation_error_rms_holding_m": round(float(np.sqrt(np.mean(err[hold, i] ** 2))), 4)
            if hold.any() else None,
            "formation_error_max_holding_m": round(float(err[hold, i].max()), 4) if hold.any() else None,
            "final_error_m": round(float(np.median(err[last, i])), 4),
            "steady_error_max_m": round(float(err[quiet, i].max()), 4) if quiet.any() else None,
            "converged_after_s": _round(convergence_after(res.t_s, err[:, i])),
            "clearance_m": {oid: round(float(c[i]), 3) for oid, c in clear.items()},
            "max_cmd_speed_m_s": round(float(cmd_speed[:, i].max()), 4),
            "max_cmd_accel_m_s2": round(float(cmd_acc[:, i].max()), 4),
            "max_achieved_accel_m_s2": round(float(ach_acc[:, i].max()), 4),
            "formation_error_max_m": round(float(err[sel, i].max()), 4) if settled else None,
            "convergence_time_s": None if conv is None else round(conv, 3),
            "min_vehicle_distance_m": round(float(min(others)), 3) if others else None,
            "min_obstacle_distance_m": obs_d,
            "max_speed_m_s": round(float(speed[:, i].max()), 4),
            "max_accel_m_s2": round(float(res.max_accel_m_s2[i]), 4),
            "cross_track_rms_m": round(float(np.sqrt(np.mean(res.cross_m[sel, i] ** 2))), 4) if settled else None,
        }
    found = violations(res, mission, clear)
    return {"vehicles": out, "phases": split, "leader": ids[mission.leader_index],
            "control_rate_hz": res.control_rate_hz,
            "seed": res.seed, "settle_s": settle_s, "violations": len(found), "violation_list": found,
            "events": [f"{t:.2f} s: {e}" for t, e in res.events]}


GATHERED_M = 2.0              # every follower's |zeta| under this: the formation has gathered
ENCOUNTER_PAD_M = 20.0        # a vehicle within a moving obstacle's influence radius plus this: an encounter
REFORMED_M = 2.0              # after an encounter, every follower under this for HOLD_S: re-formed


def holding(res: SimResult, mission: Mission) -> np.ndarray:
    """(T,) bool: the holding phase's samples, from the first at which every follower's
    formation error is under GATHERED_M to the end (none if that never happens)."""
    fol = [i for i in range(len(mission.vehicles)) if i != mission.leader_index]
    worst = np.linalg.norm(res.zeta_m[:, fol], axis=2).max(axis=1) if fol else np.zeros(len(res.t_s))
    return np.maximum.accumulate(worst < GATHERED_M)


def phases(res: SimResult, mission: Mission) -> dict:
    """The run split by state, nothing excluded inside either part: gathering, from the start
    until every follower's formation error first falls under GATHERED_M (0 for a mission
    that starts in formation), then holding, from there to the end of the run (the run ends
    when the formation arrives, or at the time limit). Followers' error RMS and maximum over
    holding and over the whole flight; within holding, the RMS during encounters (some
    vehicle within a moving obstacle's influence radius plus ENCOUNTER_PAD_M) and outside
    them; each encounter's time to re-form (from its end until every follower is under
    REFORMED_M for HOLD_S; None if never); arrival (SimResult.arrived_s) and the leader's
    distance to its goal at the end. Every figure names its span in its key."""
    t = res.t_s
    fol = [i for i in range(len(mission.vehicles)) if i != mission.leader_index]
    err = np.linalg.norm(res.zeta_m[:, fol], axis=2) if fol else np.zeros((len(t), 0))    # (T, followers)
    worst = err.max(axis=1) if fol else np.zeros(len(t))
    hold = holding(res, mission)
    k0 = int(np.argmax(hold)) if hold.any() else None
    near = np.zeros(len(t), bool)
    for j, mv in enumerate(mission.moving_obstacles):
        d = np.linalg.norm(res.pos_m - res.moving_m[:, j][:, None, :], axis=2).min(axis=1)
        near |= d < mv.influence_m + ENCOUNTER_PAD_M
    reform = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], near.astype(int), [0]])))
    for _a, b in zip(edges[::2], edges[1::2], strict=True):        # samples a .. b-1 in an encounter
        settled = convergence_time(t[b - 1:], worst[b - 1:], threshold_m=REFORMED_M) if b - 1 < len(t) else None
        reform.append(None if settled is None else round(float(settled - t[b - 1]), 2))
    tables = getattr(res, "tables", None)
    goal = tables[-1][1].points_m[mission.leader_index, -1] if tables else np.asarray(mission.goal_m)
    arrived_s = getattr(res, "arrived_s", None)

    def rms(sel: np.ndarray) -> float | None:
        return round(float(np.sqrt(np.mean(err[sel] ** 2))), 4) if fol and sel.any() else None

    def peak(sel: np.ndarray) -> float | None:
        return round(float(err[sel].max()), 4) if fol and sel.any() else None

    return {"gathering_s": None if k0 is None else round(float(t[k0] - t[0]), 2),
            "holding_rms_m": rms(hold), "holding_max_m": peak(hold),
            "whole_rms_m": rms(np.ones(len(t), bool)), "whole_max_m": peak(np.ones(len(t), bool)),
            "holding_encounter_rms_m": rms(hold & near), "holding_outside_rms_m": rms(hold & ~near),
            "encounters": len(reform), "reform_s": reform,
            "arrived": arrived_s is not None,
            "arrival_s": None if arrived_s is None else round(arrived_s, 2),
            "end_s": round(float(t[-1]), 2),
            "leader_to_goal_m": round(float(np.linalg.norm(res.pos_m[-1, mission.leader_index] - goal)), 3)}


def _round(x: float | None, nd: int = 3) -> float | None:
    return None if x is None else round(x, nd)


def ratios(improved: dict, traditional: dict, key: str = "formation_error_rms_whole_m") -> dict:
    """improved / traditional formation error RMS per vehicle over the whole flight (key:
    another per-vehicle figure; None where either run lacks it)."""
    def ratio(vid: str) -> float | None:
        a = improved["vehicles"][vid][key]
        b = traditional["vehicles"][vid][key]
        return None if a is None or b is None else round(a / max(b, 1e-9), 4)
    return {vid: ratio(vid) for vid in improved["vehicles"]}
