"""The safety monitor's state in flight: the limits for the obstacles known now (pop-ups
from their known_at_s on), a short velocity history for the acceleration, which vehicles
have climbed into the altitude band, and which violations were already reported.
gcs.safety does the checking."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gcs import safety

if TYPE_CHECKING:
    from gcs.mission import Mission

ACCEL_WINDOW_S = 0.5          # acceleration from velocity differences over this span (telemetry is 50 Hz, cm/s)
FLOOR_MARGIN_M = 1.0          # the altitude floor holds once a vehicle has been this far above it
HISTORY = 200                 # control ticks of velocity kept (4 s at 50 Hz)
REPORT_EVERY_S = 5.0          # the same violation is logged again at most this often
# a vehicle whose velocity has been this far from its command for this long is not flying its
# commands (a fly-away, a pilot's sticks): it is predicted on its own velocity, not on them
DISOBEY_M_S = 4.0
DISOBEY_S = 2.0


class SafetyWatch:
    def __init__(self, mission: Mission):
        self.m = mission
        self.limits = safety.Limits.of(mission)
        self.n = len(mission.vehicles)
        self._t = np.full((HISTORY, self.n), np.nan)          # ring buffers: sample times, velocities
        self._v = np.zeros((HISTORY, self.n, 2))
        self._k = 0
        self.at_altitude = np.zeros(self.n, bool)
        self.landing = np.zeros(self.n, bool)                 # told to land: the band's floor no longer applies
        self._known = mission.obstacles                       # the static obstacles self.limits holds
        self._reported: dict[tuple, float] = {}
        self.found: list[safety.Violation] = []
        self._off_s = np.zeros(self.n)                        # how long each has been off its command
        self._last_t: float | None = None

    def accel(self, sample_t_s: np.ndarray, vel_ned_m_s: np.ndarray) -> np.ndarray:
        """(n,) horizontal acceleration of each vehicle over the last ACCEL_WINDOW_S of its
        own sample times (the vehicle's clock, so a late or lost sample does not stretch or
        shrink the span); 0 until a vehicle has that much history."""
        now = self._k % HISTORY
        self._t[now], self._v[now] = sample_t_s, vel_ned_m_s[:, :2]
        self._k += 1
        span = self._t[now][None, :] - self._t                       # (H, n); NaN where never written
        with np.errstate(invalid="ignore"):
            # the newest sample at least the window old: the smallest such span
            span_ok = np.where(span >= ACCEL_WINDOW_S, span, np.inf)
        k = np.argmin(span_ok, axis=0)
        cols = np.arange(self.n)
        best = span_ok[k, cols]
        dv = np.linalg.norm(self._v[now] - self._v[k, cols], axis=1)
        return np.where(np.isfinite(best), dv / np.where(np.isfinite(best), best, 1.0), 0.0)

    def step(self, t_s: float, t_obstacles_s: float | None, pos_ned_m: np.ndarray, vel_ned_m_s: np.ndarray,
             cmd_ned_m_s: np.ndarray, active: np.ndarray,
             sample_t_s: np.ndarray | None = None) -> list[safety.Violation]:
        """The violations to act on this tick, each reported once per REPORT_EVERY_S.
        t_s: mission time; t_obstacles_s: the moving obstacles' clock (None before they move);
        sample_t_s (n,): each state's own timestamp (default t_s for all)."""
        # pop-up obstacles join once known: the moving obstacles' clock is the re-plan's (formation time)
        known = self.m.obstacles if t_obstacles_s is None else self.m.obstacles_known_at(t_obstacles_s)
        if len(known) != len(self._known):
            self._known, self.limits = known, safety.Limits.of(self.m, known)
        # the floor applies once a vehicle is clearly above it (a margin, so a climb that just
        # crosses it, or the extrapolation of a sample, does not read as falling below)
        self.at_altitude |= -pos_ned_m[:, 2] >= self.m.safety.altitude_band_m[0] + FLOOR_MARGIN_M
        accel = self.accel(np.full(self.n, t_s) if sample_t_s is None else sample_t_s, vel_ned_m_s)
        dt = 0.0 if self._last_t is None else max(t_s - self._last_t, 0.0)
        self._last_t = t_s
        off = np.linalg.norm(vel_ned_m_s[:, :2] - cmd_ned_m_s[:, :2], axis=1) > DISOBEY_M_S
        self._off_s = np.where(off, self._off_s + dt, 0.0)
        disobeying = self._off_s >= DISOBEY_S
        # a vehicle not flying its commands: its prediction holds its own velocity
        flown = np.where(disobeying[:, None], vel_ned_m_s, cmd_ned_m_s)
        found = safety.check(t_obstacles_s, pos_ned_m, vel_ned_m_s, flown, accel, self.limits, active,
                             self.at_altitude & ~self.landing)
        self.found = found                                    # all of this tick's, reported or not
        out = []
        for v in found:
            key = (v.kind, v.vehicles, v.what, v.predicted)
            if t_s - self._reported.get(key, -np.inf) >= REPORT_EVERY_S:
                self._reported[key] = t_s
                out.append(v)
        return out
