"""The request side of a vehicle link: commands, mode switches, parameters and a generic
waiter, each awaited through a future with timeout and retries (never a polling loop).

The contract: each request returns its result or raises one of gcs.errors' LinkTimeout
(nothing answered), CommandRejected (answered no, with the code and what the vehicle
said) or LinkLost (the transport failed, with its cause), each naming the vehicle.
Mixed into gcs.link.vehicle.VehicleLink, whose reader calls `_deliver` with every
message of its vehicle and `failed` when its transport fails.
"""

from __future__ import annotations

import asyncio
import struct
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from pymavlink.dialects.v20 import common as mav

from gcs.errors import CommandRejected, LinkLost, LinkTimeout
from gcs.link.quality import HEARTBEAT_PERIOD_S, LinkQuality, heartbeats_for, tries_for
from px4wire import px4

Callback = Callable[[Any], None]          # a listener on one message type (pymavlink's messages are untyped)

ACCEPTED = (mav.MAV_RESULT_ACCEPTED, mav.MAV_RESULT_IN_PROGRESS)   # what command() returns; else it raises


def _msg_name(msg_id: int) -> str:
    """A message id's name (GLOBAL_POSITION_INT), or the number if the dialect has none."""
    cls = mav.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else f"message {msg_id}"


def enum_name(enum: str, value: int, prefix: str) -> str:
    """A MAVLink enum value's name without its prefix (the number if unknown)."""
    entry = mav.enums[enum].get(value)
    return entry.name.removeprefix(prefix) if entry is not None else str(value)


def _param_value(m: Any) -> float:
    """A PARAM_VALUE's value; an int32 parameter's float carries its bytes (docs/px4-behaviour.md)."""
    if m.param_type == mav.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
    return float(m.param_value)


