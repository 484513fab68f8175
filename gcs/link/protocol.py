"""What the flight needs of a vehicle's link: the interface gcs.link.vehicle.VehicleLink
implements over MAVLink, and tests' fake links implement without a vehicle (mypy checks
both against it)."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from gcs.link.quality import LinkQuality, ReceiveLag
from gcs.link.state import VehicleState


class Link(Protocol):
    """One vehicle's link, as gcs.flight uses it."""

    name: str                      # the vehicle's id, for messages
    state: VehicleState            # the newest telemetry, updated as it arrives
    notices: list[str]             # what the link has to say in the flight's event log
    quality: LinkQuality           # loss and stream rates, measured
    lag: ReceiveLag                # how long position fixes waited to be read
    time_scale: float              # the vehicle's seconds per station second (a sped-up stub)

    async def wait_heartbeat(self, timeout_s: float) -> None:
        """Until the vehicle's first HEARTBEAT; a GcsError naming it after timeout_s."""
        ...

    async def request_streams(self, rates_hz: dict[int, float], need_hz: dict[int, float] | None = None) -> None:
        """SET_MESSAGE_INTERVAL for each message id; need_hz: the rates the flight cannot do without."""
        ...

    async def command(self, command: int, *params: float, timeout_s: float = 0.5, tries: int | None = None,
                      settle_s: float = 0.25, accept: tuple[int, ...] | None = ...) -> int:
        """COMMAND_LONG, retried; the result (MAV_RESULT)."""
        ...

    async def set_mode(self, custom: int, timeout_s: float) -> None:
        """Switch to a PX4 custom mode and wait until HEARTBEAT shows it."""
        ...

    async def param(self, name: str, timeout_s: float = 0.5, tries: int | None = None) -> float:
        ...

    async def param_set(self, name: str, value: float, timeout_s: float = 0.5, tries: int | None = None) -> float:
        ...

    def velocity(self, vel_ned_m_s: np.ndarray) -> None:
        """One velocity setpoint (NED, m/s; (2,) or (3,))."""
        ...

    def heartbeat(self) -> None:
        ...

    def timesync(self) -> None:
        ...

    def close(self) -> None:
        ...
