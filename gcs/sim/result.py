"""The one record of a flown or simulated mission: what gcs.sim.metrics and gcs.ui.plot read,
whether it came from gcs.sim (the in-process simulation) or gcs.flight.fly (a MAVLink flight,
through gcs.flight.recorder.FlightRecord.result)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _empty() -> np.ndarray:
    return np.zeros(0)


@dataclass
class SimResult:
    method: str
    seed: int | None                       # None for a flight (its noise is real)
    control_rate_hz: float
    t_s: np.ndarray = field(default_factory=_empty)  # (T,)
    pos_m: np.ndarray = field(default_factory=_empty)  # (T, n, 2) true NED positions
    vel_m_s: np.ndarray = field(default_factory=_empty)  # (T, n, 2) true velocities
    cmd_m_s: np.ndarray = field(default_factory=_empty)  # (T, n, 2) V_out
    zeta_m: np.ndarray = field(default_factory=_empty)  # (T, n, 2) formation error (true positions, leader's SF frame)
    cross_m: np.ndarray = field(default_factory=_empty)  # (T, n) distance to own path
    moving_m: np.ndarray = field(default_factory=_empty)  # (T, m, 2) moving obstacle centres
    avoid_m_s: np.ndarray | None = None  # (T, n) |the avoidance term| (eq. 25's w) after each tick
    max_accel_m_s2: np.ndarray = field(default_factory=_empty)  # (n,) at the physics rate (sim), from telemetry (fly)
    tables: list = field(default_factory=list)       # (t_s, PathTables) per plan, first at 0
    events: list = field(default_factory=list)       # (t_s, text)
    pace: list = field(default_factory=list)         # (t_s, pace, the lag's pace, cleared, margin m) per
                                                     # formation-level decision (gcs.control.formation_level)
    arrived_s: float | None = None                   # when the formation arrived; None: the time limit came first

    def truncate(self, ticks: int) -> None:
        """Keep the first `ticks` rows of every per-tick array (a run that arrived early)."""
        for name in ("t_s", "pos_m", "vel_m_s", "cmd_m_s", "zeta_m", "cross_m", "moving_m", "avoid_m_s"):
            a = getattr(self, name)
            if a is not None and len(a) > ticks:
                setattr(self, name, a[:ticks])
