"""sitl_stub.link: frames byte-identical to pymavlink's, streams on schedule, bad bytes dropped."""

import random

from pymavlink.dialects.v20 import common as mav

from sitl_stub.link import DEFAULT_RATES_HZ, Link


def _msgs():
    return [mav.MAVLink_heartbeat_message(2, 12, 29, 0x03040000, 3, 3),
            mav.MAVLink_attitude_message(123, 0.1, -0.2, 3.0, 0, 0, 0),
            mav.MAVLink_local_position_ned_message(99, 1.5, -2.5, -10.0, 0.0, 0.0, 0.0),
            mav.MAVLink_global_position_int_message(5, 473977420, 85455940, 488000, 10000, 1, -2, 0, 9000),
            mav.MAVLink_gps_raw_int_message(1, 3, 1, 2, 3, 70, 90, 0, 65535, 12),
            mav.MAVLink_sys_status_message(1, 1, 1, 250, 16200, -1, 100, 0, 0, 0, 0, 0, 0),
            mav.MAVLink_extended_sys_state_message(0, 1)]


def test_fast_frames_are_byte_identical_to_pymavlink():
    out = []
    link = Link(7, out.append)
    ref = mav.MAVLink(None, srcSystem=7, srcComponent=1)
    for m in _msgs() * 3:
        link.send(m)
        link.flush()
        assert out[-1] == m.pack(ref)
        ref.seq = (ref.seq + 1) % 256
    parsed = mav.MAVLink(None)
    assert [p.get_type() for p in parsed.parse_buffer(b"".join(out))] == [m.get_type() for m in _msgs() * 3]


def test_a_field_named_id_does_not_confuse_the_fast_path():
    """STATUSTEXT has a field `id` (its text id), which shadows the class's message id."""
    out = []
    link = Link(1, out.append)
    link.send(mav.MAVLink_statustext_message(2, b"Failsafe activated", 0, 0))
    link.flush()
    assert [m.get_type() for m in mav.MAVLink(None).parse_buffer(out[0])] == ["STATUSTEXT"]


def test_frames_share_a_datagram_up_to_the_mtu():
    out = []
    link = Link(1, out.append)
    for _ in range(100):
        link.send(_msgs()[1])
    link.flush()
    assert 1 < len(out) < 100 and all(len(d) <= 1400 for d in out)


def test_schedule_keeps_the_average_rate():
    link = Link(1, lambda b: None)
    counts = {mid: 0 for mid in DEFAULT_RATES_HZ}
    for k in range(2500):                          # 10 s of 250 Hz ticks
        for mid in link.due(k * 0.004):
            counts[mid] += 1
    for mid, hz in DEFAULT_RATES_HZ.items():
        assert abs(counts[mid] - 10 * hz) <= 1, (mid, counts[mid])


def test_garbage_is_counted_and_dropped():
    link = Link(1, lambda b: None)
    rng = random.Random(5)
    for _ in range(500):
        assert all(m.get_type() != "BAD_DATA" for m in link.feed(bytes(rng.randrange(256) for _ in range(40))))
    good = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav.MAVLink(None, 255, 190))
    assert [m.get_type() for m in link.feed(good)] == ["HEARTBEAT"]


def test_a_datagram_ending_in_a_false_header_does_not_swallow_the_next():
    """Garbage whose last bytes look like the start of a long MAVLink 2 frame, then a valid
    datagram: over UDP frames never span datagrams, so the valid one is parsed."""
    link = Link(1, lambda b: None)
    good = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav.MAVLink(None, 255, 190))
    assert link.feed(b"\x00\x11\x22" + bytes([0xFD, 250, 0, 0, 7, 255, 190, 0, 0, 0])) == []
    assert [m.get_type() for m in link.feed(good)] == ["HEARTBEAT"]
