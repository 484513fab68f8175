"""A run folder as the map's scene and frames (`gcs view RUN`): mission.json for the
scene, plans.json for the planned paths, timeseries.csv for the vehicles (every tick,
thinned to REPLAY_HZ of mission time), summary.json for when the formation began."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from gcs import mission as mission_mod
from gcs.errors import GcsError
from gcs.recorder import SERIES_FIELDS
from gcs.web import scene

REPLAY_HZ = 10.0           # frames per mission second on the slider
FORMATION_PHASES = ("formation", "arrived")


def load(run_dir: Path) -> tuple[dict, list[dict]]:
    """(scene, frames) of the run folder; a GcsError naming the file at fault."""
    run = Path(run_dir)
    if not run.is_dir():
        raise GcsError(f"{run}: not a run folder (no such directory)")
    for need in ("mission.json", "timeseries.csv"):
        if not (run / need).is_file():
            raise GcsError(f"{run}: not a gcs fly run folder (no {need})")
    m = mission_mod.load(run / "mission.json")
    plans = json.loads((run / "plans.json").read_text()) if (run / "plans.json").is_file() else []
    summary = json.loads((run / "summary.json").read_text()) if (run / "summary.json").is_file() else {}
    rows = _series(run / "timeseries.csv", [v.id for v in m.vehicles])
    t_form = summary.get("formation_start_s")
    if t_form is None:                              # a run folder from before the field existed
        t_form = next((t for t, phase, _ in rows if phase in FORMATION_PHASES), None)
    frames, next_t, n = [], -np.inf, len(m.vehicles)
    for k, (t, phase, v) in enumerate(rows):
        if t + 1e-9 < next_t and k != len(rows) - 1:
            continue
        next_t = t + 1.0 / REPLAY_HZ
        formation = phase in FORMATION_PHASES
        tf = t - t_form if t_form is not None and t >= t_form else None
        frames.append(scene.frame(m, t, tf, phase, v[:, 0:3], v[:, 3:5],
                                  np.linalg.norm(v[:, 8:10], axis=1) if formation else None,
                                  ["-"] * n, ["-"] * n, [None] * n, done=k == len(rows) - 1))
    return scene.scene(m, plans), frames


def _series(path: Path, ids: list[str]) -> list[tuple[float, str, np.ndarray]]:
    """timeseries.csv as (t_s, phase, (n, len(SERIES_FIELDS)) values) per row."""
    try:
        with open(path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader)
            cols = [header.index(f"{vid}_{q}") for vid in ids for q in SERIES_FIELDS]
            rows = []
            for row in reader:
                if len(row) != len(header):
                    continue                        # a row cut short by a crash mid-write
                v = np.array([float(row[c]) for c in cols]).reshape(len(ids), len(SERIES_FIELDS))
                rows.append((float(row[0]), row[1], v))
    except (StopIteration, ValueError) as e:
        raise GcsError(f"{path}: not a gcs fly time series ({e or 'empty'})") from None
    if not rows:
        raise GcsError(f"{path}: no rows (the flight never streamed setpoints)")
    return rows
