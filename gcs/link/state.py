"""A vehicle's state as its link has heard it, and the one conversion of its fixes to the
mission's NED frame."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pymap3d


class BootClock:
    """The last `window` (vehicle boot s, monotonic receive s) samples of a link, and the
    running maximum of tb - rx * rate over them for VehicleState.vehicle_time_s: a
    monotonic queue, so each sample costs O(1) amortised instead of a scan of the window
    (at 100 vehicles x 50 Hz the scan was a tenth of the ground station's time)."""

    def __init__(self, window: int = 100):
        self.samples: deque[tuple[float, float]] = deque(maxlen=window)
        self._n = 0                             # samples ever added: the queue's index
        self._rate: float | None = None
        self._best: deque[tuple[int, float]] = deque()             # (index, tb - rx * rate), values decreasing

    def __len__(self) -> int:
        return len(self.samples)

    def append(self, sample: tuple[float, float]) -> None:
        self.samples.append(sample)
        self._n += 1
        if self._rate is not None:
            self._push(self._n - 1, sample)

    def _push(self, k: int, sample: tuple[float, float]) -> None:
        v = sample[0] - sample[1] * self._rate  # type: ignore[operator]
        best = self._best
        while best and best[-1][1] <= v:
            best.pop()
        best.append((k, v))
        while best[0][0] <= k - self.samples.maxlen:  # type: ignore[operator]
            best.popleft()

    def best(self, rate: float) -> float:
        """max(tb - rx * rate) over the window (rebuilt when the rate changes)."""
        if rate != self._rate:
            self._rate, self._best = rate, deque()
            first = self._n - len(self.samples)
            for k, sample in enumerate(self.samples, first):
                self._push(k, sample)
        best: float = self._best[0][1]
        return best


@dataclass
class VehicleState:
    sysid: int | None = None
    custom_mode: int | None = None
    armed: bool = False
    system_status: int = 0
    landed_state: int = 0
    prearm_ok: bool = False
    pos_ned_m: np.ndarray | None = None       # mission NED frame
    vel_ned_m_s: np.ndarray | None = None
    pos_rx_s: float = -math.inf               # monotonic receive time of pos
    pos_time_s: float = math.nan              # the vehicle's timestamp of pos (its boot clock), s
    lla: tuple[float, float, float] | None = None                  # the last GLOBAL_POSITION_INT, deg, deg, m
    fresh: bool = False                       # lla newer than pos_ned_m
    clock: BootClock = field(default_factory=BootClock)   # (vehicle s, monotonic s) samples
    heartbeat_rx_s: float = -math.inf
    rx_s: float = -math.inf                   # monotonic time of the last frame of any kind
    latency_s: float = 0.0                    # one-way transport delay, real s (half the best TIMESYNC round trip)
    texts: list[str] = field(default_factory=list)

    def age_s(self, now: float, rate: float = 1.0) -> float:
        """How old the position is, real seconds: time since it arrived plus the time it
        spent on the way, or, if more, the vehicle's clock now (vehicle_time_s) less the
        fix's own timestamp. Why the clock: a fix that waited in a queue (a starved reader,
        a radio's buffer) arrives looking new; on PX4 under load UAV1's fixes came up to
        1.9 s later than the least delayed ones, and it flew into P1's safe radius on them."""
        arrived = now - self.pos_rx_s + self.latency_s
        vt = self.vehicle_time_s(now, rate)
        if vt is None or not math.isfinite(self.pos_time_s):
            return arrived
        return max(arrived, (vt - self.pos_time_s) / rate)

    def vehicle_time_s(self, now: float, rate: float) -> float | None:
        """The vehicle's clock now, from its message timestamps: of the recent samples, the
        least delayed one (transport delay only ever makes a sample look older); `rate` is
        vehicle seconds per real second (the stub's speed factor, 1 for a real vehicle)."""
        if not self.clock:
            return None
        # max(tb + (now - rx) * rate) = now * rate + max(tb - rx * rate), the max kept as samples arrive
        return self.clock.best(rate) + now * rate


def to_ned(links: Iterable[Any]) -> None:
    """Convert every link's newest geodetic fix to the mission's NED frame, in one
    vectorised call for all vehicles (a real geodetic conversion, not flat earth)."""
    todo = [lk for lk in links if lk.state.fresh and lk.state.lla is not None]
    if not todo:
        return
    lla = np.array([lk.state.lla for lk in todo])
    o = todo[0].origin
    n, e, d = pymap3d.geodetic2ned(lla[:, 0], lla[:, 1], lla[:, 2], *o)
    for k, lk in enumerate(todo):
        lk.state.pos_ned_m = np.array([n[k], e[k], d[k]])
        lk.state.fresh = False
