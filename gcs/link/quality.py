"""What the link is doing, measured from what arrives: the fraction of the
vehicle's frames lost on the way, from MAVLink's sequence numbers, and each message's
arrival rate. Pure bookkeeping, no I/O: the link calls seen() for every frame it takes.

The sequence number is one byte per sending component, incremented for every frame it
sends (MAVLink's packet `seq`), so a gap of k means k frames lost; a backward step is a
reordering or a restart and counts as nothing.
"""

from __future__ import annotations

import math
from collections import deque

WINDOW = 1000                 # frames over which the loss fraction is measured
RATE_SAMPLES = 64             # arrivals per message type kept for its rate
FAIL_P = 1e-4                 # a command's retries are chosen so it fails at most this often on a working link
MAX_TRIES = 60                # and never more than this many (at 0.5 s each: half a minute)
HEARTBEAT_PERIOD_S = 1.0      # PX4 sends HEARTBEAT at 1 Hz (vehicle time)


class LinkQuality:
    def __init__(self) -> None:
        self._last_seq: dict[int, int] = {}                  # per source component
        self._lost: deque[int] = deque(maxlen=WINDOW)             # per frame taken: how many were lost before it
        self._arrivals: dict[str, deque[float]] = {}                # message type -> monotonic receive times

    def seen(self, compid: int, seq: int, msg_type: str, now_s: float) -> None:
        """One frame taken: its source component, sequence number (0-255), type, and when (monotonic s)."""
        last = self._last_seq.get(compid)
        gap = 0 if last is None else (seq - last - 1) % 256
        self._lost.append(gap if gap < 128 else 0)            # a step back: reordered or restarted
        self._last_seq[compid] = seq
        self._arrivals.setdefault(msg_type, deque(maxlen=RATE_SAMPLES)).append(now_s)

    def loss_fraction(self) -> float:
        """The fraction of the vehicle's frames lost over the last WINDOW taken (0 with none yet)."""
        lost = sum(self._lost)
        total = lost + len(self._lost)
        return lost / total if total else 0.0

    def rate_hz(self, msg_type: str, now_s: float, horizon_s: float = 2.0) -> float:
        """msg_type's arrival rate over the last horizon_s (monotonic, real) seconds, Hz
        (real); 0 when fewer than two arrived in that time."""
        times = [t for t in self._arrivals.get(msg_type, ()) if t >= now_s - horizon_s]
        if len(times) < 2:
            return 0.0
        return (len(times) - 1) / max(now_s - times[0], times[-1] - times[0], 1e-9)


def tries_for(loss_fraction: float, base: int) -> int:
    """Tries a command needs so that it and its answer both get through with probability
    1 - FAIL_P at this loss (each way): at least `base`, at most MAX_TRIES."""
    through = (1.0 - min(max(loss_fraction, 0.0), 0.99)) ** 2
    if through >= 1.0:
        return base
    need = math.ceil(math.log(FAIL_P) / math.log(1.0 - through))
    return int(min(max(base, need), MAX_TRIES))


def heartbeats_for(loss_fraction: float) -> int:
    """Periods of a one-way stream to wait so that at least one gets through with
    probability 1 - FAIL_P at this loss (0 on a clean link), at most MAX_TRIES."""
    p = min(max(loss_fraction, 0.0), 0.99)
    if p <= 0.0:
        return 0
    return int(min(math.ceil(math.log(FAIL_P) / math.log(p)), MAX_TRIES))


LAG_BIN_S = 0.0005            # the receive lag's histogram: half-millisecond bins ...
LAG_BINS = 4000               # ... up to 2 s (the last bin holds everything longer)


class ReceiveLag:
    """How long each position fix waited before the ground station read it, beyond the
    least delayed fix of the last two seconds (gcs.link.state.BootClock): a backlog in the
    socket buffers or a radio's queue shows here. Kept as a histogram, O(1) per fix."""

    def __init__(self) -> None:
        self.counts = [0] * LAG_BINS
        self.n = 0
        self.max_s = 0.0

    def add(self, lag_s: float) -> None:
        lag_s = max(lag_s, 0.0)
        self.counts[min(int(lag_s / LAG_BIN_S), LAG_BINS - 1)] += 1
        self.n += 1
        if lag_s > self.max_s:
            self.max_s = lag_s

    def merge(self, other: ReceiveLag) -> None:
        self.counts = [a + b for a, b in zip(self.counts, other.counts, strict=True)]
        self.n += other.n
        self.max_s = max(self.max_s, other.max_s)

    def percentile_s(self, q: float) -> float:
        """The q-th percentile (0-100), to the bin's upper edge; 0 with no fix."""
        if self.n == 0:
            return 0.0
        want, seen = q / 100 * self.n, 0
        for k, c in enumerate(self.counts):
            seen += c
            if seen >= want and c:
                return min((k + 1) * LAG_BIN_S, self.max_s)
        return self.max_s

    def summary_ms(self) -> dict[str, float | None]:
        return {"p50": round(1e3 * self.percentile_s(50), 2), "p99": round(1e3 * self.percentile_s(99), 2),
                "max": round(1e3 * self.max_s, 2), "fixes": self.n}
