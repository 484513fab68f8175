"""The scenario suite (missions/scenarios) swept as `gcs sweep` does: every mission, a
CI-sized subset of seeds, the improved method on the PX4-like vehicle, against the
formation's bars (docs/avoidance.md): safety, arrival, the holding phase's error, a
gathering no slower than the fair baseline's; and the sweep's own plumbing (CSV, summary,
picture, --set, bad input)."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs import mission
from gcs.sim import sweep

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "missions" / "scenarios"
SEEDS = 3                       # CI's subset; the README's table is gcs sweep at 10
# the holding phase's bars: followers' formation error RMS and maximum, every run
HOLD_RMS_M, HOLD_MAX_M = 3.0, 10.0
BASELINE_WINDOW_S = 30.0       # over twice the slowest gathering of ours (the paper mission's 11.8 s)
pytestmark = pytest.mark.timeout(600)


@pytest.fixture(scope="module")
def rows():
    specs = sweep.grid([str(SCENARIOS), str(ROOT / "missions" / "paper.json")], SEEDS, ("improved",))
    return sweep.run(specs, workers=2)


@pytest.fixture(scope="module")
def baseline_gathering():
    """{(mission, seed): the fair baseline's gathering time (inf: none)} over the first
    BASELINE_WINDOW_S of each run (a gathering is decided early; the rest of the baseline's
    run is not needed, and the improved method's own gathering must fall inside it)."""
    specs = sweep.grid([str(SCENARIOS), str(ROOT / "missions" / "paper.json")], SEEDS, ("traditional",),
                       duration_s=BASELINE_WINDOW_S)
    return {(r["mission"], r["seed"]): np.inf if r["gathering_s"] is None else r["gathering_s"]
            for r in sweep.run(specs, workers=2)}


def test_the_suite_has_its_scenarios_each_with_a_purpose():
    files = sorted(SCENARIOS.glob("*.json"))
    assert len(files) >= 12
    for f in files:
        m = mission.load(f)
        assert len(json.loads(f.read_text())["description"]) > 40, f.name
        assert m.moving_obstacles or m.obstacles or m.popup_obstacles, f.name


def test_no_run_of_the_suite_enters_a_safe_radius_or_breaks_the_separation(rows):
    """Static, pop-up and moving obstacles; every pair of vehicles, neighbours or not."""
    assert len(rows) == SEEDS * (len(list(SCENARIOS.glob("*.json"))) + 1)
    bad = [f"{r['mission']} seed {r['seed']}: {r['error'] or r['violation_list']}" for r in rows
           if r["error"] or r["violations"]]
    assert bad == []
    for r in rows:
        path = SCENARIOS / f"{r['mission']}.json" if r["mission"] != "paper" else ROOT / "missions/paper.json"
        m = mission.load(path)
        assert r["min_separation_m"] >= m.safety.min_separation_m, r
        for key in ("min_clearance_static_m", "min_clearance_moving_m"):     # at least 1 m outside every safe radius
            assert r[key] is None or r[key] >= 1.0, r


def test_every_run_arrives_with_the_leader_at_its_goal_and_every_follower_at_its_slot(rows):
    """A run lasts until the formation arrives (every vehicle within 2 m of its goal slot,
    settled), with the mission's duration as a time limit: none hits the limit."""
    late = [f"{r['mission']} seed {r['seed']}: leader {r['leader_to_goal_m']} m from its goal" for r in rows
            if not r["arrived"] or r["leader_to_goal_m"] > 3.0]
    assert late == []


def test_the_formation_holds_its_shape_through_every_encounter(rows):
    """Over the holding phase (from the gathering to the arrival, encounters included),
    the followers' formation error RMS is at most 3 m and its maximum at most 10 m in every
    run (the paper mission 2.29 m and 6.23 m at worst over 10 seeds, docs/limits.md)."""
    judged = {r["mission"] for r in rows}
    assert len(judged) >= 19, judged
    over = []
    for r in rows:
        if r["follower_err_rms_holding_m"] is None or r["follower_err_rms_holding_m"] > HOLD_RMS_M \
                or r["follower_err_max_holding_m"] > HOLD_MAX_M:
            over.append(f"{r['mission']} seed {r['seed']}: RMS {r['follower_err_rms_holding_m']}, "
                        f"max {r['follower_err_max_holding_m']}")
    assert over == []


def test_on_steady_straight_legs_the_followers_hold_their_slots_within_a_metre(rows):
    """gcs.sim.metrics.steady, a secondary figure (the holding phase's is the headline):
    straight, no avoidance acting (outside every influence radius, the avoidance term quiet,
    no predicted conflict), and so for 10 s."""
    judged = {r["mission"] for r in rows if r["follower_err_steady_max_m"] is not None}
    assert len(judged) >= 12, judged
    over = sorted({r["mission"] for r in rows
                   if (r["follower_err_steady_max_m"] or 0.0) >= 1.0})
    assert over == []


def test_the_gathering_is_never_slower_than_the_fair_baselines(rows, baseline_gathering):
    def own(r: dict) -> float:
        return np.inf if r["gathering_s"] is None else r["gathering_s"]

    def too_slow(r: dict) -> bool:
        if own(r) >= BASELINE_WINDOW_S:                # past the baseline's window: undecided, so failed
            return True
        return own(r) > baseline_gathering[(r["mission"], r["seed"])]             # no slower, not even by a tick

    slower = [f"{r['mission']} seed {r['seed']}: {own(r)} s against {baseline_gathering[(r['mission'], r['seed'])]} s"
              for r in rows if too_slow(r)]
    assert slower == []


def test_a_steady_leg_excludes_the_start_of_an_evasion():
    """The conflict prediction turns the formation away from M1 before the influence radius
    (cross_90: the followers' error reaches 2.6 m while every vehicle is still 40.5 m from
    it); those samples are not a steady leg, and the ones before them are."""
    from gcs.sim import metrics, simulate

    m = mission.load(SCENARIOS / "cross_90.json")
    r = simulate(m, "improved", seed=0)
    err = np.linalg.norm(r.zeta_m, axis=2).max(axis=1)
    near = np.linalg.norm(r.pos_m - r.moving_m[:, :1], axis=2).min(axis=1)
    q = metrics.steady(r, m)
    outside = near > m.moving_obstacles[0].influence_m
    assert (err[outside] > 2.0).any()                        # outside the radius the error rises...
    assert not q[outside & (err > 1.0)].any() and q.any()    # ...while evading, so not steady
    assert not (metrics._in_conflict(r, m) & q).any()


def test_gcs_sweep_writes_rows_summary_and_picture_and_applies_set(tmp_path):
    out = tmp_path / "sw"
    proc = subprocess.run([sys.executable, "-m", "gcs", "sweep", str(SCENARIOS / "head_on.json"), "--seeds", "2",
                           "--method", "both", "--set", "control.l1_m=20", "--out", str(out), "--json"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert [(s["mission"], s["method"], s["runs"]) for s in summary] == [("head_on", "improved", 2),
                                                                        ("head_on", "traditional", 2)]
    with open(out / "runs.csv") as f:
        got = list(csv.DictReader(f))
    assert len(got) == 4 and {r["overrides"] for r in got} == {"control.l1_m=20"}
    assert {r["seed"] for r in got} == {"0", "1"}
    assert (out / "sweep.png").stat().st_size > 1000 and json.loads((out / "summary.json").read_text()) == summary
    # the override reached the run: another L1 distance, another flight
    base = sweep.run_one(sweep.RunSpec(str(SCENARIOS / "head_on.json"), 0, "improved"))
    assert float(got[0]["follower_err_rms_whole_m"]) != base["follower_err_rms_whole_m"]


@pytest.mark.parametrize("args, says", [
    (["missing_folder"], "missing_folder: no such mission file or folder"),
    ([str(SCENARIOS / "head_on.json"), "--set", "control.l1_m"], "expected PATH=VALUE"),
    ([str(SCENARIOS / "head_on.json"), "--set", "control.l1_m=-3"], "control.l1_m"),
    ([str(SCENARIOS / "head_on.json"), "--seeds", "0"], "--seeds and --workers: must be at least 1"),
])
def test_gcs_sweep_bad_input_is_one_line(tmp_path, args, says):
    proc = subprocess.run([sys.executable, "-m", "gcs", "sweep", *args, "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith("gcs: error:") and says in line, line


def test_the_missions_wind_blows_on_the_simulated_vehicles():
    """sim.wind_m_s: SIH's drag on the air-relative velocity, in both backends' physics
    (tests/test_sim.py checks them equal); the crosswind scenario flies differently in it."""
    windy = sweep.run_one(sweep.RunSpec(str(SCENARIOS / "wind.json"), 0, "improved"))
    calm = sweep.run_one(sweep.RunSpec(str(SCENARIOS / "wind.json"), 0, "improved", (("sim.wind_m_s", [0, 0]),)))
    assert windy["violations"] == 0 and calm["violations"] == 0
    assert windy["follower_err_rms_whole_m"] != calm["follower_err_rms_whole_m"]
