"""Metrics of a flown or simulated mission, the same keys for `gcs sim --json` and
`gcs fly`'s metrics.json. Pure functions of recorded arrays."""

from __future__ import annotations

import numpy as np

CONVERGED_M = 2.0             # |zeta| below this, and staying below for HOLD_S, counts as converged
HOLD_S = 2.0


def convergence_time(t_s: np.ndarray, err_m: np.ndarray) -> float | None:
    """First time after which err stays below CONVERGED_M for HOLD_S; None if never."""
    below = err_m < CONVERGED_M
    for k in np.flatnonzero(below & ~np.concatenate([[False], below[:-1]])):
        end = np.searchsorted(t_s, t_s[k] + HOLD_S)
        if end <= len(t_s) and below[k:end].all() and t_s[min(end, len(t_s) - 1)] - t_s[k] >= HOLD_S - 1e-9:
            return float(t_s[k])
    return None


def method_metrics(res, mission, settle_s: float = 10.0) -> dict:
    """Per-vehicle figures for one SimResult (see README for each key)."""
    ids = [v.id for v in mission.vehicles]
    err = np.linalg.norm(res.zeta_m, axis=2)                     # (T, n)
    sel = res.t_s >= settle_s
    speed = np.linalg.norm(res.vel_m_s, axis=2)
    static = mission.obstacles_known_at(np.inf)
    out = {}
    for i, vid in enumerate(ids):
        others = [np.linalg.norm(res.pos_m[:, i] - res.pos_m[:, j], axis=1).min() for j in range(len(ids)) if j != i]
        obs_d = {o.id: round(float(np.linalg.norm(res.pos_m[:, i] - np.asarray(o.center_m), axis=1).min()), 3)
                 for o in static}
        for j, o in enumerate(mission.moving_obstacles):
            obs_d[o.id] = round(float(np.linalg.norm(res.pos_m[:, i] - res.moving_m[:, j], axis=1).min()), 3)
        conv = convergence_time(res.t_s, err[:, i])
        out[vid] = {
            "formation_error_rms_m": round(float(np.sqrt(np.mean(err[sel, i] ** 2))), 4),
            "formation_error_max_m": round(float(err[sel, i].max()), 4),
            "convergence_time_s": None if conv is None else round(conv, 3),
            "min_vehicle_distance_m": round(float(min(others)), 3) if others else None,
            "min_obstacle_distance_m": obs_d,
            "max_speed_m_s": round(float(speed[:, i].max()), 4),
            "max_accel_m_s2": round(float(res.max_accel_m_s2[i]), 4),
            "cross_track_rms_m": round(float(np.sqrt(np.mean(res.cross_m[sel, i] ** 2))), 4),
        }
    return {"vehicles": out, "leader": ids[mission.leader_index], "control_rate_hz": res.control_rate_hz,
            "seed": res.seed, "settle_s": settle_s, "events": [f"{t:.2f} s: {e}" for t, e in res.events]}


def ratios(improved: dict, traditional: dict) -> dict:
    """improved / traditional formation error RMS per vehicle."""
    return {vid: round(improved["vehicles"][vid]["formation_error_rms_m"]
                       / max(traditional["vehicles"][vid]["formation_error_rms_m"], 1e-9), 4)
            for vid in improved["vehicles"]}
