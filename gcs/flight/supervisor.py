"""The flight's policies as a pure state machine: which vehicles are flown, lost, grounded
or coming back, which graph the consensus uses, and what a loss, a return, a mode switch by
someone else or a safety violation makes the flight do.

State and times in, actions out: the Supervisor never touches a link, a clock or a file.
gcs.flight.fly.Flight feeds it each tick's link ages, modes and violations and carries out what it
returns (Event: log a line; Land: command NAV_LAND; Rejoin: start bringing a vehicle back;
Abort: end the flight under flight.on_abort or the safety policy's mode).
Policies: the mission's flight.vehicle_loss / vehicle_return and safety.policy (README,
Mission files; docs/safety.md).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gcs.mission import Mission

LOST_AFTER_S = 3.0        # mission seconds without a frame (HEARTBEAT, position, ...) before a vehicle is lost
HEARD_AGAIN_S = 1.0       # mission seconds: a lost vehicle heard within this is back on the link


class Phase(enum.Enum):
    """The flight's phases, in order; the value is what timeseries.csv's phase column says."""
    CONNECT = "connect"       # links opening, waiting for heartbeats and positions
    STREAM = "stream"         # zero setpoints streamed before arming (PX4 wants them first)
    CLIMB = "climb"           # armed, OFFBOARD, climbing to the mission altitudes
    FORMATION = "formation"   # the formation flies its paths
    ARRIVED = "arrived"       # goal reached, time over, or stopped by a policy: ramping to a stop
    LANDING = "landing"       # told to land, waiting for every vehicle to disarm
    DONE = "done"

    @property
    def streaming(self) -> bool:
        """Setpoints go out every control tick in this phase."""
        return self in (Phase.STREAM, Phase.CLIMB, Phase.FORMATION, Phase.ARRIVED)


@dataclass(frozen=True)
class Event:
    text: str


@dataclass(frozen=True)
class Land:
    vehicle: int


@dataclass(frozen=True)
class Rejoin:
    vehicle: int


@dataclass(frozen=True)
class Abort:
    reason: str


Action = Event | Land | Rejoin | Abort


@dataclass(kw_only=True)
class Supervisor:
    """names: the vehicles' ids (n,); leader: its index; adjacency: the mission's graph (n, n),
    kept as `full`, while `adjacency` is the graph of the vehicles still flown."""
    names: list[str]
    leader: int
    full: np.ndarray
    vehicle_loss: str = "continue"        # flight.vehicle_loss: continue | hold
    vehicle_return: str = "rejoin"        # flight.vehicle_return: rejoin | land
    safety_policy: str = "hold_all"       # safety.policy: hold_all | land_all | land_offender
    on_abort: str = "hold"                # flight.on_abort: hold | land
    on_finish: str = "land"               # flight.on_finish (a policy may change it to hold)
    stale_state_s: float = 0.5            # flight.stale_state_s: older follower state leaves the consensus
    phase: Phase = Phase.CONNECT
    abort_mode: str | None = None         # the safety policy's choice over on_abort
    lost: set[int] = field(default_factory=set)
    grounded: set[int] = field(default_factory=set)      # landed by a policy, out for good
    returning: set[int] = field(default_factory=set)     # lost ones heard again, being brought back
    streaming_to: set[int] = field(default_factory=set)  # returning ones that get setpoints again
    left_offboard: dict[int, int] = field(default_factory=dict)   # switched out of OFFBOARD by others: mode
    adjacency: np.ndarray = field(init=False)            # the graph of the vehicles still flown
    stale: np.ndarray = field(init=False)                # (n,) bool: out of the consensus for stale state

    def __post_init__(self) -> None:
        self.full = np.asarray(self.full, float)
        self.adjacency = self.full.copy()
        self.stale = np.zeros(len(self.names), bool)

    @classmethod
    def of(cls, mission: Mission, on_finish: str | None = None) -> Supervisor:
        f = mission.flight
        return cls(names=[v.id for v in mission.vehicles], leader=mission.leader_index, full=mission.adjacency,
                   vehicle_loss=f.vehicle_loss, vehicle_return=f.vehicle_return, safety_policy=mission.safety.policy,
                   on_abort=f.on_abort, on_finish=on_finish or f.on_finish, stale_state_s=f.stale_state_s)

    @property
    def n(self) -> int:
        return len(self.names)

    # ------------------------------------------------------------ who is flown
    def live(self, i: int) -> bool:
        """Vehicle i is still flown by us: neither lost nor grounded."""
        return i not in self.lost and i not in self.grounded

    def commanded(self, i: int) -> bool:
        """Vehicle i gets setpoints this tick: live, or lost and being brought back."""
        return (i not in self.lost or i in self.streaming_to) and i not in self.grounded

    def _drop_edges(self, i: int) -> None:
        """Vehicle i leaves the graph: nobody hears it or is repelled by its position."""
        self.adjacency[i, :] = 0.0
        self.adjacency[:, i] = 0.0

    def ground(self, i: int) -> list[Action]:
        """Land vehicle i and take it out of the formation for good."""
        self.grounded.add(i)
        self._drop_edges(i)
        return [Land(i)]

    # ------------------------------------------------------------ per tick
    def watch_links(self, silent_s: np.ndarray) -> list[Action]:
        """silent_s (n,): mission seconds since each vehicle's last frame. One silent for
        LOST_AFTER_S is lost: out of the graph and no longer commanded; the rest carry on
        or hold by vehicle_loss; without the leader the formation ends. A lost follower
        heard again is brought back (Rejoin; heard_again decides how)."""
        out: list[Action] = []
        for i, silent in enumerate(silent_s):
            name = self.names[i]
            if i in self.lost:
                if silent < HEARD_AGAIN_S and i not in self.returning and i != self.leader:
                    self.returning.add(i)
                    out.append(Rejoin(i))
                continue
            if silent < LOST_AFTER_S:
                continue
            self.lost.add(i)
            self._drop_edges(i)
            if i == self.leader:
                out.append(Event(f"{name} (the leader) lost: nothing heard for {LOST_AFTER_S:g} s; the formation ends"))
                self.phase = Phase.ARRIVED
            elif self.vehicle_loss == "hold":
                out.append(Event(f"{name} lost: nothing heard for {LOST_AFTER_S:g} s; policy hold: all hold"))
                self.on_finish, self.phase = "hold", Phase.ARRIVED
            else:
                rest = ", ".join(n for j, n in enumerate(self.names) if j not in self.lost)
                out.append(Event(f"{name} lost: nothing heard for {LOST_AFTER_S:g} s; policy continue: {rest} fly on"))
        return out

    def watch_modes(self, modes: list[int | None], offboard_mode: int,
                    mode_name: Callable[[int], str]) -> list[Action]:
        """modes (n,): each vehicle's custom_mode (None before its first heartbeat). A live
        vehicle out of OFFBOARD mid-formation (its own failsafe, a pilot, another ground
        station) no longer flies our setpoints and the rest would fly into it: Abort, and
        that vehicle stays in the mode it was put in (left_offboard; not ours to override)."""
        for i, mode in enumerate(modes):
            if self.live(i) and mode is not None and mode != offboard_mode:    # a returning one is still lost
                self.left_offboard[i] = mode
        if not self.left_offboard:
            return []
        who = ", ".join(f"{self.names[i]} (now {mode_name(m)})" for i, m in self.left_offboard.items())
        return [Abort(f"{who} left OFFBOARD mid-formation: its own failsafe, a pilot or another ground "
                      f"station; flight.on_abort ({self.on_abort}) for the rest")]

    def consensus(self, ages_s: np.ndarray) -> tuple[np.ndarray, list[Action]]:
        """The graph for this tick, from each vehicle's state age (n,) in mission s: a follower
        older than stale_state_s leaves the consensus (nobody steers by it) until a fresh
        sample comes; the leader is kept, extrapolated, as every follower's reference."""
        stale = np.asarray(ages_s) > self.stale_state_s
        stale[self.leader] = False
        out: list[Action] = [Event(f"{self.names[i]} state {ages_s[i]:.2f} s old: out of the consensus" if stale[i]
                                   else f"{self.names[i]} state fresh again: back in the consensus")
                             for i in np.flatnonzero(stale != self.stale) if i not in self.lost]
        self.stale = stale
        if not stale.any():
            return self.adjacency, out
        a = self.adjacency.copy()
        a[stale, :] = 0.0
        a[:, stale] = 0.0
        return a, out

    def violation(self, vehicles: tuple[int, ...], text: str) -> list[Action]:
        """An actual (or unavoidable) safety violation by `vehicles`, described by text:
        land_offender lands the offenders and the rest fly on (unless the leader is one);
        hold_all and land_all end the flight in hold or landing."""
        if self.safety_policy == "land_offender" and self.leader not in vehicles:
            fresh = [i for i in vehicles if i not in self.grounded]
            out: list[Action] = [Event(f"{text}; policy land_offender: {', '.join(self.names[i] for i in fresh)} "
                                       f"landing, the rest fly on")]
            for i in fresh:
                out += self.ground(i)
            return out
        self.abort_mode = "hold" if self.safety_policy == "hold_all" else "land"
        why = " (the leader is the offender)" if self.safety_policy == "land_offender" else ""
        return [Abort(f"{text}; policy {self.safety_policy}{why}: all "
                      f"{'holding' if self.abort_mode == 'hold' else 'landing'}")]

    def abort_action(self) -> str:
        """hold or land: what every airborne vehicle does when the flight aborts."""
        return self.abort_mode or self.on_abort

    # ------------------------------------------------------------ a lost vehicle heard again
    def heard_again(self, i: int, armed: bool, airborne: bool) -> list[Action]:
        """Lost vehicle i is heard again. Policy rejoin, in the formation phase, and it is in
        the air: it gets setpoints again (streaming_to) and Flight switches it to OFFBOARD,
        then calls rejoined(i). Otherwise it is landed (if armed) and stays out."""
        name = self.names[i]
        if self.phase != Phase.FORMATION or self.vehicle_return == "land" or not airborne:
            why = (f"policy {self.vehicle_return}" if self.vehicle_return == "land" or self.phase != Phase.FORMATION
                   else "not in the air")
            self.grounded.add(i)
            self.lost.discard(i)
            out: list[Action] = [Event(f"{name} heard again ({why}): landing it, it stays out of the formation")]
            return out + ([Land(i)] if armed else [])
        self.streaming_to.add(i)
        return [Event(f"{name} heard again: policy rejoin: streaming setpoints, then OFFBOARD")]

    def rejoined(self, i: int) -> list[Action]:
        """Vehicle i flies OFFBOARD again: its edges to the vehicles still flown come back."""
        back = [j for j in range(self.n) if j not in self.lost and j not in self.grounded] + [i]
        self.adjacency[i, back] = self.full[i, back]
        self.adjacency[back, i] = self.full[back, i]
        self.lost.discard(i)
        return [Event(f"{self.names[i]} back in the formation")]

    def rejoin_over(self, i: int, error: str | None = None) -> list[Action]:
        """The attempt to bring vehicle i back has ended (error: why it failed)."""
        self.streaming_to.discard(i)
        self.returning.discard(i)
        return [Event(f"{self.names[i]} could not rejoin ({error}); it stays out")] if error else []
