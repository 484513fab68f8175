"""The .tlog: every MAVLink frame in both directions, each behind a big-endian uint64 of
microseconds since the Unix epoch: the format pymavlink's mavlogdump and QGroundControl
read. Flushed as it goes, so a crash loses nothing already written."""

from __future__ import annotations

import struct
import time
from pathlib import Path

_STAMP = struct.Struct(">Q")


class TlogWriter:
    def __init__(self, path: str | Path):
        self._f = open(path, "ab", buffering=0)

    def write(self, frame: bytes, t_s: float | None = None) -> None:
        self._f.write(_STAMP.pack(int((time.time() if t_s is None else t_s) * 1e6)) + frame)

    def close(self) -> None:
        self._f.close()
