"""gcs.flight.supervisor case by case, as a state machine: loss, return, mode switches by others,
stale state and the safety policy, each from a state and an input to the actions and the
next state. No links, no clock: what once needed a whole subprocess flight."""

import numpy as np
import pytest

from gcs.flight.supervisor import Abort, Event, Land, Phase, Rejoin, Supervisor
from px4wire import px4

NAMES = ["UAV1", "UAV2", "UAV3"]
LEADER = 1
FULL = np.ones((3, 3)) - np.eye(3)


def sup(**kw) -> Supervisor:
    s = Supervisor(names=NAMES, leader=LEADER, full=FULL, **kw)
    s.phase = Phase.FORMATION
    return s


def texts(actions) -> str:
    return " | ".join(a.text for a in actions if isinstance(a, Event))


def silent(**by_name) -> np.ndarray:
    return np.array([by_name.get(n, 0.0) for n in NAMES])


def test_phases_in_which_setpoints_stream():
    assert [p for p in Phase if p.streaming] == [Phase.STREAM, Phase.CLIMB, Phase.FORMATION, Phase.ARRIVED]
    assert Supervisor(names=NAMES, leader=LEADER, full=FULL).phase == Phase.CONNECT


def test_a_follower_silent_for_under_the_limit_is_not_lost():
    s = sup()
    assert s.watch_links(silent(UAV3=2.9)) == [] and s.live(2)


def test_a_lost_follower_under_continue_leaves_the_graph_and_the_rest_fly_on():
    s = sup()
    actions = s.watch_links(silent(UAV3=3.0))
    assert "UAV3 lost" in texts(actions) and "UAV1, UAV2 fly on" in texts(actions)
    assert not s.live(2) and not s.commanded(2) and s.phase == Phase.FORMATION
    assert (s.adjacency[2] == 0).all() and (s.adjacency[:, 2] == 0).all() and s.adjacency[0, 1] == 1
    assert (s.full == FULL).all()                                  # the mission's graph kept
    assert s.watch_links(silent(UAV3=10.0)) == []                  # lost once


def test_a_lost_follower_under_hold_stops_the_formation_and_all_hold():
    s = sup(vehicle_loss="hold")
    assert "policy hold: all hold" in texts(s.watch_links(silent(UAV1=3.5)))
    assert s.phase == Phase.ARRIVED and s.on_finish == "hold"


def test_the_lost_leader_ends_the_formation_and_is_never_brought_back():
    s = sup()
    assert "the leader" in texts(s.watch_links(silent(UAV2=3.0)))
    assert s.phase == Phase.ARRIVED and s.on_finish == "land"
    assert s.watch_links(silent(UAV2=0.0)) == []                   # heard again: no rejoin


def test_a_lost_follower_heard_again_is_brought_back_once():
    s = sup()
    s.watch_links(silent(UAV1=3.0))
    assert s.watch_links(silent(UAV1=1.5)) == []                   # not yet heard again
    assert s.watch_links(silent(UAV1=0.2)) == [Rejoin(0)]
    assert s.watch_links(silent(UAV1=0.2)) == []                   # already being brought back


def test_rejoin_streams_first_then_gives_back_the_edges_to_those_still_flown():
    s = sup()
    s.watch_links(silent(UAV1=3.0, UAV3=3.0))                      # two lost
    s.watch_links(silent(UAV1=0.0, UAV3=3.0))
    actions = s.heard_again(0, armed=True, airborne=True)
    assert "streaming setpoints, then OFFBOARD" in texts(actions) and not any(isinstance(a, Land) for a in actions)
    assert s.commanded(0) and not s.live(0)                        # setpoints, but still out of the formation
    assert "UAV1 back in the formation" in texts(s.rejoined(0))
    assert s.live(0) and s.adjacency[0, 1] == 1 and s.adjacency[1, 0] == 1
    assert s.adjacency[0, 2] == 0 and s.adjacency[2, 0] == 0        # UAV3 is still lost
    assert s.rejoin_over(0) == [] and 0 not in s.returning and 0 not in s.streaming_to


@pytest.mark.parametrize("policy, phase, armed, airborne, why, lands", [
    ("land", Phase.FORMATION, True, True, "policy land", True),
    ("rejoin", Phase.FORMATION, True, False, "not in the air", True),
    ("rejoin", Phase.FORMATION, False, False, "not in the air", False),
    ("rejoin", Phase.ARRIVED, True, True, "policy rejoin", True),
])
def test_a_vehicle_heard_again_that_may_not_rejoin_is_landed_and_stays_out(policy, phase, armed, airborne, why, lands):
    s = sup(vehicle_return=policy)
    s.watch_links(silent(UAV3=3.0))
    s.phase = phase
    actions = s.heard_again(2, armed=armed, airborne=airborne)
    assert f"UAV3 heard again ({why}): landing it" in texts(actions)
    assert (Land(2) in actions) == lands
    assert 2 in s.grounded and 2 not in s.lost and not s.commanded(2) and not s.live(2)


