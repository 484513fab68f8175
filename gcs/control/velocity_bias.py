"""Each vehicle's velocity-estimate error, observed in flight (not in the paper).

PX4's velocity estimate is off the vehicle's true velocity by 0.2-0.4 m/s RMS in flight,
for seconds at a time, while its position estimate stays within a few decimetres of the
truth (docs/px4-behaviour.md, "The velocity estimate in flight"). PX4's velocity loop
tracks that estimate, so the vehicle flies its setpoint plus the error's opposite, and the
paths' laws see it only as a slow drift off the path. So gcs fly observes the error as the
reported velocity less the velocity the positions show, low-passed over tau_s:

    b' = (v - dp/dt - b) / tau_s

The positions are the tick's, each fix dead-reckoned with its velocity to the tick (as
gcs.flight.tick gives them): between two fixes dp/dt is then the reported velocity, and
over them the sum of the differences telescopes to the fixes' own motion, however they
fall on the ticks. The laws then fly on
v - b, and the setpoint sent is the laws' plus b, which PX4's loop turns into the laws'.
A vehicle whose state is stale keeps its estimate; |b| is capped at MAX_M_S. gcs sim
flies the model, whose estimate is the truth, and does not use it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MAX_M_S = 1.0           # the largest error believed (the measured one reached 0.75 m/s)


@dataclass
class VelocityBias:
    """tau_s: the filter's time constant, s (0: off, b stays 0); bias_m_s (n, 2) the
    estimate; last_pos_m (n, 2) the positions of the last update (None before the first)."""
    n: int
    tau_s: float
    bias_m_s: np.ndarray = field(init=False)
    last_pos_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.bias_m_s = np.zeros((self.n, 2))

    def update(self, pos_m: np.ndarray, vel_m_s: np.ndarray, dt_s: float, fresh: np.ndarray) -> np.ndarray:
        """One tick: positions and reported velocities (n, 2), the tick's dt_s, fresh (n,)
        bool whose state is new enough to learn from; returns the estimate (n, 2)."""
        if self.tau_s > 0.0 and self.last_pos_m is not None and dt_s > 0.0:
            raw = vel_m_s - (pos_m - self.last_pos_m) / dt_s
            step = np.where(fresh[:, None], min(dt_s / self.tau_s, 1.0) * (raw - self.bias_m_s), 0.0)
            b = self.bias_m_s + step
            norm = np.linalg.norm(b, axis=1, keepdims=True)
            self.bias_m_s = b * np.minimum(1.0, MAX_M_S / np.maximum(norm, 1e-12))
        self.last_pos_m = np.array(pos_m, float)
        return self.bias_m_s
