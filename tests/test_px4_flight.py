"""gcs fly on real PX4 1.16 SITL (SIH quadrotors, one per vehicle, started by gcs.flight.sitl at
the mission's positions): the paper mission and head_on complete with margins, and a
ground station killed mid-formation leaves every vehicle landing by itself, and a crossing
through a V of five keeps the formation's shape (flown_on_px4). Marker px4; skipped with a reason when no PX4
build is found ($PX4_SITL or the shared build beside the repo)."""

from __future__ import annotations

import json

import numpy as np
import pymap3d
import pytest

from gcs.sim import metrics, simulate
from px4wire import px4
from tests import px4flights
from tests.px4kit import require_px4

pytestmark = [pytest.mark.px4, pytest.mark.timeout(600)]
# closest approach to every safe radius: at least this far outside it (the real-PX4 bar). Evading
# M1 had pushed UAV1 to 0.57 m of O1's on PX4, through the tracking stage's speed correction;
# with the guards on the setpoint after it (gcs.control.step.guard) 1.8 m (O2), sim 2.0 m;
# 0.71 m (O1) once on CI, until the guard commanded the way out of its gap: 2.17 m in 12.
CLEARANCE_M = 1.0


@pytest.fixture(scope="module")
def flown_on_px4(tmp_path_factory):
    """tests.px4flights.fly_all's results: the three flights, flown together."""
    return px4flights.fly_all(tmp_path_factory, require_px4())


def _with_margins(flown: tuple) -> dict:
    """One of flown_on_px4's flights: it completed, landed and disarmed all, with no safety
    violation, every vehicle CLEARANCE_M outside every safe radius and the minimum
    separation apart; the metrics' vehicles."""
    m, returncode, stderr, out = flown
    events = (out / "events.log").read_text()
    assert returncode == 0, stderr + events
    summary = json.loads((out / "summary.json").read_text())
    assert summary["completed"] and summary["safety_violations"] == [], summary
    assert "finished: landed and disarmed" in events
    met = json.loads((out / "metrics.json").read_text())["vehicles"]
    safe = {o.id: o.safe_radius_m for o in m.obstacles_known_at(np.inf) + m.moving_obstacles}
    for vid, v in met.items():
        assert v["min_vehicle_distance_m"] >= m.safety.min_separation_m, (vid, v["min_vehicle_distance_m"])
        for oid, d in v["min_obstacle_distance_m"].items():
            assert d - safe[oid] >= CLEARANCE_M, (vid, oid, d, safe[oid])
    return met


SIM_SEEDS = 6      # gcs sim's prediction: the PX4-like model from a hover, over this many noise seeds


def test_the_paper_mission_completes_on_three_px4_instances(flown_on_px4, paper_mission):
    """Each follower's formation error RMS within 1.3x of gcs sim's (the real-PX4 bar), and the
    shape over the holding phase (_holds_its_shape: 1.80-2.14 m RMS, 5.10-5.97 m at most, flown), sim started
    as the flight is, from a hover (the mission's initial velocities gave the sim a 2 s
    head start). The prediction is the range over SIM_SEEDS noise seeds: where the leader
    stands when P1 pops up picks the re-planned route's grid cells. Measured: UAV1 3.17-3.75 m
    and UAV3 2.14-2.96 m flown, 3.56-3.65 m and 2.38-2.41 m in sim. A flight whose formation
    level sidestepped M1 when P1 became known flew UAV1 at 4.76 m while the re-plan took the
    formation back to its route; 3.39 m since it keeps the sidestep (before the formation
    was shifted as one round static obstacles: 6.9-10.3 m flown, 7.5-8.6 m in sim)."""
    m = paper_mission
    met = _with_margins(flown_on_px4["paper"])
    runs = [metrics.method_metrics(simulate(m, "improved", seed=k, start="hover"), m)["vehicles"]
            for k in range(SIM_SEEDS)]
    out = flown_on_px4["paper"][3]
    for i, v in enumerate(m.vehicles):
        if i != m.leader_index:
            fly_rms = met[v.id]["formation_error_rms_m"]
            sim_rms = [r[v.id]["formation_error_rms_m"] for r in runs]
            assert min(sim_rms) / 1.3 <= fly_rms <= max(sim_rms) * 1.3, (v.id, fly_rms, sim_rms, _windows(out, v.id))
    _holds_its_shape(flown_on_px4["paper"])


