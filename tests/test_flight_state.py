"""How gcs fly turns link state into the control step's input (gcs.flight.tick.FlightTick): each position moved on by
its age (arrival time plus the link's latency), and stale followers out of the consensus."""

import time

import numpy as np

from gcs.flight.fly import Flight
from gcs.link.vehicle import VehicleState
from tests.fakes import FakeLink


def _flight(paper_mission, tmp_path, ages_s, latency_s=0.0, k=1.0):
    f = Flight(paper_mission, tmp_path, speed_factor=k, quiet=True)
    f.event = lambda text: f.record.events.append((0.0, text))
    now = time.monotonic()
    f.links = []
    for i, age in enumerate(ages_s):
        st = VehicleState(sysid=i + 1, pos_ned_m=np.array([10.0 * i, 0.0, -10.0]), vel_ned_m_s=np.array([2.0, 1.0,
                                                                                                         0.0]),
                          pos_rx_s=now - age, latency_s=latency_s)
        f.links.append(FakeLink(f"V{i}", i + 1, state=st))
    return f


def test_positions_are_moved_on_by_their_age_and_latency(paper_mission, tmp_path):
    f = _flight(paper_mission, tmp_path, [0.0, 0.2, 5.0], latency_s=0.05, k=2.0)
    pos, vel = f.tick.state()
    # mission-time ages: (age + latency) * k; extrapolation capped at flight.stale_state_s
    age = np.array([0.05, 0.25, 5.05]) * 2.0
    assert np.allclose(f.tick.ages_s, age, atol=0.02)
    moved = np.minimum(age, paper_mission.flight.stale_state_s)
    assert np.allclose(pos[:, :2] - [[0, 0], [10, 0], [20, 0]], moved[:, None] * [2.0, 1.0], atol=0.05)
    assert np.allclose(vel[:, :2], [2.0, 1.0])                     # velocities as last reported


def test_a_stale_follower_leaves_the_consensus_and_comes_back(paper_mission, tmp_path):
    leader = paper_mission.leader_index
    stale = [i for i in range(3) if i != leader][0]
    ages = [0.0, 0.0, 0.0]
    ages[stale] = 2.0
    ages[leader] = 2.0                                    # the leader is never dropped
    f = _flight(paper_mission, tmp_path, ages)
    f.tick.state()
    a = f.tick.adjacency()
    assert (a[stale] == 0).all() and (a[:, stale] == 0).all()
    assert a[leader].sum() > 0 and (f.sup.adjacency == paper_mission.adjacency).all()   # the mission's graph kept
    assert any("out of the consensus" in e for _, e in f.record.events)
    f.links[stale].state.pos_rx_s = time.monotonic()
    f.tick.state()
    assert (f.tick.adjacency() == paper_mission.adjacency).all()
    assert any("back in the consensus" in e for _, e in f.record.events)


def test_the_views_read_one_read_only_snapshot(paper_mission, tmp_path):
    """Flight.snapshot: the terminal view and the live map's frame are made from it alone,
    and its arrays cannot be written (a view cannot change the flight through them)."""
    import io

    import pytest
    from rich.console import Console

    from gcs.ui.report import flight_status
    from gcs.ui.web.live import live_frame

    f = _flight(paper_mission, tmp_path, [0.0, 0.2, 5.0], k=2.0)
    snap = f.snapshot()
    assert snap.ids == ("UAV1", "UAV2", "UAV3") and snap.phase == f.phase.value and snap.error_m is None
    assert snap.links == ("ok", "ok", "stale")                     # 5 s old at 2x: past stale_state_s
    np.testing.assert_allclose(snap.pos_ned_m[:, 0], [0.0, 10.0, 20.0])
    with pytest.raises(ValueError):
        snap.pos_ned_m[0, 0] = 1.0
    console = Console(width=200, file=io.StringIO())
    console.print(flight_status(snap))
    rows = {line.split()[1]: line for line in console.file.getvalue().splitlines() if "UAV" in line}
    cells = [c.strip() for c in rows["UAV3"].split("│") if c.strip()]
    # north; its age, 5 s at 2x in mission s (and the few ms the test takes, on a busy machine)
    assert "20.0" in cells and abs(float(cells[-1]) - 10.0) < 0.1, cells
    frame = live_frame(snap)
    assert [v["link"] for v in frame["vehicles"]] == ["ok", "ok", "stale"]
