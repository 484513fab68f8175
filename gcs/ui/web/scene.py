"""What the map page draws, as plain JSON-ready dicts (pure functions, no I/O).

A *scene* is what changes rarely: the area, the obstacles, the vehicles and the planned
paths (a new plan after each re-plan). A *frame* is one moment: mission time, phase and
every vehicle's position, velocity, formation error and link state, the moving
obstacles' positions and which pop-up obstacles are known. Positions are NED metres in
the mission frame ([north, east]); times are mission seconds (`t_s`, the vehicles'
clock since the flight started) and formation seconds (`tf_s`, since the formation
phase began: the moving obstacles and the pop-ups run on it, as in gcs.flight.tick)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.mission import geometry

if TYPE_CHECKING:
    from gcs.mission import Mission
    from gcs.planning.formation import PathTables

PATH_STEP_M = 2.0            # planned paths are sent every this many metres of the leader's arc
# one colour per vehicle, leader first (Tableau 10: tells ten vehicles apart, also in grey print)
COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
           "#bcbd22", "#17becf")


def _r(x: Any, nd: int = 2) -> Any:
    """Rounded for JSON: a float, or nested lists of floats (None stays None)."""
    if x is None:
        return None
    a = np.asarray(x, dtype=float)
    return np.round(a, nd).tolist() if a.ndim else round(float(a), nd)


def plan_entry(tf_s: float, tables: PathTables) -> dict:
    """One plan: formation time it was made, every vehicle's path (n, k, 2) every ~PATH_STEP_M."""
    ds = float(tables.s_m[1] - tables.s_m[0]) if tables.n_samples > 1 else 1.0
    step = max(1, int(round(PATH_STEP_M / max(ds, 1e-9))))
    idx = np.unique(np.r_[np.arange(0, tables.n_samples, step), tables.n_samples - 1])
    return {"tf_s": _r(tf_s, 3), "paths_m": _r(tables.points_m[:, idx, :])}


def plan_entries(tables: list) -> list[dict]:
    """A flight's record.tables [(t, PathTables)] as plan_entry()s: the first plan was made
    before the formation (formation time 0), each re-plan at its formation time (as
    gcs.flight.tick records them)."""
    return [plan_entry(0.0 if k == 0 else t, tab) for k, (t, tab) in enumerate(tables)]


def scene(mission: Mission, plans: list[dict]) -> dict:
    """The page's static picture: plans are plan_entry()s, oldest first."""
    lead = mission.leader_index

    def obstacle(o: Any) -> dict:
        out = {"id": o.id, "center_m": _r(o.center_m), "radius_m": _r(o.radius_m),
               "safe_radius_m": _r(o.safe_radius_m), "known_at_s": _r(o.known_at_s, 3)}
        if o.polygon_m:                    # a polygon: its body and its safe margin's outline
            out["polygon_m"] = _r(o.polygon_m)
            out["safe_outline_m"] = _r(geometry.outline(np.array(o.polygon_m), o.safe_radius_m)[::2])
        return out

    return {"name": mission.name, "area_m": _r(mission.area.size_m), "start_m": _r(mission.start_m),
            "goal_m": _r(mission.goal_m),
            "obstacles": [obstacle(o) for o in mission.obstacles],
            "popups": [obstacle(o) for o in mission.popup_obstacles],
            "fence_m": [_r(f) for f in mission.fence_m],
            "moving": [{"id": o.id, "start_m": _r(o.start_m), "vel_m_s": _r(o.velocity_ne_m_s, 3),
                        "safe_radius_m": _r(o.safe_radius_m), "influence_m": _r(o.influence_m)}
                       for o in mission.moving_obstacles],
            "vehicles": [{"id": v.id, "leader": i == lead, "colour": COLOURS[i % len(COLOURS)]}
                         for i, v in enumerate(mission.vehicles)],
            "plans": plans}


def frame(mission: Mission, t_s: float, tf_s: float | None, phase: str, pos_ned_m: np.ndarray,
          vel_ned_m_s: np.ndarray, err_m: np.ndarray | None, link: list[str], mode: list[str],
          armed: list[bool | None], done: bool = False) -> dict:
    """One moment. pos_ned_m (n, 3), vel_ned_m_s (n, 2): a row of NaN for a vehicle not
    heard yet; err_m: (n,) formation error magnitude, m, or None outside the formation
    phase; link: per vehicle "ok", "stale" or "lost"; mode: PX4 mode names; link, mode and
    armed are "-", "-" and None where not known (a replay). Rounded with one numpy call
    per array, not per value: a frame is built in the flight's event loop."""
    tf = 0.0 if tf_s is None else tf_s       # before the formation the moving obstacles wait at their start
    heard = ~np.isnan(pos_ned_m[:, 0])
    pos = np.round(pos_ned_m, 2).tolist()
    vel = np.round(np.nan_to_num(vel_ned_m_s[:, :2]), 2).tolist()
    err = [None] * len(pos) if err_m is None else np.round(err_m, 2).tolist()
    vehicles = [{"pos_m": pos[i] if heard[i] else None, "vel_m_s": vel[i] if heard[i] else None, "err_m": err[i],
                 "link": link[i], "mode": mode[i], "armed": armed[i]} for i in range(len(pos))]
    moving = [o.position_ne_m(tf) for o in mission.moving_obstacles]
    return {"t_s": round(t_s, 3), "tf_s": None if tf_s is None else round(tf_s, 3), "phase": phase, "done": done,
            "vehicles": vehicles, "moving_m": np.round(moving, 2).tolist() if moving else [],
            "known": [o.id for o in mission.popup_obstacles if tf_s is not None and o.known_at_s <= tf_s]}
