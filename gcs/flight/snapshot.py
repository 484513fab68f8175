"""Read-only pictures of a flight. A Snapshot is what the terminal view and the live map
show, and all they read: a view asks the flight for one (Flight.snapshot) at its own rate
(4 Hz and 10 Hz), so nothing is built at the control rate for them. A TickSample is one
control tick as the flight publishes it to the recorder, all the recorder reads of it. The
arrays are write-protected, so neither can change the flight through them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.mission import Mission


@dataclass(frozen=True)
class Snapshot:
    """The flight at mission time t_s; per-vehicle arrays shaped (n, ...) in mission order."""

    mission: Mission
    t_s: float                          # mission time, s
    phase: str                          # gcs.flight.supervisor.Phase's value
    done: bool                          # the flight is over (the final picture)
    t_formation_s: float | None         # time since the formation began, s (None: not yet)
    progress_m: tuple[float, float] | None   # (flown, length) of the leader's path, m
    plans: tuple                        # every plan so far (gcs.planning.formation.PathTables), oldest first
    ids: tuple[str, ...]
    leader: int
    pos_ned_m: np.ndarray               # (n, 3) mission NED, NaN where not yet heard
    vel_ned_m_s: np.ndarray             # (n, 2)
    error_m: np.ndarray | None          # (n,) formation error norm, m (None before the formation)
    modes: tuple[str, ...]              # PX4 mode names ("-": not yet heard)
    armed: tuple[bool, ...]
    links: tuple[str, ...]              # "ok", "stale" or "lost"
    link_age_s: np.ndarray              # (n,) age of the newest position in mission seconds, NaN: none yet


@dataclass(frozen=True)
class FormationSample:
    """The formation phase's part of one tick (formation time; arrays (n, ...) in mission order)."""
    t_s: float                          # s since the formation began
    v_out_m_s: np.ndarray               # (n, 2) V_out, the laws' command before the tracking stage
    cross_m: np.ndarray                 # (n,) distance to own path
    moving_m: np.ndarray                # (m, 2) the moving obstacles' centres
    avoid_m_s: np.ndarray               # (n,) the avoidance integral's size (eq. 25)
    arrived: bool                       # the formation arrived at this tick


@dataclass(frozen=True)
class TickSample:
    """One control tick as the flight publishes it to the recorder: all the recorder reads
    of the tick (gcs.flight.recorder.Recorder.take), its arrays write-protected copies."""
    t_s: float                          # mission time, s
    phase: str                          # gcs.flight.supervisor.Phase's value
    pos_ned_m: np.ndarray               # (n, 3) mission NED, carried forward over each fix's age
    vel_ned_m_s: np.ndarray             # (n, 2)
    cmd_ned_m_s: np.ndarray             # (n, 3) the setpoints sent
    zeta_sf_m: np.ndarray               # (n, 2) formation error in the leader's SF frame (zeros outside it)
    plans: tuple = ()                   # (formation time, PathTables) of every plan made this tick
    formation: FormationSample | None = None   # in the formation phase


def frozen(a: np.ndarray) -> np.ndarray:
    """a, write-protected (a copy: the flight keeps writing its own)."""
    out = np.array(a, dtype=float, copy=True)
    out.setflags(write=False)
    return out
