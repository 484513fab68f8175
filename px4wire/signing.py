"""MAVLink 2 message signing, shared by the ground station and the stub.

The key lives in a file, never on a command line (a command line is visible to every user
of the machine in `ps`). The file holds 64 hex digits (the 32-byte key itself) or a
passphrase, hashed with SHA-256 into the key as MAVProxy and QGroundControl do. pymavlink
does the signing and checking: the SHA-256 signature, and the per-stream timestamps
that reject a replayed frame (a frame whose timestamp is not newer than the last one
seen on its (link id, system, component) stream).
"""

from __future__ import annotations

import hashlib
import os
import stat
import time
from pathlib import Path
from typing import Any

from px4wire.errors import WireError

_EPOCH_2015 = 1420070400          # MAVLink signing timestamps count 10 us units from 2015-01-01 UTC


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The 32-byte secret key from a key file; WireError naming the file when it is missing,
    empty, or readable by other users."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        raw = p.read_bytes()
    except OSError as e:
        raise WireError(f"signing key file {p}: cannot read it ({e.strerror or e})") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise WireError(f"signing key file {p}: readable by other users (mode {stat.S_IMODE(mode):o}); "
                       f"chmod 600 it")
    text = raw.strip()
    if not text:
        raise WireError(f"signing key file {p}: empty")
    try:
        if len(text) == 64:
            return bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        pass
    return hashlib.sha256(text).digest()


def timestamp_now() -> int:
    """The signing timestamp for now: 10 us units since 2015-01-01 UTC."""
    return int((max(time.time(), _EPOCH_2015) - _EPOCH_2015) * 100_000)


def enable(mav: Any, key: bytes, link_id: int = 0, accept_unsigned: frozenset[int] = frozenset()) -> None:
    """Sign everything `mav` (a pymavlink MAVLink object) sends, and reject every incoming
    frame that is not correctly signed with `key`, except the message ids in accept_unsigned."""
    s = mav.signing
    s.secret_key, s.sign_outgoing, s.link_id = key, True, link_id & 0xFF
    s.timestamp = timestamp_now()
    s.allow_unsigned_callback = lambda _mav, msg_id: msg_id in accept_unsigned
