"""Mission time for a flight: seconds on the vehicles' clock since the flight started.

At a speed factor K the stub's (or SIH's) clock runs K times faster than ours, and the
moving obstacle, the time-outs and every duration must follow the vehicles' time, not
ours. Until the leader's first timestamp arrives, real time times K stands in."""

from __future__ import annotations

import time
from collections.abc import Callable

from gcs.link.protocol import Link


class MissionClock:
    def __init__(self, speed_factor: float, leader_link: Callable[[], Link | None]):
        """leader_link() gives the leader's link, or None before the links are open."""
        self.k = speed_factor
        self._leader_link = leader_link
        self.t_start = time.monotonic()
        self._vt0: float | None = None

    def restart(self) -> None:
        """Mission time 0 is now (called once the links are open)."""
        self.t_start = time.monotonic()

    def now(self) -> float:
        """Mission time, s: the leader's vehicle time minus its value at the start."""
        mono = time.monotonic()
        link = self._leader_link()
        if link is not None:
            vt = link.state.vehicle_time_s(mono, self.k)
            if vt is not None:
                if self._vt0 is None:
                    self._vt0 = vt - (mono - self.t_start) * self.k
                return vt - self._vt0
        return (mono - self.t_start) * self.k
