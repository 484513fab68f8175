"""Link faults as transport wrappers (docs/architecture.md rule 10): packet loss, latency with
jitter, and a link that goes dead at a set time. Wrap a `send(bytes)` callable; the
logic behind it never knows. Times are simulated seconds from the stub's clock."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class Faults:
    loss: float = 0.0              # probability a datagram is dropped, each direction
    latency_s: float = 0.0         # one-way delay, simulated seconds
    jitter_s: float = 0.0          # uniform extra delay in [0, jitter]
    dead_at_s: float | None = None  # from then on nothing passes...
    back_at_s: float | None = None  # ...until then (None: for good)

    @property
    def active(self) -> bool:
        return self.loss > 0 or self.latency_s > 0 or self.jitter_s > 0 or self.dead_at_s is not None

    def dead(self, now_s: float) -> bool:
        return self.dead_at_s is not None and now_s >= self.dead_at_s and (self.back_at_s is None
                                                                          or now_s < self.back_at_s)


class FaultyPipe:
    """send(data) through the faults: maybe dropped, maybe delayed, then forwarded."""

    def __init__(self, forward: Callable[[bytes], None], faults: Faults, now: Callable[[], float],
                 speed_factor: float, rng: np.random.Generator):
        self.forward, self.faults, self.now, self.k, self.rng = forward, faults, now, speed_factor, rng
        self.dropped = 0

    def __call__(self, data: bytes) -> None:
        f = self.faults
        if f.dead(self.now()) or (f.loss > 0 and self.rng.random() < f.loss):
            self.dropped += 1
            return
        delay = f.latency_s + (self.rng.uniform(0, f.jitter_s) if f.jitter_s > 0 else 0.0)
        if delay <= 0:
            self.forward(data)
        else:
            asyncio.get_running_loop().call_later(delay / self.k, self.forward, bytes(data))
