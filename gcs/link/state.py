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
    lla: tuple | None = None                  # the last GLOBAL_POSITION_INT, deg, deg, m
    fresh: bool = False                       # lla newer than pos_ned_m
    clock: deque = field(default_factory=lambda: deque(maxlen=100))   # (vehicle s, monotonic s) samples
    heartbeat_rx_s: float = -math.inf
    rx_s: float = -math.inf                   # monotonic time of the last frame of any kind
    latency_s: float = 0.0                    # one-way transport delay, real s (half the best TIMESYNC round trip)
    texts: list = field(default_factory=list)
    _clock_key: tuple | None = field(default=None, repr=False, compare=False)
    _clock_best: float = field(default=0.0, repr=False, compare=False)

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
        # max(tb + (now - rx) * rate) = now * rate + max(tb - rx * rate): the max is redone only
        # when a sample arrives (50 Hz), not on every call (the flight asks each tick, often)
        key = (len(self.clock), self.clock[-1], rate)
        if key != self._clock_key:
            self._clock_best = max(tb - rx * rate for tb, rx in self.clock)
            self._clock_key = key
        return self._clock_best + now * rate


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
