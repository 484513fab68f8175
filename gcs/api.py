"""The Python API, for notebooks and scripts: load a mission, plan it, simulate it, sweep
it, and get numpy arrays and metrics back (docs/api.md).

    from gcs import api
    m = api.load_mission("paper")                 # a file, a bundled name, or a document dict
    p = api.plan(m)                               # Plan: the leader's route and every path
    s = api.simulate(m, "improved", seed=1)       # Simulation: (T, n, 2) arrays and metrics
    fig = api.figure(s)                           # a matplotlib Figure (the backend untouched)

Every function is pure (no files written unless asked, no global state changed). Units
and frames are the project's: NED metres in the mission frame, seconds of mission time.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.errors import MissionError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from gcs.mission import Mission
    from gcs.planning.formation import PathTables
    from gcs.planning.leader import LeaderPlan
    from gcs.sim.result import SimResult

__all__ = ["Plan", "Simulation", "SweepResult", "figure", "load_mission", "plan", "simulate", "sweep"]


@dataclass(frozen=True, kw_only=True)
class Plan:
    """The leader's plan (A* with the threat term, eq. 5-6; Hermite fit and Fig. 5 repair)
    and every vehicle's path offset in the leader's SF frame (eq. 13)."""
    mission: Mission
    mode: str                       # plain | paper | cost
    route_m: np.ndarray             # (k, 2) the grid route: start, cell centres, goal
    path_m: np.ndarray              # (N, 2) the Hermite curve the leader flies, every 0.5 m
    knots_m: np.ndarray             # (m, 2) the points the curve passes through
    vehicle_paths_m: np.ndarray     # (n, S, 2) every vehicle's path, sample k at the leader's s_m[k]
    s_m: np.ndarray                 # (S,) the leader's arc length of each sample
    length_m: float                 # the grid route's length (Table 1)
    threat_cost: float              # the grid route's summed threat (eq. 6, Table 1)
    collision_free: bool
    leader: LeaderPlan = field(repr=False)     # the planner's own objects, for the curious
    tables: PathTables = field(repr=False)


@dataclass(frozen=True, kw_only=True)
class Simulation:
    """One simulated flight (gcs.sim), formation phase only: the arrays shaped (T, n, ...)
    by time and vehicle, the mission's vehicle order."""
    mission: Mission
    method: str                     # improved | traditional
    seed: int | None
    t_s: np.ndarray                 # (T,) seconds since the formation started
    pos_m: np.ndarray               # (T, n, 2) NED north, east
    vel_m_s: np.ndarray             # (T, n, 2)
    cmd_m_s: np.ndarray             # (T, n, 2) V_out, the velocity command
    zeta_m: np.ndarray              # (T, n, 2) formation error in the leader's SF frame (eq. 15)
    error_m: np.ndarray             # (T, n) |zeta|
    moving_m: np.ndarray            # (T, m, 2) moving obstacles' centres
    metrics: dict                   # gcs.sim.metrics.method_metrics: per vehicle, violations, events
    result: SimResult = field(repr=False)

    @property
    def vehicle_ids(self) -> list[str]:
        return [v.id for v in self.mission.vehicles]


@dataclass(frozen=True, kw_only=True)
class SweepResult:
    rows: list[dict]                # one per run: gcs.sim.sweep.ROW_FIELDS
    summary: list[dict]             # one per (mission, method): gcs.sim.sweep.summarise

    def column(self, name: str) -> np.ndarray:
        """One field over every run, as floats (NaN where a run has none)."""
        return np.array([np.nan if r.get(name) is None else float(r[name]) for r in self.rows])


def load_mission(source: str | Path | dict) -> Mission:
    """A mission from a file, a bundled mission's name ("paper", "head_on"), or a mission
    document (a dict as the JSON file holds it). MissionError names what is wrong."""
    from gcs import mission

    if isinstance(source, dict):
        return mission.parse(json.loads(json.dumps(source)))     # a copy: parse never sees the caller's dict
    if not isinstance(source, (str, Path)):
        raise MissionError(f"load_mission: expected a path, a name or a dict, got {type(source).__name__}")
    return mission.load(source)


