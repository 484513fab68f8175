"""The fast receive path's framing (gcs.link.wire) against pymavlink's parser: on the
frames a vehicle sends, MAVLink 1 and 2, signed and not, and on fuzzed datagrams, it finds
exactly the frames pymavlink finds, and reads GLOBAL_POSITION_INT as pymavlink does."""

from __future__ import annotations

import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mav

from gcs.link import wire
from px4wire.frames import parse_datagram
from tests.stubkit import fuzzed_frames


def _good() -> list[bytes]:
    v2, v1 = mav.MAVLink(None, 1, 1), mav.MAVLink(None, 3, 1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    signed = mav.MAVLink(None, 2, 1)
    from px4wire import signing

    signing.enable(signed, b"k" * 32, 0)
    msgs = [mav.MAVLink_heartbeat_message(2, 12, 157, 393216, 4, 3),
            mav.MAVLink_global_position_int_message(77, 473977420, 85455940, 500000, 10000, -1, 2, -3, 0),
            mav.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0),          # trimmed to one byte
            mav.MAVLink_command_ack_message(400, 0),
            mav.MAVLink_statustext_message(6, b"x" * 50, 7, 0),
            mav.MAVLink_param_value_message(b"COM_OF_LOSS_T", 1.0, 9, 100, 3)]
    out = [m.pack(enc) for enc in (v2, signed) for m in msgs]
    out += [m.pack(v1) for m in msgs[:4]]
    return out


def _pymavlink(data: bytes) -> list[tuple]:
    """(msgid, sysid, compid, seq, frame bytes) of every message pymavlink's parser finds."""
    rx = mav.MAVLink(None)
    rx.robust_parsing = True
    msgs, _ = parse_datagram(rx, data)
    out = []
    for m in msgs:
        buf = bytes(m.get_msgbuf())
        if m.get_msgId() >= 0:
            out.append((m.get_msgId(), m.get_srcSystem(), m.get_srcComponent(), m.get_seq(), buf))
        elif buf[0] == 0xFD:                    # a type the dialect lacks: pymavlink keeps only the bytes
            out.append((buf[7] | buf[8] << 8 | buf[9] << 16, buf[5], buf[6], buf[4], buf))
        else:
            out.append((buf[5], buf[3], buf[4], buf[2], buf))
    return out


def _ours(data: bytes) -> list[tuple]:
    frames, _ = wire.split(data)
    return [(i, s, c, q, data[a:b]) for i, s, c, q, a, b in frames]


def test_every_frame_a_vehicle_sends_is_found_as_pymavlink_finds_it():
    good = _good()
    data = b"".join(good)
    assert _ours(data) == _pymavlink(data) and len(_ours(data)) == len(good)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_on_fuzzed_datagrams_the_frames_found_are_pymavlinks(seed):
    found = 0
    for data in fuzzed_frames(random.Random(seed), _good(), 1500):
        ours = _ours(data)
        assert ours == _pymavlink(data), data.hex()
        found += len(ours)
    assert found > 500


def test_global_position_int_reads_as_pymavlink_decodes_it():
    enc = mav.MAVLink(None, 1, 1)
    for fields in [(77, 473977420, 85455940, 500000, 10000, -1, 2, -3, 0), (0,) * 9,
                   (2**32 - 1, -900000000, 1800000000, -5000, 0, -32768, 32767, 0, 35999)]:
        data = mav.MAVLink_global_position_int_message(*fields).pack(enc)
        ((msgid, *_, a, b),), bad = wire.split(data)
        assert msgid == wire.GPI_ID and bad == 0
        assert wire.global_position_int(data, a, b) == fields


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.binary(max_size=40), st.sampled_from(_good())), max_size=6))
def test_any_mix_of_frames_and_garbage_is_framed_as_pymavlink_frames_it(parts):
    data = b"".join(parts)
    assert _ours(data) == _pymavlink(data)


def test_a_velocity_setpoint_packs_to_the_bytes_pymavlink_packs():
    from px4wire import px4

    for seq, v in [(0, (1.5, -2.25, 0.0)), (255, (0.0, 0.0, 0.0)), (7, (-9.9, 3.3e-8, 1e3))]:
        enc = mav.MAVLink(None, 255, 190)
        enc.seq = seq
        want = mav.MAVLink_set_position_target_local_ned_message(
            123456, 3, 1, mav.MAV_FRAME_LOCAL_NED, px4.TYPE_MASK_VELOCITY, 0, 0, 0, *v, 0, 0, 0, 0, 0).pack(enc)
        payload = wire.velocity_setpoint(123456, 3, 1, mav.MAV_FRAME_LOCAL_NED, px4.TYPE_MASK_VELOCITY, *v)
        assert wire.pack_v2(wire.SPTLN_ID, payload, seq, 255, 190) == want
    # trailing zeros trimmed as pymavlink trims them
    enc = mav.MAVLink(None, 1, 1)
    hb = mav.MAVLink_heartbeat_message(0, 0, 0, 0, 0, 0)
    want = hb.pack(enc)
    assert wire.pack_v2(0, bytes(9), 0, 1, 1) == want
