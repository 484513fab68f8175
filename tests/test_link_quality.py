"""The link measured from what arrives (gcs.link.quality), and the preflight's stream
requests on a link that does not answer them."""

import asyncio
import time

import pytest
from pymavlink.dialects.v20 import common as mav

from gcs.errors import LinkTimeout
from gcs.link.quality import FAIL_P, MAX_TRIES, LinkQuality, tries_for
from gcs.link.requests import Requests
from gcs.link.state import VehicleState

POS, SYS = mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_SYS_STATUS


def test_the_loss_is_counted_from_sequence_gaps_across_the_wrap_per_component():
    q = LinkQuality()
    for seq in range(500):                   # of every 5 frames the vehicle sends, 2 are lost
        if seq % 5 < 3:
            q.seen(1, seq % 256, "HEARTBEAT", 0.0)
    assert q.loss_fraction() == pytest.approx(0.4, abs=0.01)
    # another component's numbering is its own; a step back (reordered) loses nothing
    q2 = LinkQuality()
    for s in (250, 251, 252, 253, 254, 255, 0, 1, 2):
        q2.seen(1, s, "HEARTBEAT", 0.0)
        q2.seen(191, (s + 100) % 256, "HEARTBEAT", 0.0)
    q2.seen(1, 1, "HEARTBEAT", 0.0)
    assert q2.loss_fraction() == 0.0


def test_the_rate_is_what_arrived_over_the_horizon():
    q = LinkQuality()
    for k in range(60):
        q.seen(1, k, "GLOBAL_POSITION_INT", 100.0 + k / 30.0)
    assert q.rate_hz("GLOBAL_POSITION_INT", 102.0, 1.0) == pytest.approx(30.0, rel=0.05)
    assert q.rate_hz("GLOBAL_POSITION_INT", 110.0, 1.0) == 0.0            # nothing for 8 s
    assert q.rate_hz("SYS_STATUS", 102.0) == 0.0


@pytest.mark.parametrize("loss", [0.0, 0.2, 0.4, 0.6])
def test_the_tries_make_a_command_fail_at_most_fail_p_of_the_time(loss):
    n = tries_for(loss, 12)
    fail_one = 1.0 - (1.0 - loss) ** 2
    assert n >= 12 and (fail_one ** n <= FAIL_P or n == MAX_TRIES)
    if loss > 0.3:                            # 12 were too few: more than FAIL_P
        assert fail_one ** 12 > FAIL_P and n > 12
    assert n == 12 or fail_one ** (n - 1) > FAIL_P                  # and no more than needed
    assert tries_for(0.99, 12) == MAX_TRIES and tries_for(0.0, 3) == 3


class _Silent(Requests):
    """A link whose vehicle streams (what the test feeds its quality) but answers no command."""

    def __init__(self):
        self.name, self.time_scale, self.tries, self.notices = "UAV7", 20.0, 2, []
        self.state, self.quality, self.sent = VehicleState(sysid=1), LinkQuality(), []
        self._init_requests()

    def send(self, m):
        self.sent.append(m)

    async def stream(self, msg: str, vehicle_hz: float, seconds: float):
        """Feed msg's arrivals at vehicle_hz (vehicle time) for `seconds` vehicle seconds."""
        end = time.monotonic() + seconds / self.time_scale
        seq = 0
        while time.monotonic() < end:
            self.quality.seen(1, seq % 256, msg, time.monotonic())
            seq += 1
            await asyncio.sleep(1.0 / vehicle_hz / self.time_scale)


def test_an_unanswered_rate_request_warns_when_the_stream_already_arrives_fast_enough():
    async def go():
        lk = _Silent()
        feed = asyncio.create_task(lk.stream("GLOBAL_POSITION_INT", 30.0, 60.0))
        await asyncio.sleep(0.1)
        await lk.request_streams({POS: 50.0}, {POS: 10.0})
        feed.cancel()
        return lk
    lk = asyncio.run(go())
    assert len(lk.sent) == 2                                      # both tries were sent
    (note,) = lk.notices
    assert note.startswith("UAV7: warning: no answer to the 50 Hz rate request for GLOBAL_POSITION_INT")
    got = float(note.split("arrives at ")[1].split(" Hz")[0])
    assert 20.0 < got < 35.0


def test_an_unanswered_rate_request_for_a_needed_stream_that_is_missing_refuses_naming_it():
    async def go():
        lk = _Silent()
        feed = asyncio.create_task(lk.stream("GLOBAL_POSITION_INT", 30.0, 60.0))
        try:
            await lk.request_streams({POS: 50.0, SYS: 2.0, mav.MAVLINK_MSG_ID_ATTITUDE: 5.0}, {POS: 10.0, SYS: 0.5})
        finally:
            feed.cancel()
    with pytest.raises(LinkTimeout, match=r"SYS_STATUS after 2 tries, and it arrives at 0\.0 Hz, "
                                          r"under the 0\.5 Hz the flight needs") as e:
        asyncio.run(go())
    assert str(e.value).startswith("vehicle UAV7: ")


@pytest.mark.parametrize("loss", [0.0, 0.4, 0.6])
def test_a_one_way_stream_is_waited_for_long_enough_that_one_frame_gets_through(loss):
    from gcs.link.quality import heartbeats_for

    n = heartbeats_for(loss)
    assert n == 0 if loss == 0 else (loss ** n <= FAIL_P < loss ** (n - 1))


def test_a_mode_accepted_but_never_confirmed_says_so_after_waiting_for_the_measured_loss():
    """PX4's ACK arrives, no HEARTBEAT shows the mode (all lost): the error says the command
    was accepted (it said "rejected (ACCEPTED)"), and the wait grew with the measured loss."""
    from types import SimpleNamespace

    from gcs.link.quality import HEARTBEAT_PERIOD_S, heartbeats_for
    from px4wire import px4

    class Acks(_Silent):
        def send(self, m):
            super().send(m)
            ack = SimpleNamespace(command=m.command, result=mav.MAV_RESULT_ACCEPTED)
            asyncio.get_running_loop().call_soon(self._deliver, "COMMAND_ACK", ack)

    lk = Acks()
    for k in range(300):                                         # 40 % of the vehicle's frames lost
        if k % 5 < 3:
            lk.quality.seen(1, k % 256, "GLOBAL_POSITION_INT", 0.0)
    wait = heartbeats_for(lk.quality.loss_fraction()) * HEARTBEAT_PERIOD_S
    t0 = time.monotonic()
    with pytest.raises(LinkTimeout, match=rf"^vehicle UAV7: switch to OFFBOARD accepted, but no HEARTBEAT "
                                          rf"showed OFFBOARD within {wait:g} s"):
        asyncio.run(lk.set_mode(px4.OFFBOARD_MODE, 5.0))
    assert wait > 5.0 and time.monotonic() - t0 >= wait / lk.time_scale * 0.9


def test_the_receive_lag_histogram_gives_the_percentiles_of_what_it_was_given():
    import numpy as np

    from gcs.link.quality import LAG_BIN_S, ReceiveLag

    rng = np.random.default_rng(1)
    lags = rng.exponential(0.004, 20000)
    a, b = ReceiveLag(), ReceiveLag()
    for k, x in enumerate(lags):
        (a if k % 2 else b).add(float(x))
    a.merge(b)
    assert a.n == len(lags) and a.max_s == lags.max()
    for q in (50, 99):
        assert abs(a.percentile_s(q) - np.percentile(lags, q)) <= LAG_BIN_S
    assert ReceiveLag().summary_ms() == {"p50": 0.0, "p99": 0.0, "max": 0.0, "fixes": 0}
