"""gcs.flight.fly.Flight carrying out the supervisor's decisions on links, without a vehicle: a
lost vehicle heard again (landed under policy land, brought back under rejoin, left out
when the switch fails) and the end of a flight under on_finish hold. Fake links record
what they were told; the whole flights through the stub are in tests/test_fly.py."""

import asyncio

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from gcs.errors import CommandRejected, GcsError, LinkTimeout
from gcs.flight import vehicle_actions
from gcs.flight.fly import Flight
from gcs.flight.supervisor import Abort, Phase
from px4wire import px4
from tests.fakes import FakeLink


def _flight(mission, tmp_path, **links_kw) -> Flight:
    f = Flight(mission, tmp_path, speed_factor=100.0, quiet=True)     # 100x: the rejoin's 1.2 s stream is 12 ms
    f.rec.open()
    f.links = [FakeLink(v.id, i + 1, **links_kw.get(v.id, {})) for i, v in enumerate(mission.vehicles)]
    f.sup.phase = Phase.FORMATION
    return f


def _lose(f: Flight, i: int) -> None:
    silent = np.zeros(f.n)
    silent[i] = 5.0
    f.sup.watch_links(silent)
    assert i in f.sup.lost


def _events(f: Flight) -> str:
    return "\n".join(e for _, e in f.record.events)


def test_a_vehicle_heard_again_under_policy_land_is_told_to_land_and_stays_out(paper_mission, tmp_path):
    from dataclasses import replace
    m = replace(paper_mission, flight=replace(paper_mission.flight, vehicle_return="land"))
    f = _flight(m, tmp_path)
    _lose(f, 2)
    asyncio.run(f._vehicle_back(2))
    assert f.links[2].told == [("command", mav.MAV_CMD_NAV_LAND)]
    assert "UAV3 heard again (policy land): landing it, it stays out of the formation" in _events(f)
    assert 2 in f.sup.grounded and not f.sup.commanded(2)


def test_a_vehicle_heard_again_under_rejoin_gets_offboard_and_its_edges_back(paper_mission, tmp_path):
    f = _flight(paper_mission, tmp_path)
    _lose(f, 2)
    f.watch.at_altitude[2] = True
    asyncio.run(f._vehicle_back(2))
    assert f.links[2].told == [("mode", px4.OFFBOARD_MODE)]
    assert "UAV3 back in the formation" in _events(f)
    assert f.sup.live(2) and (f.sup.adjacency == paper_mission.adjacency).all()
    assert not f.watch.at_altitude[2]                     # the floor holds again once it has climbed clear


def test_a_rejoin_whose_mode_switch_fails_leaves_the_vehicle_out(paper_mission, tmp_path):
    f = _flight(paper_mission, tmp_path, UAV3={"refuse_mode": True})
    _lose(f, 2)
    asyncio.run(f._vehicle_back(2))
    assert ("UAV3 could not rejoin (vehicle UAV3: switch to OFFBOARD rejected (Switching to Offboard is currently "
            "not available (TEMPORARILY_REJECTED))); it stays out") in _events(f)
    assert not f.sup.commanded(2) and 2 in f.sup.lost


def test_finishing_under_hold_holds_the_live_ones_and_lands_the_lost_if_they_hear(paper_mission, tmp_path):
    f = _flight(paper_mission, tmp_path)
    _lose(f, 2)
    f.sup.on_finish = "hold"
    asyncio.run(f._finish())
    assert f.links[0].told == f.links[1].told == [("mode", px4.HOLD_MODE)]
    assert f.links[2].told == [("command", mav.MAV_CMD_NAV_LAND)]
    assert "finished: holding" in _events(f) and f.sup.phase == Phase.DONE


class ConfirmingLink(FakeLink):
    """A fake link whose vehicle does what it is told (the mode in its next heartbeat)."""

    async def command(self, command: int, *params, **kw) -> int:
        self.told.append(("command", command))
        if command == mav.MAV_CMD_NAV_LAND:
            self.state.custom_mode = px4.LAND_MODE
        elif command == mav.MAV_CMD_DO_SET_MODE:
            self.state.custom_mode = px4.custom_mode(int(params[1]), int(params[2]))
        elif command == mav.MAV_CMD_COMPONENT_ARM_DISARM and params[0] == 0:
            self.state.armed = False
        return mav.MAV_RESULT_ACCEPTED


def _aborting(mission, tmp_path, policy: str) -> Flight:
    f = _flight(mission, tmp_path)
    f.links = [ConfirmingLink(v.id, i + 1) for i, v in enumerate(mission.vehicles)]
    f.links[2].state.landed_state = mav.MAV_LANDED_STATE_ON_GROUND          # UAV3 armed on the ground
    f.sup.safety_policy = policy
    f._apply([a for a in f.sup.violation((0,), "UAV1 inside O1") if not isinstance(a, Abort)])
    return f


@pytest.mark.parametrize("policy, doing, command", [("land_all", "landing", mav.MAV_CMD_NAV_LAND),
                                                     ("hold_all", "holding", mav.MAV_CMD_DO_SET_MODE)])
