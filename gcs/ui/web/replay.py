"""A run folder as the map's scene and frames (`gcs view RUN`): mission.json for the
scene, plans.json for the planned paths, timeseries.csv for the vehicles (every tick,
thinned to REPLAY_HZ of mission time), summary.json for when the formation began."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gcs import mission as mission_mod
from gcs.errors import GcsError
from gcs.io import geo
from gcs.ui.web import scene

REPLAY_HZ = 10.0           # frames per mission second on the slider
# of gcs.flight.recorder.SERIES_FIELDS: position 0:3, velocity 3:5, formation error 5:7
REPLAY_FIELDS = ("n_m", "e_m", "d_m", "vn_m_s", "ve_m_s", "zeta_along_m", "zeta_right_m")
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
    t_s, phases, values = geo.read_tracks(run, m, REPLAY_FIELDS)
    if not len(t_s):
        raise GcsError(f"{run / 'timeseries.csv'}: no rows (the flight never streamed setpoints)")
    t_form = summary.get("formation_start_s")
    if t_form is None:                              # a run folder from before the field existed
        t_form = next((t for t, phase in zip(t_s, phases, strict=True) if phase in FORMATION_PHASES), None)
    frames, next_t, n, last = [], -np.inf, len(m.vehicles), len(t_s) - 1
    for k, (t, phase, v) in enumerate(zip(t_s.tolist(), phases, values, strict=True)):
        if t + 1e-9 < next_t and k != last:
            continue
        next_t = t + 1.0 / REPLAY_HZ
        tf = t - t_form if t_form is not None and t >= t_form else None
        err = np.linalg.norm(v[:, 5:7], axis=1) if phase in FORMATION_PHASES else None
        frames.append(scene.frame(m, t, tf, phase, v[:, 0:3], v[:, 3:5], err, ["-"] * n, ["-"] * n, [None] * n,
                                  done=k == last))
    return scene.scene(m, plans), frames
