"""`gcs sweep`: missions x seeds x methods (x --set overrides), one CSV row per run, a
summary per mission and method, and a picture.

One run is one pure call, run_one(RunSpec) -> dict (a flat row): the spec carries the
mission document itself, so a worker on another machine needs the package, not the
files. `gcs sweep` maps it over the grid on Dask (gcs.sim.sweep_dask); run() here is the
plain loop (in this process, or a local process pool), the baseline benchmarks/sweep.py
measures Dask against.
"""

from __future__ import annotations

import contextlib
import csv
import json
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gcs.errors import GcsError

ROW_FIELDS = ("mission", "method", "seed", "overrides", "error", "violations", "min_clearance_static_m",
              "min_clearance_moving_m", "min_separation_m", "arrived", "arrival_s", "leader_to_goal_m",
              "gathering_s", "follower_err_rms_holding_m", "follower_err_max_holding_m", "follower_err_rms_whole_m",
              "follower_err_rms_encounter_m", "follower_err_rms_outside_m", "reform_max_s",
              "follower_err_final_max_m", "follower_err_steady_max_m", "max_speed_m_s",
              "max_cmd_accel_m_s2", "violation_list")


@dataclass(frozen=True)
class RunSpec:
    mission_path: str                     # names the run (its stem) and its errors
    seed: int
    method: str
    overrides: tuple[tuple[str, object], ...] = ()
    vehicle: str = "px4"
    settle_s: float = 10.0
    duration_s: float | None = None
    mission_text: str = ""                # the mission file's text ("": read mission_path)

    @property
    def key(self) -> tuple[str, str, str, str]:
        """(mission, method, seed, overrides) as they stand in runs.csv: what a resumed sweep skips."""
        return row_key(base_row(self))


def row_key(row: dict) -> tuple[str, str, str, str]:
    """A runs.csv row's (mission, method, seed, overrides): RunSpec.key of the run it came from."""
    return row["mission"], row["method"], str(row["seed"]), row["overrides"]


def base_row(spec: RunSpec, error: str = "") -> dict:
    """The fields of a run's row that its spec gives, and its error ("": none)."""
    return {"mission": Path(spec.mission_path).stem, "method": spec.method, "seed": spec.seed,
            "overrides": overrides_text(spec.overrides), "error": error}


def overrides_text(overrides: Iterable[tuple[str, object]]) -> str:
    return " ".join(f"{p}={json.dumps(v)}" for p, v in overrides)


def parse_set(text: str) -> tuple[str, object]:
    """"control.l1_m=20" -> ("control.l1_m", 20); the value is JSON where it parses, else a string."""
    path, sep, value = text.partition("=")
    if not sep or not path.strip():
        raise GcsError(f"--set {text!r}: expected PATH=VALUE, e.g. control.l1_m=20")
    try:
        return path.strip(), json.loads(value)
    except json.JSONDecodeError:
        return path.strip(), value


def apply_overrides(doc: dict, overrides: Iterable[tuple[str, object]]) -> dict:
    """The mission document with each dotted path set (lists indexed by number)."""
    for path, value in overrides:
        node, keys = doc, path.split(".")
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
        last = keys[-1]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return doc


