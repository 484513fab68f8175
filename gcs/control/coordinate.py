"""Consensus speed coordination (eq. 19, docs/paper-reading.md §7), with the formation's
pace (docs/avoidance.md, "Timing"): the shared path parameter's speed as a fraction of
the plan's."""

from __future__ import annotations

import numpy as np

CROSS_FLOOR_1_S = 0.5      # below pace 1, a vehicle off its path keeps this much speed per metre off it
CATCH_FREE_M = 4.0         # the catch-up term acts on the along-track error beyond this (eq. 19 alone within it)


def sigmoid(x: np.ndarray) -> np.ndarray:
    """f(x) = 2 / (1 + e^-x) - 1, in (-1, 1) (eq. 19)."""
    return 2.0 / (1.0 + np.exp(-x)) - 1.0


def coordinate(v_d: np.ndarray, along_error_m: np.ndarray, delta_v: float | np.ndarray,
               gain_1_m: float = 1.0, pace: float = 1.0, leader: int = -1,
               cross_track_m: np.ndarray | None = None, catch_up_1_s: float | np.ndarray = 0.0,
               v_max: float = np.inf) -> np.ndarray:
    """V_r = pace V_d - dv f(e) along V_d (eq. 19 at pace 1 with no catch-up): e > 0 is ahead
    of the slot, so it slows. Beyond the paper (docs/paper-reading.md §7):

    - catch_up_1_s (a float or one per vehicle): beyond CATCH_FREE_M of along-track error, a proportional term
      catch_up (|e| - CATCH_FREE_M) adds to dv f(e), so that a vehicle tens of metres off its
      slot (the paper mission starts its followers 40 m off) closes at more than dv;
    - below pace 1 (the formation waits or slows, gcs.control.formation_level) a follower
      behind its slot keeps its catch-up speed |V_d| + dv (its authority behind is dv + (1 -
      pace) |V_d|), while the leader, which carries the shared parameter, speeds up for its
      followers by at most pace times that, so that the formation cannot creep on while it
      waits; and a vehicle off its path (cross_track_m (n,)) keeps (1 - pace) min(
      CROSS_FLOOR_1_S cross, |V_d|) to reach it (one ahead of its slot would otherwise stop
      beside its path);
    - |V_r| stays in [0, v_max] along V_d, never reversed (at pace 1 with no catch-up eq.
      18's band already keeps it so; eq. 25's band applies v_min after).

    v_d (n, 2), along_error_m (n,), leader: its row (-1: none) -> (n, 2)."""
    speed = np.linalg.norm(v_d, axis=1)
    unit = v_d / np.maximum(speed, 1e-9)[:, None]
    f = sigmoid(gain_1_m * along_error_m)
    extra = catch_up_1_s * np.maximum(np.abs(along_error_m) - CATCH_FREE_M, 0.0)
    behind = (delta_v + max(1.0 - pace, 0.0) * speed) * -f + extra
    if leader >= 0:
        behind = np.where(np.arange(len(speed)) == leader, (delta_v * -f + extra) * min(pace, 1.0), behind)
    change = np.where(f > 0.0, -(delta_v * f + extra), behind)          # the speed's change, m/s
    floor = 0.0 if cross_track_m is None else max(1.0 - pace, 0.0) * np.minimum(CROSS_FLOOR_1_S * cross_track_m, speed)
    return np.clip(pace * speed + change, floor, v_max)[:, None] * unit
