"""What the stub vehicle's parts (sitl_stub.commands' Commander, .automodes' AutoModes,
.telemetry's Telemetry) may read and call on the vehicle they serve: one Protocol each,
which sitl_stub.vehicle.Px4Vehicle satisfies (mypy checks it where each part is built).
Nothing else of the vehicle is theirs to touch."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from sitl_stub.link import Link
from sitl_stub.params import ParamTable
from sitl_stub.world import World


class VehicleView(Protocol):
    """What every part reads: which vehicle (its row i of the World, its system id), its
    parameters and links, its mode and landed state, and its status texts out."""
    i: int
    sysid: int
    world: World
    params: ParamTable
    links: list[Link]
    mode: int
    failsafe: bool
    landed_state: int

    @property
    def armed(self) -> bool: ...

    @property
    def pos(self) -> np.ndarray: ...

    @property
    def in_air(self) -> bool: ...

    def ekf_ready(self, now: float) -> bool: ...

    def statustext(self, severity: int, text: str) -> None: ...


class Commandable(VehicleView, Protocol):
    """What the commander may change: arm, disarm, the mode, the take-off altitude, the
    offboard setpoint taken at once; and the ACK it sends on a link."""
    takeoff_alt_m: float
    deny_arm: bool

    def stream_ok(self, now: float) -> bool: ...

    def ack(self, link: Link, command: int, result: int) -> None: ...

    def set_mode(self, mode: int) -> None: ...

    def arm(self, now: float) -> None: ...

    def disarm(self, reason: str | None = None) -> None: ...

    def apply_setpoint_now(self) -> None: ...


class AutoFlown(VehicleView, Protocol):
    """What the auto modes and the land detector may change: the landed state, take-off and
    touchdown times, the brake into a hold, the mode, disarming."""
    takeoff_alt_m: float
    took_off: bool
    touchdown_time: float | None
    arm_time: float
    brake: tuple[float, np.ndarray] | None

    def brake_step(self) -> None: ...

    def set_mode(self, mode: int) -> None: ...

    def disarm(self, reason: str | None = None) -> None: ...


class Streaming(VehicleView, Protocol):
    """What telemetry reads beyond the view: whether the vehicle is muted (a fault)."""
    muted: bool