def load(spec: RunSpec):
    """The mission of one run, overrides applied and validated."""
    from gcs import mission

    path = Path(spec.mission_path)
    if not spec.mission_text:
        m = mission.load(path)                    # the file's own errors, named
        if not spec.overrides:
            return m
    text = spec.mission_text or path.read_text()
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise GcsError(f"{path}: invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    try:
        return mission.parse(apply_overrides(doc, spec.overrides))
    except (KeyError, IndexError, ValueError, TypeError) as e:
        raise GcsError(f"{path}: --set: no such path ({e})") from None
    except GcsError as e:
        raise GcsError(f"{path} with --set: {e}") from None


def run_one(spec: RunSpec) -> dict:
    """Simulate one (mission, seed, method); the row of ROW_FIELDS. Errors are rows too."""
    from gcs.sim import metrics, simulate

    row = base_row(spec)
    try:
        m = load(spec)
        res = simulate(m, spec.method, seed=spec.seed, vehicle=spec.vehicle, duration_s=spec.duration_s)
    except GcsError as e:
        return {**row, "error": str(e)}
    met = metrics.method_metrics(res, m, spec.settle_s)
    vs = met["vehicles"]
    followers = [v.id for i, v in enumerate(m.vehicles) if i != m.leader_index]
    static = {o.id for o in m.obstacles_known_at(np.inf)}

    def worst(ids) -> float | None:
        c = [c for v in vs.values() for oid, c in v["clearance_m"].items() if oid in ids]
        return round(min(c), 3) if c else None

    ph = met["phases"]
    reform = ph["reform_s"]
    return {**row, "violations": met["violations"], "min_clearance_static_m": worst(static),
            "min_clearance_moving_m": worst({o.id for o in m.moving_obstacles}),
            "min_separation_m": min((v["min_vehicle_distance_m"] for v in vs.values()
                                     if v["min_vehicle_distance_m"] is not None), default=None),
            "arrived": int(ph["arrived"]), "arrival_s": ph["arrival_s"], "leader_to_goal_m": ph["leader_to_goal_m"],
            "gathering_s": ph["gathering_s"], "follower_err_rms_holding_m": ph["holding_rms_m"],
            "follower_err_max_holding_m": ph["holding_max_m"], "follower_err_rms_whole_m": ph["whole_rms_m"],
            "follower_err_rms_encounter_m": ph["holding_encounter_rms_m"],
            "follower_err_rms_outside_m": ph["holding_outside_rms_m"],
            "reform_max_s": None if not reform or None in reform else max(reform),
            "follower_err_final_max_m": max((vs[f]["final_error_m"] for f in followers), default=None),
            "follower_err_steady_max_m": max((vs[f]["steady_error_max_m"] for f in followers
                                              if vs[f]["steady_error_max_m"] is not None), default=None),
            "max_speed_m_s": max(v["max_speed_m_s"] for v in vs.values()),
            "max_cmd_accel_m_s2": max(v["max_cmd_accel_m_s2"] for v in vs.values()),
            "violation_list": "; ".join(met["violation_list"])}


def _rms(values: list[float | None]) -> float | None:
    """RMS over the vehicles that have the figure (None: none has it)."""
    have = [v for v in values if v is not None]
    return round(float(np.sqrt(np.mean(np.square(have)))), 4) if have else None


def missions_in(paths: list[str]) -> list[Path]:
    """Mission files (or bundled missions: gcs.mission.resolve) named, or every *.json in a
    folder named, sorted."""
    from gcs import mission

    out = []
    for p in map(Path, paths):
        with contextlib.suppress(GcsError):              # not bundled either: named below, as a file or folder
            p = mission.resolve(p)                       # a bundled mission or folder when no such path
        if p.is_dir():
            found = sorted(p.glob("*.json"))
            if not found:
                raise GcsError(f"{p}: no mission files (*.json) in this folder")
            out += found
        elif p.is_file():
            out.append(p)
        else:
            raise GcsError(f"{p}: no such mission file or folder")
    return out


def grid(paths: list[str], seeds: int, methods: tuple[str, ...], overrides: Iterable[tuple[str, object]] = (),
         vehicle: str = "px4", settle_s: float = 10.0, duration_s: float | None = None) -> list[RunSpec]:
    """Every run of the sweep; seeds 0 .. seeds - 1 for every mission file and method.
    Every mission is loaded once first, so a bad file or --set fails before anything runs."""
    files = missions_in(paths)
    texts = {}
    for f in files:
        load(RunSpec(str(f), 0, methods[0], tuple(overrides)))
        texts[f] = f.read_text()
    return [RunSpec(str(f), s, meth, tuple(overrides), vehicle, settle_s, duration_s, texts[f])
            for f in files for meth in methods for s in range(seeds)]


def run(specs: list[RunSpec], workers: int = 2, on_row: Callable[[dict], None] | None = None) -> list[dict]:
    """run_one over specs in `workers` processes (1: in this one), rows in spec order."""
    with ProcessPoolExecutor(max_workers=workers) if workers > 1 else nullcontext() as pool:
        rows = []
        for r in (pool.map if pool is not None else map)(run_one, specs):
            rows.append(r)
            if on_row:
                on_row(r)
        return rows


def csv_row(row: dict) -> dict:
    """A row as runs.csv holds it (None as an empty cell)."""
    return {k: ("" if row.get(k) is None else row.get(k, "")) for k in ROW_FIELDS}


INT_FIELDS = ("seed", "violations", "arrived")
TEXT_FIELDS = ("mission", "method", "overrides", "error", "violation_list")


def read_csv(path: Path) -> list[dict]:
    """runs.csv back as rows (numbers as numbers, empty cells as None); [] if there is none.
    A file that is not a sweep's runs.csv is a GcsError naming it."""
    if not path.exists():
        return []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None:
            return []
        if tuple(reader.fieldnames) != ROW_FIELDS:
            raise GcsError(f"{path}: not a gcs sweep runs.csv of this version (its columns differ); "
                           "use another --out")
        rows = []
        for r in reader:
            row: dict = {}
            for k, v in r.items():
                if k in TEXT_FIELDS:
                    row[k] = v
                elif v == "" or v is None:
                    row[k] = None
                else:
                    row[k] = int(v) if k in INT_FIELDS else float(v)
            rows.append(row)
        return rows


def summarise(rows: list[dict]) -> list[dict]:
    """One line per (mission, method): runs, runs with a violation, the worst clearances and
    separation, the median follower errors, errors."""
    out = []
    keys = sorted({(r["mission"], r["method"]) for r in rows})
    for mission, method in keys:
        rs = [r for r in rows if r["mission"] == mission and r["method"] == method]
        ok = [r for r in rs if not r["error"]]

        def pick(key, f, ok=ok):
            vals = [r[key] for r in ok if r.get(key) is not None]
            return round(float(f(vals)), 3) if vals else None

        out.append({"mission": mission, "method": method, "runs": len(rs), "errors": len(rs) - len(ok),
                    "runs_with_violation": sum(1 for r in ok if r["violations"]),
                    "arrived": sum(1 for r in ok if r["arrived"]), "arrival_max_s": pick("arrival_s", max),
                    "min_clearance_static_m": pick("min_clearance_static_m", min),
                    "min_clearance_moving_m": pick("min_clearance_moving_m", min),
                    "min_separation_m": pick("min_separation_m", min),
                    "gathering_max_s": pick("gathering_s", max),
                    "holding_rms_max_m": pick("follower_err_rms_holding_m", max),
                    "holding_max_m": pick("follower_err_max_holding_m", max),
                    "err_rms_whole_median_m": pick("follower_err_rms_whole_m", np.median),
                    "err_final_max_m": pick("follower_err_final_max_m", max),
                    "err_steady_max_m": pick("follower_err_steady_max_m", max)})
    return out
