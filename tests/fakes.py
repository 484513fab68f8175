"""Links without a vehicle, for flights driven by hand in tests: each implements
gcs.link.protocol.Link, which mypy checks (this file is in pyproject's mypy files), and
records what it was told."""

from __future__ import annotations

import numpy as np
from pymavlink.dialects.v20 import common as mav

from gcs.errors import CommandRejected
from gcs.link.protocol import Link
from gcs.link.quality import LinkQuality, ReceiveLag
from gcs.link.state import VehicleState
from px4wire import px4


class FakeLink:
    """A vehicle in the air in OFFBOARD (or as given) that accepts every command; with
    refuse_mode, every mode switch is refused as PX4 refuses one."""

    def __init__(self, name: str, sysid: int, armed: bool = True, alt_m: float = 10.0, refuse_mode: bool = False,
                 state: VehicleState | None = None):
        self.name, self.refuse_mode = name, refuse_mode
        self.state = state or VehicleState(sysid=sysid, armed=armed, landed_state=mav.MAV_LANDED_STATE_IN_AIR,
                                           pos_ned_m=np.array([0.0, 0.0, -alt_m]), vel_ned_m_s=np.zeros(3),
                                           custom_mode=px4.OFFBOARD_MODE)
        self.notices: list[str] = []
        self.quality = LinkQuality()
        self.lag = ReceiveLag()
        self.time_scale = 1.0
        self.told: list[tuple[str, object]] = []
        self.params: dict[str, float] = {}

    async def wait_heartbeat(self, timeout_s: float) -> None:
        self.told.append(("wait_heartbeat", timeout_s))

    async def request_streams(self, rates_hz: dict[int, float], need_hz: dict[int, float] | None = None) -> None:
        self.told.append(("streams", dict(rates_hz)))

    async def command(self, command: int, *params: float, timeout_s: float = 0.5, tries: int | None = None,
                      settle_s: float = 0.25, accept: tuple[int, ...] | None = None) -> int:
        self.told.append(("command", command))
        return mav.MAV_RESULT_ACCEPTED

    async def set_mode(self, custom: int, timeout_s: float) -> None:
        self.told.append(("mode", custom))
        if self.refuse_mode:
            raise CommandRejected(self.name, "switch to OFFBOARD", mav.MAV_RESULT_TEMPORARILY_REJECTED,
                                  "Switching to Offboard is currently not available (TEMPORARILY_REJECTED)")
        self.state.custom_mode = custom

    async def param(self, name: str, timeout_s: float = 0.5, tries: int | None = None) -> float:
        self.told.append(("param", name))
        return self.params.get(name, 0.0)

    async def param_set(self, name: str, value: float, timeout_s: float = 0.5, tries: int | None = None) -> float:
        self.told.append(("param_set", (name, value)))
        self.params[name] = value
        return value

    def velocity(self, vel_ned_m_s: np.ndarray) -> None:
        self.told.append(("velocity", tuple(np.asarray(vel_ned_m_s, float))))

    def heartbeat(self) -> None:
        self.told.append(("heartbeat", None))

    def timesync(self) -> None:
        self.told.append(("timesync", None))

    def close(self) -> None:
        self.told.append(("close", None))


def as_link(link: FakeLink) -> Link:
    """The fake as the flight sees it: mypy fails here if FakeLink stops being a Link."""
    return link
