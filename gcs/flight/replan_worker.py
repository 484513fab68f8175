"""Re-planning in flight (docs/paper-reading.md §4): when a pop-up obstacle becomes known,
the formation avoids it at once and the leader's route is planned again in a worker
thread (the setpoint stream must never wait on planning); the new paths are flown from
the tick the plan is done."""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import numpy as np

from gcs.errors import GcsError
from gcs.flight.formation_control import FormationControl
from gcs.mission import Mission
from gcs.planning.formation import PathTables, replan_tables


class ReplanWorker:
    """One re-plan at a time, for the pop-up obstacles in order of known_at_s."""

    def __init__(self, mission: Mission, offsets_sf_m: np.ndarray):
        self.m, self.offsets = mission, offsets_sf_m
        self.pending = sorted(mission.popup_obstacles, key=lambda o: o.known_at_s)
        self._job: tuple | None = None          # (the pop-up, the worker's future, whether it carries a sidestep)

    def step(self, control: FormationControl, pos_ned_m: np.ndarray, tm_s: float, event: Callable[[str], None],
             planned: Callable[[float, PathTables], None]) -> None:
        """Called every formation tick at tm_s (s since the formation began) with the
        vehicles' positions (n, >= 2): starts a re-plan when the next pop-up is known,
        swaps the paths in (planned(tm_s, tables)) when it is done; a failed plan keeps the
        old paths and says so."""
        job = self._job
        if job is None and self.pending and self.pending[0].known_at_s <= tm_s:
            pop = self.pending.pop(0)
            known = self.m.obstacles_known_at(tm_s)
            control.known(known)                                             # avoid it at once
            leader_pos = pos_ned_m[self.m.leader_index, :2].copy()
            held = control.tables
            sidestep = control.level.held_shift(float(held.s_m[control.cst.idx[self.m.leader_index]]))   # under way
            fut = asyncio.get_running_loop().run_in_executor(None, replan_tables, self.m, held.leader,
                                                             leader_pos, known, self.offsets, held, sidestep)
            self._job = (pop, fut, sidestep is not None)
        elif job is not None and job[1].done():
            pop, fut, carried = job
            self._job = None
            try:
                tables = fut.result()
            except GcsError as e:
                event(f"re-plan for {pop.id} failed, keeping the old path: {e}")
                return
            control.swap(tables, pos_ned_m[:, :2], carried=carried)
            planned(tm_s, tables)
            event(f"{pop.id} known: re-planned, {tables.leader.length_m:.0f} m to go")