class Requests:
    """Needs from the link: name, state (gcs.link.state.VehicleState), send(msg),
    time_scale (vehicle seconds per real second), tries (the default), notices."""
    name: str
    state: Any
    time_scale: float
    tries: int
    notices: list[str]
    quality: LinkQuality
    send: Callable[[Any], None]

    def _init_requests(self) -> None:
        self._listeners: dict[str, list[Callback]] = {}     # message type -> callbacks of requests awaiting it
        self._pending: set[asyncio.Future[Any]] = set()     # replies awaited: failed with LinkLost if the link is
        self._param_types: dict[str, int] = {}
        self.failure: str | None = None                     # why the transport failed, once it has

    def _deliver(self, msg_type: str, m: Any) -> None:
        """Every message of the vehicle, after the link's own handler."""
        for fn in self._listeners.get(msg_type, ()):
            fn(m)

    def failed(self, cause: str) -> None:
        """The transport failed (gcs.link.transport): say why, and fail every awaited reply."""
        if self.failure is None:
            self.failure = cause
            self.notices.append(f"{self.name}: link lost: {cause}")
        for fut in list(self._pending):
            if not fut.done():
                fut.set_exception(LinkLost(self.name, cause))

    # ----------------------------------------------------------------- requests
    @contextmanager
    def _listening(self, msg_type: str, fn: Callback) -> Iterator[None]:
        """fn(m) on every msg_type message while the block runs."""
        listeners = self._listeners.setdefault(msg_type, [])
        listeners.append(fn)
        try:
            yield
        finally:
            listeners.remove(fn)

    def _tries(self, tries: int | None) -> int:
        """The tries asked for, or by default self.tries, more on a link measured lossy
        (gcs.link.quality.tries_for): at 40 % each way 12 tries of a command fail one time
        in 200, and a preflight sends some thirty."""
        if tries is None:
            return tries_for(self.quality.loss_fraction(), self.tries)
        if tries < 1:
            raise ValueError(f"tries must be at least 1, got {tries}")
        return tries

    async def _wait(self, fut: asyncio.Future[Any], timeout_s: float, what: str, tries: int) -> Any:
        """fut's result within timeout_s vehicle seconds; LinkTimeout, or LinkLost if the transport fails."""
        if self.failure is not None:
            raise LinkLost(self.name, self.failure)
        self._pending.add(fut)
        try:
            return await asyncio.wait_for(fut, timeout_s / self.time_scale)
        except TimeoutError:
            raise LinkTimeout(self.name, what, tries, timeout_s) from None
        finally:
            self._pending.discard(fut)

    async def expect(self, msg_type: str, match: Callable[[Any], bool] | None = None, timeout_s: float = 1.0) -> Any:
        """The next msg_type message from the vehicle for which match(m) is true (any
        without match), within timeout_s vehicle seconds; LinkTimeout or LinkLost else."""
        fut: asyncio.Future[Any] = asyncio.get_running_loop().create_future()

        def on(m: Any) -> None:
            if not fut.done() and (match is None or match(m)):
                fut.set_result(m)
        with self._listening(msg_type, on):
            return await self._wait(fut, timeout_s, msg_type, 1)

    async def _request(self, make: Callable[[int], Any], reply: str, match: Callable[[Any], bool], what: str,
                       timeout_s: float, tries: int | None) -> Any:
        """Send make(attempt) until a `reply` message matching arrives, each try waiting
        timeout_s; the reply, or LinkTimeout naming `what` after the last try."""
        n = self._tries(tries)
        for attempt in range(n):
            try:
                fut: asyncio.Future[Any] = asyncio.get_running_loop().create_future()

                def on(m: Any, fut: asyncio.Future[Any] = fut) -> None:
                    if not fut.done() and match(m):
                        fut.set_result(m)
                with self._listening(reply, on):
                    self.send(make(attempt))
                    return await self._wait(fut, timeout_s, what, n)
            except LinkTimeout:
                continue
        raise LinkTimeout(self.name, what, n, timeout_s)

    def _reason(self, result: int | None, since: int) -> str:
        """A rejection in words: the MAV_RESULT's name and the newest warning the vehicle
        sent since text number `since` (PX4 says why there: "Arming denied: ...")."""
        said = self.last_text(since)
        name = None if result is None else enum_name("MAV_RESULT", result, "MAV_RESULT_")
        if said and name:
            return f"{said} ({name})"
        return said or name or "no reason given"

    async def command(self, command: int, *params: float, timeout_s: float = 0.5, tries: int | None = None,
                      settle_s: float = 0.25, accept: tuple[int, ...] | None = ACCEPTED) -> int:
        """COMMAND_LONG until acknowledged; the result is the last ACK within settle_s of
        the first (PX4 may answer twice: accepted, then temporarily rejected). Returns it
        when in `accept` (None: any), else raises CommandRejected; LinkTimeout when nothing answers."""
        p = list(params) + [0.0] * (7 - len(params))
        name = enum_name("MAV_CMD", command, "MAV_CMD_")
        since, acks = len(self.state.texts), []

        def on(m: Any) -> None:
            if m.command == command:
                acks.append(m.result)
        with self._listening("COMMAND_ACK", on):
            await self._request(lambda attempt: mav.MAVLink_command_long_message(self.state.sysid or 1, 1, command,
                                                                                 attempt, *p),
                                "COMMAND_ACK", lambda m: m.command == command, name, timeout_s, tries)
            await asyncio.sleep(settle_s / self.time_scale)
        result: int = acks[-1]
        if accept is not None and result not in accept:
            raise CommandRejected(self.name, name, result, self._reason(result, since))
        return result

    async def set_mode(self, custom: int, timeout_s: float) -> None:
        """DO_SET_MODE, then trust the HEARTBEAT (docs/px4-behaviour.md), not the ACK alone:
        CommandRejected when refused, LinkTimeout when accepted but no HEARTBEAT shows the
        mode within timeout_s, or longer on a link measured lossy (enough heartbeat periods
        that one gets through at the loss measured, gcs.link.quality.heartbeats_for: at 60 %
        each way a 5 s wait missed every heartbeat 8 % of the time)."""
        main, sub = px4.decode_mode(custom)
        since = len(self.state.texts)
        result = await self.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub,
                                    accept=None)
        if self.state.custom_mode == custom:
            return
        wait_s = max(timeout_s, heartbeats_for(self.quality.loss_fraction()) * HEARTBEAT_PERIOD_S)
        try:
            await self.expect("HEARTBEAT", lambda m: m.custom_mode == custom, wait_s)
        except LinkTimeout:
            what = f"switch to {px4.mode_name(custom)}"
            if result in ACCEPTED:
                raise LinkTimeout(self.name, "HEARTBEAT", 1, wait_s, f"{what} accepted, but no HEARTBEAT "
                                  f"showed {px4.mode_name(custom)} within {wait_s:g} s") from None
            raise CommandRejected(self.name, what, result, self._reason(result, since)) from None

    async def param(self, name: str, timeout_s: float = 0.5, tries: int | None = None) -> float:
        """A parameter's value (int32 ones reinterpreted bytewise); LinkTimeout when it never answers."""
        m = await self._request(lambda attempt: mav.MAVLink_param_request_read_message(self.state.sysid or 1, 1,
                                                                                       name.encode(), -1),
                                "PARAM_VALUE", lambda m: m.param_id == name, f"PARAM_REQUEST_READ {name}",
                                timeout_s, tries)
        self._param_types[name] = m.param_type
        return _param_value(m)

    async def param_set(self, name: str, value: float, timeout_s: float = 0.5, tries: int | None = None) -> float:
        """Set a parameter and return the value the vehicle confirms in its PARAM_VALUE
        answer; int32 parameters are carried bytewise (docs/px4-behaviour.md). LinkTimeout
        when it does not answer, CommandRejected (result None) when it keeps another value."""
        got = await self.param(name, timeout_s, tries)
        ptype = self._param_types[name]
        carried = (struct.unpack("<f", struct.pack("<i", int(value)))[0] if ptype == mav.MAV_PARAM_TYPE_INT32
                   else float(value))
        for _ in range(self._tries(tries)):
            try:
                m = await self._request(lambda attempt: mav.MAVLink_param_set_message(self.state.sysid or 1, 1,
                                                                                      name.encode(), carried, ptype),
                                        "PARAM_VALUE", lambda m: m.param_id == name, f"PARAM_SET {name}", timeout_s, 1)
            except LinkTimeout:
                continue
            got = _param_value(m)
            if abs(got - float(value)) < 1e-6 * max(1.0, abs(value)):
                return got
        raise CommandRejected(self.name, f"PARAM_SET {name} = {value:g}", None, f"it keeps {got:g}")

    async def request_streams(self, rates_hz: dict[int, float], need_hz: dict[int, float] | None = None) -> None:
        """SET_MESSAGE_INTERVAL for each message id (rate <= 0 stops it): the ground station
        asks for what it uses, so a hundred vehicles do not flood it. A rate the vehicle
        refuses goes into the event log; the flight goes on with its default rate. A request
        never answered (a lossy radio) is measured, not assumed: a warning when the message
        arrives at need_hz (vehicle Hz, per message id) or more, or was not needed; else
        LinkTimeout naming the message and the rate it arrives at."""
        need_hz = need_hz or {}
        for msg_id, hz in rates_hz.items():
            msg = _msg_name(msg_id)
            try:
                await self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz if hz > 0 else -1, settle_s=0.0)
            except CommandRejected as e:
                self.notices.append(f"{self.name}: rate for {msg} refused ({e.reason})")
            except LinkTimeout as e:
                need = need_hz.get(msg_id, 0.0)
                got = await self._measured_rate_hz(msg, need)
                if got < need:
                    why = (f"no answer to the {hz:g} Hz rate request for {msg} after {e.tries} tries, "
                           f"and it arrives at {got:.1f} Hz, under the {need:g} Hz the flight needs")
                    raise LinkTimeout(self.name, e.what, e.tries, e.timeout_s, why) from None
                self.notices.append(f"{self.name}: warning: no answer to the {hz:g} Hz rate request for {msg} "
                                    f"after {e.tries} tries; it arrives at {got:.1f} Hz, flying on that")

    async def _measured_rate_hz(self, msg: str, need_hz: float, window_s: float = 2.0) -> float:
        """msg's arrival rate, vehicle Hz, over the last window_s vehicle seconds, waiting
        that long first when it is under need_hz now (it may have only just started)."""
        def rate() -> float:
            real = self.quality.rate_hz(msg, time.monotonic(), window_s / self.time_scale)
            return real / self.time_scale
        got = rate()
        if got < need_hz:
            await asyncio.sleep(window_s / self.time_scale)
            got = rate()
        return got

    def last_text(self, since: int = 0) -> str | None:
        """The newest warning or worse from the vehicle (why a command failed), of the texts
        from number `since` on: PX4 also sends info texts such as "Armed by external
        command", which explain nothing."""
        bad = [text for _, severity, text in self.state.texts[since:] if severity <= mav.MAV_SEVERITY_WARNING]
        return bad[-1] if bad else None
