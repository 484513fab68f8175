"""A flight's run folder: events.log, timeseries.csv and flight.tlog as the flight goes
(each flushed, so a crash loses nothing already written), then summary.json, metrics.json,
tracks.geojson and the figures at the end. What was flown in the formation phase is kept
as a FlightRecord and handed to gcs.sim.metrics and gcs.ui.plot as the same SimResult gcs.sim
returns."""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from gcs.flight.snapshot import TickSample
from gcs.io import geo
from gcs.link.tlog import TlogWriter
from gcs.mission import Mission, frames
from gcs.sim import metrics
from gcs.sim.result import SimResult
from gcs.ui.web import scene

SERIES_FIELDS = ("n_m", "e_m", "d_m", "vn_m_s", "ve_m_s", "cmd_n_m_s", "cmd_e_m_s", "cmd_d_m_s",
                 "zeta_along_m", "zeta_right_m", "lat_deg", "lon_deg")    # per vehicle, in timeseries.csv
SERIES_BATCH = 10         # ticks per timeseries.csv write
ACCEL_SPAN_S = 0.1        # telemetry is differenced over at least this span for the acceleration


@dataclass
class FlightRecord:
    """The formation phase, one entry per control tick: t (s since the formation started),
    pos and vel (n, 2) measured, cmd (n, 2) V_out, zeta (n, 2), cross (n,), moving (m, 2),
    avoid (n,); tables: (t, PathTables) per plan; events: (t, text)."""
    control_rate_hz: float
    t: list = field(default_factory=list)
    pos: list = field(default_factory=list)
    vel: list = field(default_factory=list)
    cmd: list = field(default_factory=list)
    zeta: list = field(default_factory=list)
    cross: list = field(default_factory=list)
    moving: list = field(default_factory=list)
    avoid: list = field(default_factory=list)
    tables: list = field(default_factory=list)
    events: list = field(default_factory=list)
    arrived_s: float | None = None        # when the formation arrived (formation time); None: it did not

    def result(self, t0_s: float = 0.0) -> SimResult:
        """The record as a SimResult (method "flight"); events moved onto formation time
        (their t minus t0_s) and kept only within the series."""
        t = np.array(self.t)
        vel = np.array(self.vel)
        # telemetry arrives asynchronously (50 Hz GLOBAL_POSITION_INT, cm/s): difference it
        # over spans of at least ACCEL_SPAN_S, not tick by tick, or sample timing reads as acceleration
        keep = [0]
        for k in range(1, len(t)):
            if t[k] - t[keep[-1]] >= ACCEL_SPAN_S:
                keep.append(k)
        dv = np.linalg.norm(np.diff(vel[keep], axis=0), axis=2) / np.maximum(np.diff(t[keep]), 1e-6)[:, None]
        events = [(te - t0_s, e) for te, e in self.events if 0.0 <= te - t0_s <= t[-1]]
        return SimResult("flight", None, self.control_rate_hz, t_s=t, pos_m=np.array(self.pos), vel_m_s=vel,
                         cmd_m_s=np.array(self.cmd), zeta_m=np.array(self.zeta), cross_m=np.array(self.cross),
                         moving_m=np.array(self.moving), avoid_m_s=np.array(self.avoid),
                         max_accel_m_s2=dv.max(axis=0) if len(dv) else np.zeros(vel.shape[1]),
                         tables=self.tables, events=events, arrived_s=self.arrived_s)