def test_a_failed_rejoin_is_reported_and_the_vehicle_stays_out():
    s = sup()
    s.watch_links(silent(UAV1=3.0))
    s.watch_links(silent(UAV1=0.0))
    s.heard_again(0, armed=True, airborne=True)
    assert "UAV1 could not rejoin (no ACK); it stays out" in texts(s.rejoin_over(0, "no ACK"))
    assert not s.commanded(0) and 0 in s.lost


def test_a_live_vehicle_out_of_offboard_aborts_and_is_left_in_its_mode():
    s = sup()
    off = px4.OFFBOARD_MODE
    assert s.watch_modes([off, off, None], off, px4.mode_name) == []     # no heartbeat yet: not judged
    actions = s.watch_modes([off, off, px4.HOLD_MODE], off, px4.mode_name)
    assert len(actions) == 1 and isinstance(actions[0], Abort)
    assert "UAV3 (now " in actions[0].reason and "flight.on_abort (hold)" in actions[0].reason
    assert s.left_offboard == {2: px4.HOLD_MODE}


def test_a_lost_vehicle_in_another_mode_does_not_abort():
    s = sup()
    s.watch_links(silent(UAV3=3.0))
    assert s.watch_modes([px4.OFFBOARD_MODE, px4.OFFBOARD_MODE, px4.LAND_MODE], px4.OFFBOARD_MODE, px4.mode_name) == []


def test_stale_followers_leave_the_consensus_the_leader_never_does():
    s = sup(stale_state_s=0.5)
    a, actions = s.consensus(np.array([0.8, 0.9, 0.1]))
    assert (a[0] == 0).all() and (a[:, 0] == 0).all() and a[1, 2] == 1   # UAV2 is the leader: kept
    assert texts(actions) == "UAV1 state 0.80 s old: out of the consensus"
    assert (s.adjacency == FULL).all()                                  # a copy: the graph itself kept
    assert s.consensus(np.array([0.8, 0.9, 0.1]))[1] == []              # told once
    a, actions = s.consensus(np.zeros(3))
    assert (a == FULL).all() and texts(actions) == "UAV1 state fresh again: back in the consensus"


def test_a_lost_vehicles_staleness_is_not_reported():
    s = sup()
    s.watch_links(silent(UAV3=3.0))
    assert s.consensus(np.array([0.0, 0.0, 5.0]))[1] == []


def test_land_offender_lands_a_follower_once_and_the_rest_fly_on():
    s = sup(safety_policy="land_offender")
    actions = s.violation((2,), "UAV3 inside O2")
    assert Land(2) in actions and "UAV3 landing, the rest fly on" in texts(actions)
    assert 2 in s.grounded and (s.adjacency[2] == 0).all() and s.phase == Phase.FORMATION
    assert not any(isinstance(a, Land) for a in s.violation((2,), "UAV3 inside O2 again"))


def test_land_offender_with_the_leader_among_the_offenders_lands_all():
    s = sup(safety_policy="land_offender")
    (a,) = s.violation((0, 1), "UAV1 and UAV2 too close")
    assert isinstance(a, Abort) and "(the leader is the offender): all landing" in a.reason
    assert s.abort_action() == "land"


@pytest.mark.parametrize("policy, mode", [("hold_all", "hold"), ("land_all", "land")])
def test_hold_all_and_land_all_end_the_flight_whatever_the_on_abort(policy, mode):
    s = sup(safety_policy=policy, on_abort="land" if mode == "hold" else "hold")
    (a,) = s.violation((0,), "UAV1 inside O1")
    assert isinstance(a, Abort) and a.reason.startswith(f"UAV1 inside O1; policy {policy}")
    assert s.abort_action() == mode


def test_without_a_violation_the_abort_follows_flight_on_abort():
    assert sup(on_abort="land").abort_action() == "land"


def test_of_reads_the_missions_policies(paper_mission):
    s = Supervisor.of(paper_mission, on_finish="hold")
    f = paper_mission.flight
    assert s.names == [v.id for v in paper_mission.vehicles] and s.leader == paper_mission.leader_index
    assert (s.vehicle_loss, s.vehicle_return, s.on_abort, s.on_finish) == (f.vehicle_loss, f.vehicle_return,
                                                                           f.on_abort, "hold")
    assert s.safety_policy == paper_mission.safety.policy and (s.adjacency == paper_mission.adjacency).all()
