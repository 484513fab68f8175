"""Consensus speed coordination (eq. 19, docs/paper-reading.md §7)."""

from __future__ import annotations

import numpy as np


def sigmoid(x: np.ndarray) -> np.ndarray:
    """f(x) = 2 / (1 + e^-x) - 1, in (-1, 1) (eq. 19)."""
    return 2.0 / (1.0 + np.exp(-x)) - 1.0


def coordinate(v_d: np.ndarray, along_error_m: np.ndarray, delta_v: float | np.ndarray,
               gain_1_m: float = 1.0) -> np.ndarray:
    """V_r = V_d - dv f(e) along V_d (eq. 19): e > 0 is ahead of the slot, so it slows.
    v_d (n, 2), along_error_m (n,) -> (n, 2)."""
    speed = np.linalg.norm(v_d, axis=1, keepdims=True)
    unit = v_d / np.maximum(speed, 1e-9)
    return v_d - (delta_v * sigmoid(gain_1_m * along_error_m))[:, None] * unit