def plan(mission: Mission, mode: str | None = None) -> Plan:
    """Plan the leader's route in `mode` (default: the mission's planner.mode) and derive
    every vehicle's path. An unreachable goal is a GcsError."""
    from gcs.planning import plan_leader_path
    from gcs.planning.formation import tables_of

    lp = plan_leader_path(mission, mode=mode)
    tables = tables_of(lp, mission.offsets_sf_m, mission.planner)
    _, pts = lp.fitted.path.sample(0.5)
    return Plan(mission=mission, mode=lp.route.mode, route_m=lp.route.path_m, path_m=pts,
                knots_m=lp.fitted.knots_m, vehicle_paths_m=tables.points_m, s_m=tables.s_m,
                length_m=float(lp.route.length_m), threat_cost=float(lp.route.threat_cost),
                collision_free=bool(lp.collision_free), leader=lp, tables=tables)


def simulate(mission: Mission, method: str = "improved", seed: int | None = None, settle_s: float = 10.0,
             **options: Any) -> Simulation:
    """Fly the mission in simulation (gcs.sim.simulate: `options` are its keywords, e.g.
    control_rate_hz, vehicle, start, duration_s) and measure it."""
    from gcs.sim import metrics
    from gcs.sim import simulate as run

    r = run(mission, method, seed=seed, **options)
    return Simulation(mission=mission, method=method, seed=r.seed, t_s=r.t_s, pos_m=r.pos_m, vel_m_s=r.vel_m_s,
                      cmd_m_s=r.cmd_m_s, zeta_m=r.zeta_m, error_m=np.linalg.norm(r.zeta_m, axis=2),
                      moving_m=r.moving_m, metrics=metrics.method_metrics(r, mission, settle_s), result=r)


def sweep(missions: list[str | Path], seeds: int = 3, methods: tuple[str, ...] = ("improved",),
          overrides: dict[str, Any] | None = None, workers: int = 1, scheduler: str | None = None,
          out_csv: str | Path | None = None, **spec: Any) -> SweepResult:
    """missions x seeds x methods, with `overrides` ({"control.l1_m": 20}) on every mission.
    workers=1 and no scheduler: in this process, one run after the other. Otherwise on Dask
    (a LocalCluster of `workers`, or `scheduler`), streamed into out_csv (resumable; a
    temporary file when not given). spec: vehicle, settle_s, duration_s of gcs.sim.sweep.grid."""
    import tempfile

    from gcs.sim import sweep as sw
    from gcs.sim import sweep_dask

    specs = sw.grid([str(p) for p in missions], seeds, methods, list((overrides or {}).items()), **spec)
    if workers == 1 and scheduler is None:
        rows = sw.run(specs, workers=1)
    elif out_csv is not None:
        rows, _ = sweep_dask.run(specs, Path(out_csv), scheduler, workers)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            rows, _ = sweep_dask.run(specs, Path(tmp) / "runs.csv", scheduler, workers)
    return SweepResult(rows=rows, summary=sw.summarise(rows))


def figure(what: Plan | Simulation | SweepResult | list[Simulation]) -> Figure:
    """The picture of a result as a matplotlib Figure (gcs.ui.plot; no pyplot, the backend
    untouched): a Plan as Fig. 8, a Simulation as Fig. 9, several Simulations of one mission
    as Fig. 10, a SweepResult as gcs sweep's picture."""
    from gcs.ui import plot

    if isinstance(what, Plan):
        return plot.plan_fig(what.mission, {what.mode: what.leader})
    if isinstance(what, Simulation):
        return plot.fig9(what.mission, what.method, what.result)
    if isinstance(what, SweepResult):
        return plot.sweep_fig(what.summary)
    if isinstance(what, list) and what and all(isinstance(s, Simulation) for s in what):
        return plot.fig10(what[0].mission, {s.method: s.result for s in what})
    raise TypeError(f"figure: no picture for {type(what).__name__}")
