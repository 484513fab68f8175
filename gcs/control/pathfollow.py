"""L1 path following on tabulated paths (eq. 17-18, docs/paper-reading.md §7), vectorised over vehicles.

Each vehicle follows its own table (gcs.planning.formation.PathTables); `idx` is its progress
on the shared leader arc-length grid, searched in a window so that a vehicle keeps its
place where a path comes back near itself.
"""

from __future__ import annotations

import numpy as np

BACK_SAMPLES = 20            # how far behind its last place a vehicle may be found (samples)
AHEAD_SAMPLES = 240          # and how far ahead
TURN_SPEED_FLOOR_M_S = 1.0    # the course turns at most a_max / this (rad/s): no spin at low speed
L1_MIN_M = 1e-6              # the L1 vector's length at least (a vehicle on its reference point)


def _window(idx: np.ndarray, n_samples: int) -> np.ndarray:
    """(n, W) table indices around each vehicle's progress."""
    return np.clip(idx[:, None] + np.arange(-BACK_SAMPLES, AHEAD_SAMPLES)[None, :], 0, n_samples - 1)


def nearest(points: np.ndarray, pos: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest table sample of each vehicle's own path. points (n, N, 2), pos (n, 2),
    idx (n,) progress hint -> (new idx (n,), distance to the path (n,) m)."""
    n, N, _ = points.shape
    cols = _window(idx, N)
    rows = np.arange(n)[:, None]
    d2 = np.sum((points[rows, cols] - pos[:, None, :]) ** 2, axis=-1)
    k = np.argmin(d2, axis=1)
    return cols[np.arange(n), k], np.sqrt(d2[np.arange(n), k])


def l1_reference(points: np.ndarray, pos: np.ndarray, idx: np.ndarray, cross_m: np.ndarray,
                 l1_m: float) -> np.ndarray:
    """The L1 reference point (n, 2): where the circle of radius L1 round the vehicle meets
    its path ahead of it; the path's end when the circle reaches past it; the nearest path
    point when the vehicle is farther than L1 from the path (docs/paper-reading.md §7)."""
    n, N, _ = points.shape
    cols = np.clip(idx[:, None] + np.arange(AHEAD_SAMPLES)[None, :], 0, N - 1)
    rows = np.arange(n)[:, None]
    d = np.linalg.norm(points[rows, cols] - pos[:, None, :], axis=-1)
    outside = d >= l1_m
    first = np.where(outside.any(axis=1), np.argmax(outside, axis=1), AHEAD_SAMPLES - 1)
    ref = points[np.arange(n), cols[np.arange(n), first]]
    far = cross_m >= l1_m
    ref[far] = points[np.arange(n)[far], idx[far]]
    return ref


def l1_course_rate(course_rad: np.ndarray, speed_m_s: np.ndarray, pos: np.ndarray, ref: np.ndarray,
                   a_max: float) -> np.ndarray:
    """d(course)/dt from the L1 law (eq. 17): a_cmd = 2 V^2 sin(eta) / L1, eta the angle
    from the desired velocity (along `course_rad`) to the L1 vector; course rate = a / V
    (eq. 2), with |a| <= a_max; below TURN_SPEED_FLOOR_M_S the rate is that speed's (as
    V -> 0, a / V grew without bound and the course spun near the goal)."""
    l1 = ref - pos
    l1_len = np.maximum(np.linalg.norm(l1, axis=1), L1_MIN_M)
    eta = np.angle(np.exp(1j * (np.arctan2(l1[:, 1], l1[:, 0]) - course_rad)))
    v = np.maximum(speed_m_s, TURN_SPEED_FLOOR_M_S)
    a_cmd = np.clip(2.0 * v * v * np.sin(eta) / l1_len, -a_max, a_max)      # eq. 17
    # past 90 degrees sin(eta) shrinks again: turn at the limit towards the reference
    a_cmd = np.where(np.abs(eta) > np.pi / 2, np.sign(eta) * a_max, a_cmd)
    return a_cmd / v