def test_an_abort_lands_or_holds_the_airborne_and_disarms_the_grounded(paper_mission, tmp_path, policy, doing,
                                                                        command):
    f = _aborting(paper_mission, tmp_path, policy)
    asyncio.run(f._abort(GcsError("UAV1 inside O1")))
    assert f.links[0].told == f.links[1].told == [("command", command)]
    assert f.links[2].told == [("command", mav.MAV_CMD_COMPONENT_ARM_DISARM)]
    ev = _events(f)
    assert f"abort: UAV1 {doing}" in ev and f"abort: UAV2 {doing}" in ev and "abort: UAV3 disarmed" in ev
    assert "NOT confirmed" not in ev


def test_an_abort_leaves_a_vehicle_someone_else_switched_in_its_mode(paper_mission, tmp_path):
    f = _aborting(paper_mission, tmp_path, "hold_all")
    f.links[1].state.custom_mode = px4.HOLD_MODE
    f._apply([a for a in f.sup.watch_modes([lk.state.custom_mode for lk in f.links], px4.OFFBOARD_MODE,
                                           px4.mode_name) if not isinstance(a, Abort)])
    asyncio.run(f._abort(GcsError("UAV2 left OFFBOARD")))
    assert f.links[1].told == [] and "abort: UAV2 left in" in _events(f)


class ParamLink(FakeLink):
    """Answers parameters from a dict (none at all when params is None), commands with `answer`."""
    def __init__(self, params=None, answer=None):
        super().__init__("UAV1", 1)
        self.params, self.answer = params, answer

    async def param(self, name, **kw):
        if self.params is None:
            raise LinkTimeout(self.name, f"PARAM_REQUEST_READ {name}", 12, 0.5)
        return self.params[name]

    async def param_set(self, name, value, **kw):
        self.told.append(("param_set", name, value))
        self.params[name] = value
        return value

    async def command(self, command, *params, **kw):
        self.told.append(("command", command))
        if self.answer is not None:
            raise self.answer
        return mav.MAV_RESULT_ACCEPTED


def test_offboard_loss_set_when_asked_and_warned_of_when_left_to_the_vehicle():
    said = []
    lk = ParamLink({"COM_OBL_RC_ACT": 0.0, "COM_OF_LOSS_T": 5.0})
    asyncio.run(vehicle_actions.offboard_loss_action(lk, "land", said.append))
    assert ("param_set", "COM_OBL_RC_ACT", px4.OBL_LAND) in lk.told
    assert "UAV1: COM_OBL_RC_ACT set to 4 (land on offboard loss)" in said
    assert any("COM_OF_LOSS_T = 5 s is long" in t for t in said)
    said.clear()
    asyncio.run(vehicle_actions.offboard_loss_action(ParamLink({"COM_OBL_RC_ACT": 0.0, "COM_OF_LOSS_T": 1.0}),
                                                     "vehicle", said.append))
    assert said == ["warning: UAV1 COM_OBL_RC_ACT = 0: on offboard loss it will not hold or land "
                    "(4 land, 5 hold are safe for a formation)"]
    said.clear()
    asyncio.run(vehicle_actions.offboard_loss_action(ParamLink(None), "vehicle", said.append))   # unreadable: left
    assert said == []


@pytest.mark.parametrize("answer, heard", [
    (LinkTimeout("UAV1", "NAV_LAND", 2, 0.5), "UAV1 (lost) does not answer: left to its failsafe"),
    (CommandRejected("UAV1", "NAV_LAND", mav.MAV_RESULT_DENIED, "DENIED"),
     "UAV1 (lost) vehicle UAV1: NAV_LAND rejected (DENIED): left to its failsafe"),
    (None, "UAV1 (lost) told to land")])
def test_a_lost_vehicle_at_the_end_is_told_to_land_or_left_to_its_failsafe_saying_why(answer, heard):
    said = []
    asyncio.run(vehicle_actions.try_land_lost(ParamLink(answer=answer), "hold", said.append))
    assert len(said) == 1 and said[0].startswith(heard), said


def test_the_safety_policys_land_logs_a_refusal_instead_of_raising():
    said = []
    answer = CommandRejected("UAV1", "NAV_LAND", mav.MAV_RESULT_TEMPORARILY_REJECTED, "TEMPORARILY_REJECTED")
    asyncio.run(vehicle_actions.land(ParamLink(answer=answer), said.append))
    assert said == ["UAV1 could not be told to land: vehicle UAV1: NAV_LAND rejected (TEMPORARILY_REJECTED)"]


def test_preflight_names_the_vehicles_still_not_ready_when_it_gives_up(paper_mission, tmp_path):
    """The message is made at the timeout, not at the start (it once named every vehicle)."""
    f = _flight(paper_mission, tmp_path)
    for lk in f.links:
        lk.state.prearm_ok = True
    late = f.links[1]
    late.state.prearm_ok = False
    with pytest.raises(GcsError, match=f"^preflight: {late.name} never reported a valid position$"):
        asyncio.run(f._sequence())
