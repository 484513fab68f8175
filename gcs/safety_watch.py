"""The safety monitor's state in flight: the limits for the obstacles known now, a short
velocity history for the acceleration, which vehicles have climbed into the altitude
band, and which violations were already reported. gcs.safety does the checking."""

from __future__ import annotations

from collections import deque

import numpy as np

from gcs import safety

ACCEL_WINDOW_S = 0.5          # acceleration from velocity differences over this span (telemetry is 50 Hz, cm/s)
REPORT_EVERY_S = 5.0          # the same violation is logged again at most this often


class SafetyWatch:
    def __init__(self, mission):
        self.m = mission
        self.limits = safety.Limits.of(mission)
        self.n = len(mission.vehicles)
        self._hist: deque = deque()
        self.at_altitude = np.zeros(self.n, bool)
        self._reported: dict[tuple, float] = {}

    def obstacles_now(self, static) -> None:
        """The static obstacles known from now on (a pop-up one became known)."""
        self.limits = safety.Limits.of(self.m, static)

    def step(self, t_s: float, t_obstacles_s: float | None, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray,
             cmd_ned_m_s: np.ndarray, active: np.ndarray) -> list[safety.Violation]:
        """The violations to act on this tick, each reported once per REPORT_EVERY_S.
        t_s: mission time; t_obstacles_s: the moving obstacles' clock (None before they move)."""
        self.at_altitude |= -pos_ned_m[:, 2] >= self.m.safety.altitude_band_m[0]
        self._hist.append((t_s, vel_ned_m_s[:, :2].copy()))
        while len(self._hist) > 2 and t_s - self._hist[1][0] >= ACCEL_WINDOW_S:
            self._hist.popleft()
        t0, v0 = self._hist[0]
        accel = np.linalg.norm(vel_ned_m_s[:, :2] - v0, axis=1) / (t_s - t0) if t_s - t0 >= ACCEL_WINDOW_S else None
        lim = self.limits
        if t_obstacles_s is None:                      # moving obstacles not yet under way
            lim = safety.Limits(**{**lim.__dict__, "moving_start_m": np.zeros((0, 2)),
                                   "moving_vel_m_s": np.zeros((0, 2)), "moving_safe_m": np.zeros(0),
                                   "moving_ids": ()})
        found = safety.check(t_obstacles_s or 0.0, pos_ned_m, vel_ned_m_s, cmd_ned_m_s, accel, lim, active,
                             self.at_altitude)
        out = []
        for v in found:
            key = (v.kind, v.vehicles, v.what, v.predicted)
            if t_s - self._reported.get(key, -np.inf) >= REPORT_EVERY_S:
                self._reported[key] = t_s
                out.append(v)
        return out
