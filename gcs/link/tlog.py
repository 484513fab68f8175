"""The .tlog: every MAVLink frame in both directions, each behind a big-endian uint64 of
microseconds since the Unix epoch: the format pymavlink's mavlogdump and QGroundControl
read.

Frames are stamped as they pass and queued; a background thread writes the queue every
FLUSH_S in one write. At 100 vehicles a write per frame was some 25,000 system calls a
second on the control loop's thread (docs/performance.md), and a slow disk delayed ticks.
A crash loses at most the last FLUSH_S; close() writes everything.
"""

from __future__ import annotations

import struct
import threading
import time
from collections import deque
from pathlib import Path

_STAMP = struct.Struct(">Q")
FLUSH_S = 0.05


class TlogWriter:
    def __init__(self, path: str | Path):
        self._f = open(path, "ab", buffering=0)   # noqa: SIM115 - open for the flight, closed in close()
        self.error: str | None = None                # why writing stopped, if it did
        self._queue: deque[bytes] = deque()                 # appended on the loop, popped by the writer thread
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tlog-writer", daemon=True)
        self._thread.start()

    def write(self, frame: bytes, t_s: float | None = None) -> None:
        self._queue.append(_STAMP.pack(int((time.time() if t_s is None else t_s) * 1e6)) + frame)

    def _run(self) -> None:
        while not self._stop.wait(FLUSH_S):
            self._drain()

    def _drain(self) -> None:
        q = self._queue
        chunk = [q.popleft() for _ in range(len(q))]   # deque pops are thread-safe; later appends wait
        if chunk and self.error is None:
            try:
                self._f.write(b"".join(chunk))
            except OSError as e:                       # a full or failed disk: said once, the flight flies on
                self.error = f"flight.tlog: {e}"

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self._drain()
        self._f.close()