def _windows(out, vid: str) -> dict:
    """For a failure's message: vid's formation error RMS in each 5 s of the formation
    flown, and the ground station's tick lateness."""
    ts = np.genfromtxt(out / "timeseries.csv", delimiter=",", names=True, dtype=None, encoding=None)
    t, formation = ts["t_s"], ts["phase"] == "formation"
    t = t - t[formation][0]
    err = np.hypot(ts[f"{vid}_zeta_along_m"], ts[f"{vid}_zeta_right_m"])
    windows = [round(float(np.sqrt(np.mean(err[formation & (t >= a) & (t < a + 5)] ** 2))), 1)
               for a in range(0, int(t[formation][-1]), 5)]
    return {"rms_per_5_s": windows, "ticks_late_ms": json.loads((out / "summary.json").read_text())["tick_lateness_ms"]}


def _holds_its_shape(flown: tuple) -> None:
    """One of flown_on_px4's flights arrived, and over the holding phase its followers'
    error is within 1.3x of the larger of gcs sim's from a hover (the worst of SIM_SEEDS
    seeds) and the suite's bars (3 m RMS, 10 m maximum). On the V of five PX4 flies
    0.26-0.37 m RMS against the sim's 0.24-0.26 m with the velocity-estimate filter
    (docs/px4-behaviour.md), 0.43-0.60 m without it: within the bars, not always within
    1.3x of the sim."""
    m, _, _, out = flown
    summary = json.loads((out / "summary.json").read_text())
    assert summary["arrived"], summary
    phases = json.loads((out / "metrics.json").read_text())["phases"]
    sims = [metrics.phases(simulate(m, "improved", seed=k, start="hover"), m) for k in range(SIM_SEEDS)]
    rms_bar = 1.3 * max(3.0, max(p["holding_rms_m"] for p in sims))
    max_bar = 1.3 * max(10.0, max(p["holding_max_m"] for p in sims))
    assert phases["holding_rms_m"] <= rms_bar and phases["holding_max_m"] <= max_bar, (phases, sims[0])


def test_a_head_on_moving_obstacle_on_px4_is_evaded_with_the_margins(flown_on_px4):
    """gcs sweep's bars on the real autopilot rather than the model: the margins, and the
    formation's shape over the holding phase (0.47-1.01 m RMS, 1.99-3.85 m at most, flown;
    the sim from a hover 0.92-1.03 m and 3.95-4.64 m)."""
    met = _with_margins(flown_on_px4["head_on"])
    assert set(met) == {"UAV1", "UAV2", "UAV3"}
    _holds_its_shape(flown_on_px4["head_on"])


def test_a_crossing_through_a_v_of_five_on_px4_keeps_the_formations_shape(flown_on_px4):
    """Five SIH instances, M1 crossing the V's arms at right angles: the margins, the
    formation arrives, and its shape over the holding phase (_holds_its_shape)."""
    _with_margins(flown_on_px4["v_of_5"])
    _holds_its_shape(flown_on_px4["v_of_5"])


def test_sigkill_mid_formation_on_px4_every_vehicle_leaves_offboard_and_lands(flown_on_px4, paper_mission):
    """COM_OBL_RC_ACT (land, set by gcs fly before arming) is what PX4 runs when the
    setpoints stop: every vehicle out of OFFBOARD within 1.5 s, landed and disarmed,
    and none comes within the minimum separation of another meanwhile."""
    m, got = paper_mission, flown_on_px4["kill"]
    if isinstance(got, Exception):
        raise got
    if isinstance(got, str):
        pytest.skip(got)
    ids, left, landed_mode, disarmed, pos = got["ids"], got["left"], got["landed_mode"], got["disarmed"], got["pos"]
    assert len(ids) == len(m.vehicles)
    for s in ids:
        assert s in left, f"sysid {s} still in OFFBOARD after the kill"
        assert left[s] <= 1.5, (s, left[s])
        assert landed_mode[s] == px4.LAND_MODE, (s, px4.mode_name(landed_mode[s]))
        assert s in disarmed, f"sysid {s} did not land and disarm within 60 s"
    o = m.geodetic_origin
    last, closest = {}, np.inf
    for s, lat, lon in pos:
        last[s] = np.array(pymap3d.geodetic2ned(lat, lon, o.alt_m, o.lat_deg, o.lon_deg, o.alt_m)[:2])
        if len(last) == len(ids):
            p = np.array(list(last.values()))
            closest = min(closest, (np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(len(p)) * 1e9).min())
    assert closest > m.safety.min_separation_m, closest
