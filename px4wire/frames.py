"""MAVLink over UDP: a datagram holds whole frames and never the tail of an earlier one,
so the parser starts afresh at each datagram. Otherwise a garbage datagram that ends in
what looks like the header of a long frame swallows the next, valid datagram."""

from __future__ import annotations

from typing import Any

_HEADER_LEN_V1 = 6


def reset_parser(mav: Any) -> None:
    """Drop whatever partial frame a pymavlink MAVLink parser holds."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = _HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


def parse_datagram(mav: Any, data: bytes) -> tuple[list[Any], int]:
    """(valid messages, count of bad frames) of one datagram, parsed on its own."""
    reset_parser(mav)
    try:
        msgs = mav.parse_buffer(data) or []
    except Exception:                               # pymavlink can still raise on pathological input
        reset_parser(mav)
        return [], 1
    good = [m for m in msgs if m.get_type() != "BAD_DATA"]
    return good, len(msgs) - len(good)
