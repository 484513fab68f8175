"""What the flight tells single vehicles outside the formation's tick: leave them safe on an
abort, set what they do when our setpoints stop, land a lost or an offending one, bring a
lost one back. Each takes
the links and the flight's event log (a callable taking one line of text); one vehicle's
refusal or silence goes into that log and never stops the others."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable

from pymavlink.dialects.v20 import common as mav

from gcs.errors import CommandRejected, GcsError, LinkError, LinkTimeout
from gcs.flight.supervisor import Action, Event, Land, Supervisor
from gcs.link.protocol import Link
from gcs.safety.watch import SafetyWatch
from px4wire import px4

Log = Callable[[str], None]


async def arm_and_offboard_all(links: list[Link], mode_timeout_s: float, event: Log) -> None:
    """Every vehicle, all at once: into OFFBOARD while still disarmed (its setpoints already
    streaming: PX4 then takes the switch and the arming), then armed, so that from the
    moment it is armed it climbs (gcs.flight.tick, phase STREAM). Armed first and switched
    after, a vehicle waited on the ground for its switch, and on a lossy link PX4 disarmed
    it after COM_DISARM_PRFLT ("Disarmed by auto preflight disarming": at 60 % loss and 250
    ms the switch took over 10 s). A refusal is a GcsError naming the vehicle and what it said."""
    switched = armed = 0

    async def one(lk: Link) -> None:
        nonlocal switched, armed
        await lk.set_mode(px4.OFFBOARD_MODE, mode_timeout_s)
        switched += 1
        if switched == len(links):
            event("OFFBOARD: all")
        try:
            await lk.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        except CommandRejected as e:
            raise GcsError(f"vehicle {lk.name} refused to arm: {e.reason}") from None
        armed += 1
        if armed == len(links):
            event("armed: all")

    results = await asyncio.gather(*(one(lk) for lk in links), return_exceptions=True)
    for result in results:
        if isinstance(result, BaseException):
            raise result


async def make_safe(links: list[Link], sup: Supervisor, event: Log, confirm_s: float = 3.0) -> None:
    """Every armed vehicle holds or lands (sup.abort_action()), one on the ground disarms,
    all at once (on lossy links each command may take several tries); one the safety policy
    already lands, or a person switched out of OFFBOARD, is left as it is. Then each
    outcome is confirmed from HEARTBEAT within confirm_s, not from the ACK alone."""
    wanted: dict = {}

    async def one(i: int, lk: Link) -> None:
        if not lk.state.armed or (i in sup.grounded and lk.state.custom_mode == px4.LAND_MODE):
            return                                       # disarmed, or already landing by the safety policy
        if i in sup.left_offboard:
            event(f"abort: {lk.name} left in {px4.mode_name(sup.left_offboard[i])}, as it was put")
            return
        try:
            if lk.state.landed_state == mav.MAV_LANDED_STATE_ON_GROUND:
                wanted[lk.name] = (lk, lambda st: not st.armed, "disarmed")
                await lk.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, timeout_s=0.5)
            elif sup.abort_action() == "land":
                wanted[lk.name] = (lk, lambda st: st.custom_mode == px4.LAND_MODE, "landing")
                await lk.command(mav.MAV_CMD_NAV_LAND, timeout_s=0.5)
            else:
                wanted[lk.name] = (lk, lambda st: st.custom_mode == px4.HOLD_MODE, "holding")
                await lk.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4.AUTO,
                                 px4.AUTO_LOITER, timeout_s=0.5, accept=None)    # the HEARTBEAT decides
        except LinkError as e:
            event(f"abort: {lk.name}: {e}")

    await asyncio.gather(*(one(i, lk) for i, lk in enumerate(links)))
    end = time.monotonic() + confirm_s
    while wanted and time.monotonic() < end:
        for name, (lk, ok, what) in list(wanted.items()):
            if ok(lk.state):
                event(f"abort: {name} {what}")
                del wanted[name]
        await asyncio.sleep(0.02)
    for name, (_, _, what) in wanted.items():
        event(f"abort: {name} NOT confirmed {what}")


async def rejoin(i: int, lk: Link, sup: Supervisor, watch: SafetyWatch,
                 sleep: Callable[[float], Awaitable[None]], apply: Callable[[list[Action]], None]) -> None:
    """Vehicle i, lost, is heard again (gcs.flight.supervisor.Supervisor.heard_again decides):
    landed and left out, or streamed setpoints (the flight streams to it again), switched
    to OFFBOARD and given back its edges; apply carries out the supervisor's actions,
    sleep(s) waits mission seconds."""
    error = None
    try:
        st = lk.state
        airborne = st.armed and st.landed_state in (mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_LANDING) \
            and st.pos_ned_m is not None and -st.pos_ned_m[2] > 2.0
        actions = sup.heard_again(i, bool(st.armed), bool(airborne))
        apply([a for a in actions if isinstance(a, Event)])
        if any(isinstance(a, Land) for a in actions):
            await lk.command(mav.MAV_CMD_NAV_LAND)
        if i not in sup.streaming_to:
            return
        await sleep(1.2)                                  # PX4 wants the stream first
        await lk.set_mode(px4.OFFBOARD_MODE, 5.0)
        # it may have come back low (PX4's land failsafe): the floor holds again once it
        # has climbed clear of it, as at the start (UAV3 rejoined at 1.9 m, floor 2 m)
        watch.at_altitude[i] = False
        apply(sup.rejoined(i))
    except GcsError as e:
        error = str(e)
    finally:
        apply(sup.rejoin_over(i, error))


async def offboard_loss_action(lk: Link, policy: str, event: Log) -> None:
    """What the vehicle does when our setpoints stop (this process killed, the link cut):
    COM_OBL_RC_ACT set to `policy` (flight.offboard_loss: hold or land), or, with
    "vehicle", left as it is with a warning unless it already holds or lands. A vehicle
    that will not take the setting stops the flight before anything is armed (it raises)."""
    want = {"hold": px4.OBL_HOLD, "land": px4.OBL_LAND}.get(policy)
    loss_t, act = await _param_or_none(lk, "COM_OF_LOSS_T"), await _param_or_none(lk, "COM_OBL_RC_ACT")
    if want is not None and (act is None or int(act) != want):
        await lk.param_set("COM_OBL_RC_ACT", want)
        event(f"{lk.name}: COM_OBL_RC_ACT set to {want} ({policy} on offboard loss)")
    elif want is None and act is not None and int(act) not in (px4.OBL_LAND, px4.OBL_HOLD):
        event(f"warning: {lk.name} COM_OBL_RC_ACT = {int(act)}: on offboard loss it will not hold "
              f"or land (4 land, 5 hold are safe for a formation)")
    if loss_t is not None and loss_t > 2.0:
        event(f"warning: {lk.name} COM_OF_LOSS_T = {loss_t:g} s is long for a formation")


async def try_land_lost(lk: Link, policy: str, event: Log) -> None:
    """A lost vehicle at the end of the flight: told to land if it still hears us, else
    left to its failsafe (offboard loss `policy`, then PX4's data link loss action)."""
    try:
        await lk.command(mav.MAV_CMD_NAV_LAND, tries=2)
        event(f"{lk.name} (lost) told to land")
    except LinkError as e:
        heard = "does not answer" if isinstance(e, LinkTimeout) else str(e)
        event(f"{lk.name} (lost) {heard}: left to its failsafe "
              f"(COM_OBL_RC_ACT: {policy}, then PX4's data link loss action)")


async def land(lk: Link, event: Log) -> None:
    """The safety policy's land (land_offender), in a side task: a refusal or silence into the log."""
    try:
        await lk.command(mav.MAV_CMD_NAV_LAND)
    except LinkError as e:
        event(f"{lk.name} could not be told to land: {e}")


async def _param_or_none(lk: Link, name: str) -> float | None:
    """A parameter the flight can do without (it warns, or sets it, which raises): None when unanswered."""
    try:
        return await lk.param(name)
    except LinkTimeout:
        return None