class Recorder:
    """The run folder `out` of one flight of `mission`. log: where events are echoed (None:
    quiet). Times are mission seconds, given by the caller (the recorder has no clock)."""

    def __init__(self, out: Path, mission: Mission, rate_hz: float, log=None):
        self.out, self.m, self.log = Path(out), mission, log
        self.record = FlightRecord(rate_hz)
        self.tlog: TlogWriter | None = None
        self._series: TextIO | None = None
        self._writer: Any = None               # a csv writer on _series
        self._rows: list[tuple] = []          # ticks not yet written (SERIES_BATCH)

    def open(self) -> None:
        """Create the folder; a reused one keeps its events.log (marked), the rest is rewritten."""
        self.out.mkdir(parents=True, exist_ok=True)
        log = self.out / "events.log"
        if log.exists() and log.stat().st_size:
            with open(log, "a") as f:
                f.write(f"--- a new run, {time.strftime('%Y-%m-%d %H:%M:%S')}: the lines above are an "
                        f"earlier run's ---\n")
        self.tlog = TlogWriter(self.out / "flight.tlog")

    def event(self, t_s: float, text: str) -> None:
        self.record.events.append((t_s, text))
        with open(self.out / "events.log", "a") as f:
            f.write(f"{t_s:9.3f} s  {text}\n")
        if self.log is not None:
            self.log(f"[{t_s:7.2f} s] {text}")

    # ------------------------------------------------------------ timeseries.csv
    def open_series(self) -> None:
        # open for the whole flight, closed by close(): no with-block can span it
        series = self._series = open(self.out / "timeseries.csv", "w", newline="")  # noqa: SIM115
        self._writer = csv.writer(series)
        self._writer.writerow(["t_s", "phase"] + [f"{v.id}_{q}" for v in self.m.vehicles for q in SERIES_FIELDS])
        series.flush()

    def take(self, s: TickSample) -> None:
        """One control tick, as the flight publishes it (gcs.flight.snapshot.TickSample), the
        recorder's only input from the tick: its row of timeseries.csv, the plans made in it,
        and in the formation phase its entry in the FlightRecord. The sample's arrays are
        write-protected copies, so they are kept as they are."""
        self._rows.append((s.t_s, s.phase, s.pos_ned_m, s.vel_ned_m_s, s.cmd_ned_m_s, s.zeta_sf_m))
        if len(self._rows) >= SERIES_BATCH:
            self._write_rows()
        self.record.tables.extend(s.plans)
        f = s.formation
        if f is not None:
            r = self.record
            r.t.append(f.t_s)
            r.pos.append(s.pos_ned_m[:, :2])
            r.vel.append(s.vel_ned_m_s)
            r.cmd.append(f.v_out_m_s)
            r.zeta.append(s.zeta_sf_m)
            r.cross.append(f.cross_m)
            r.moving.append(f.moving_m)
            r.avoid.append(f.avoid_m_s)
            if f.arrived:
                r.arrived_s = f.t_s

    def plan(self, t_s: float, tables: Any) -> None:
        """A plan made outside a tick (the formation's first, at its start), at formation time t_s."""
        self.record.tables.append((t_s, tables))

    def _write_rows(self) -> None:
        """The batch as CSV, SERIES_BATCH ticks at a time, latitude and longitude from the
        mission's geodetic origin converted for the whole batch at once (one conversion per
        tick was a tenth of the flight's CPU; a SIGKILL loses at most that many ticks, and
        flight.tlog keeps every frame); each row's numbers formatted by one %-operation over
        the whole row (per-number f-strings were most of the recorder's time at 100 vehicles)."""
        if not self._rows or self._series is None:
            return
        n = len(self._rows[0][2])
        lat, lon, _ = frames.ned_to_geodetic(self.m.geodetic_origin, np.concatenate([r[2] for r in self._rows]))
        rows = len(self._rows)
        block = np.concatenate([np.stack([r[k] for r in self._rows]).reshape(rows, n, -1) for k in (2, 3, 4, 5)]
                               + [lat.reshape(rows, n, 1), lon.reshape(rows, n, 1)], axis=2)   # (rows, n, 12)
        fmt = ",".join(["%.4f"] * (block.shape[2] - 2) + ["%.8f", "%.8f"])
        fmt = ",".join([fmt] * n)
        out = self._series
        for (t_s, phase, *_), values in zip(self._rows, block.reshape(rows, -1).tolist(), strict=True):
            out.write(f"{t_s:.4f},{phase},{fmt % tuple(values)}\r\n")
        self._rows.clear()
        out.flush()

    def close(self) -> None:
        if self._series is not None:
            self._write_rows()
            self._series.close()
            self._series = None
        if self.tlog is not None:
            self.tlog.close()

    # ------------------------------------------------------------ at the end
    def finish(self, summary: dict, t_formation_s: float, plots: bool) -> dict:
        """Write summary.json, tracks.geojson and, with two or more formation ticks, metrics.json
        and the figures; the summary (with "metrics") returned. A map or a figure that fails
        never costs the flight's data: its error goes into the summary."""
        self.close()                                # tracks.geojson reads timeseries.csv
        try:
            geo.write_tracks(self.out, self.m)
        except Exception as e:
            summary["tracks_error"] = str(e)
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2))
        # the planned paths as the live map showed them, for gcs view
        (self.out / "plans.json").write_text(json.dumps(scene.plan_entries(self.record.tables), separators=(",", ":")))
        if len(self.record.t) >= 2:
            r = self.record.result(t_formation_s)
            summary["metrics"] = metrics.method_metrics(r, self.m, min(10.0, float(r.t_s[-1]) / 2))
            (self.out / "metrics.json").write_text(json.dumps(summary["metrics"], indent=2))
            try:
                from gcs.ui import plot

                if plots:
                    plot.sim_figures(self.m, {"flight": r}, self.out)
            except Exception as e:
                summary["plot_error"] = str(e)
        return summary
