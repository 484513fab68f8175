"""Writes the scenario suite (missions/scenarios/*.json) from one template, so every
scenario differs from the others only in what its description says it tests.

    python missions/scenarios/make_scenarios.py

The paper's limits throughout (v_des 5, v_max 10, a_max 5 m/s2; moving obstacles at
4 m/s with R_min 25 m, R_max 40 m). Moving obstacles are aimed at the leader: each
starts where, at 4 m/s on its heading, it reaches the leader's nominal position
(start + v_des t along the route) at the encounter time. Written to be hard, not to pass.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

HERE = Path(__file__).resolve().parent
PAPER = HERE.parent / "paper.json"

V_DES, MOVING_SPEED, MOVING_SAFE, MOVING_INFL = 5.0, 4.0, 25.0, 40.0
START, GOAL = (45.0, 150.0), (270.0, 150.0)        # the route runs north, 225 m


def _template() -> dict:
    doc = json.loads(PAPER.read_text())
    for key in ("obstacles", "popup_obstacles", "moving_obstacles"):
        doc[key] = []
    doc["area"] = {"size_m": [300, 300], "cells": [120, 120]}
    doc["route"] = {"start_m": list(START), "goal_m": list(GOAL)}
    doc["sim"]["duration_s"] = 150         # a time limit: a run lasts until the formation arrives
    doc["communication"] = "complete"
    return doc


def _vehicles(offsets: list[tuple[float, float]], start=START) -> list[dict]:
    """Vehicles in their slots behind a leader at `start` heading north (offset [along,
    right]: right is east), each a few metres off its slot so that convergence shows."""
    out = []
    for i, (along, right) in enumerate(offsets):
        jitter = (0.0, 0.0) if i == 0 else (3.0 * math.sin(1.7 * i), 3.0 * math.cos(2.3 * i))
        out.append({"id": f"UAV{i + 1}", "role": "leader" if i == 0 else "follower",
                    "position_m": [round(start[0] + along + jitter[0], 2), round(start[1] + right + jitter[1], 2)],
                    "velocity_m_s": [3.0, 0.0], "altitude_m": 10 + 2 * i, "offset_m": [along, right, 0],
                    "connection": "stub"})
    return out


def _mover(oid: str, heading_deg: float, meet_s: float, route_start=START, lateral_m: float = 0.0,
           speed_m_s: float = MOVING_SPEED) -> dict:
    """A moving obstacle on `heading_deg` at speed_m_s that reaches the leader's nominal
    position (lateral_m to its right) at meet_s."""
    meet = (route_start[0] + V_DES * meet_s, route_start[1] + lateral_m)
    h = math.radians(heading_deg)
    start = (meet[0] - speed_m_s * meet_s * math.cos(h), meet[1] - speed_m_s * meet_s * math.sin(h))
    return {"id": oid, "start_m": [round(start[0], 2), round(start[1], 2)], "speed_m_s": speed_m_s,
            "heading_deg": heading_deg, "influence_m": MOVING_INFL, "safe_radius_m": MOVING_SAFE}


def _static(oid, centre, radius=6.0, safe=8.0, influence=30.0, known_at_s=None) -> dict:
    o = {"id": oid, "center_m": list(centre), "radius_m": radius, "safe_radius_m": safe, "influence_m": influence,
         "threat_weight": 1.0}
    if known_at_s is not None:
        o["known_at_s"] = known_at_s
    return o


TRIO = [(0, 0), (0, -20), (0, 20)]                                 # the paper's line abreast
V5 = [(0, 0), (-15, -15), (-15, 15), (-30, -30), (-30, 30)]
LINE7 = [(0, 0), (0, -12), (0, 12), (0, -24), (0, 24), (0, -36), (0, 36)]


def scenarios() -> dict[str, dict]:
    out = {}

    def add(name: str, purpose: str, vehicles, **parts):
        doc = _template()
        doc["name"], doc["description"] = name, purpose
        doc["vehicles"] = vehicles
        for key, value in parts.items():
            if key in ("sim", "area", "route"):
                doc[key] = {**doc[key], **value}
            else:
                doc[key] = value
        out[name] = doc

    add("head_on", "A moving obstacle flies straight down the route at the leader: the closing speed is 9 m/s "
        "and the printed 90-degree rule never acts head-on.", _vehicles(TRIO),
        moving_obstacles=[_mover("M1", 180, 24)])
    add("cross_45", "A moving obstacle converges on the route from behind-left at 45 degrees: a slow, long "
        "encounter that plain repulsion pushes along the obstacle's track.", _vehicles(TRIO),
        moving_obstacles=[_mover("M1", 45, 24)])
    add("cross_90", "A moving obstacle crosses the route at right angles from the west, timed to hit the leader.",
        _vehicles(TRIO), moving_obstacles=[_mover("M1", 90, 24)])
    add("cross_135", "A moving obstacle crosses the route from ahead-left at 135 degrees (closing at 8.3 m/s).",
        _vehicles(TRIO), moving_obstacles=[_mover("M1", 135, 24)])
    add("overtake", "The formation catches a moving obstacle that flies up the route ahead of it at 4 m/s: it "
        "must get past a 25 m safe radius with 1 m/s of closing speed.", _vehicles(TRIO),
        moving_obstacles=[{"id": "M1", "start_m": [80.0, 150.0], "speed_m_s": MOVING_SPEED, "heading_deg": 0,
                           "influence_m": MOVING_INFL, "safe_radius_m": MOVING_SAFE}])
    add("two_moving", "Two moving obstacles at once: one head-on at 20 s, one crossing from the east at 30 s, "
        "so the evasion of the first leads into the second.", _vehicles(TRIO),
        moving_obstacles=[_mover("M1", 180, 20, lateral_m=-10), _mover("M2", 270, 30)])
    add("popup_near_static", "A pop-up obstacle appears on the route at 15 s, 25 m beside a static one: the "
        "re-planned route has to take the formation (40 m wide) round both.", _vehicles(TRIO),
        obstacles=[_static("O1", (150, 178))],
        popup_obstacles=[_static("P1", (150, 146), known_at_s=15.0)])
    add("v_of_5", "Five vehicles in a V, a moving obstacle crossing at right angles through the V's arms.",
        _vehicles(V5), moving_obstacles=[_mover("M1", 90, 26)])
    add("line_of_7", "Seven vehicles line abreast, 72 m wide, against a head-on moving obstacle: the outer "
        "vehicles cannot all pass on one side.", _vehicles(LINE7), moving_obstacles=[_mover("M1", 180, 24)])
    tree = [["UAV2", "UAV1"], ["UAV3", "UAV1"], ["UAV4", "UAV2"], ["UAV5", "UAV3"], ["UAV1", "UAV2"]]
    add("tree_5", "A V of five on a tree graph (each follower hears only its parent): non-neighbours are not "
        "repelled by eq. 22, and a 45-degree crossing squeezes the V.", _vehicles(V5),
        communication=tree, moving_obstacles=[_mover("M1", 45, 26)])
    ring = [["UAV2", "UAV1"], ["UAV4", "UAV2"], ["UAV5", "UAV4"], ["UAV3", "UAV5"], ["UAV1", "UAV3"]]
    add("ring_5", "A V of five on a directed ring: the formation error travels round the ring, against a "
        "135-degree crossing.", _vehicles(V5), communication=ring,
        moving_obstacles=[_mover("M1", 135, 26)])
    add("narrow_gap", "Two static obstacles 60 m apart across the route: the 40 m formation must fly the 44 m "
        "gap between their safe radii.", _vehicles(TRIO),
        obstacles=[_static("O1", (150, 120)), _static("O2", (150, 180))])
    add("wind", "A steady 6 m/s wind from the west across the route (the PX4-like vehicle's drag acts on the "
        "air-relative velocity; gcs fly hands it to the stub) and a 90-degree crossing downwind of it.",
        _vehicles(TRIO), sim={"wind_m_s": [0.0, 6.0]}, moving_obstacles=[_mover("M1", 90, 24)])
    big_start, big_goal = (50.0, 250.0), (450.0, 250.0)
    add("large_area", "A 500 m area on a 200 x 200 grid, 400 m of route, and a crossing moving obstacle at 40 s.",
        _vehicles(TRIO, big_start), area={"size_m": [500, 500], "cells": [200, 200]},
        route={"start_m": list(big_start), "goal_m": list(big_goal)}, sim={"duration_s": 200},
        moving_obstacles=[_mover("M1", 90, 40, route_start=big_start)],
        obstacles=[_static("O1", (250, 290)), _static("O2", (340, 215))])
    # written to break the formation-level layer (timing, sidestep), not to pass
    add("overtake_fast", "A moving obstacle overtakes the formation from behind along the route at twice its "
        "speed (10 m/s, the vehicles' v_max): it cannot be outrun, and slowing only lets it catch up sooner.",
        _vehicles(TRIO), moving_obstacles=[_mover("M1", 0, 20, speed_m_s=2 * V_DES)])
    add("cross_both", "Two moving obstacles cross the route from both sides, from the west at 22 s and from the "
        "east at 26 s: passing behind one puts the formation in front of the other.", _vehicles(TRIO),
        moving_obstacles=[_mover("M1", 90, 22), _mover("M2", 270, 26)])
    add("v_of_5_crossers", "A V of five (60 m wide, 30 m deep) against two crossers from both sides through its "
        "arms, 6 s apart.", _vehicles(V5), moving_obstacles=[_mover("M1", 90, 24, lateral_m=-10),
                                                              _mover("M2", 270, 30, lateral_m=10)])
    add("moving_at_static", "A moving obstacle crosses the route from the east just past a static obstacle "
        "beside it (west of the route): the formation's room to dodge is on the obstacle's side.", _vehicles(TRIO),
        obstacles=[_static("O1", (160, 112))], moving_obstacles=[_mover("M1", 270, 24)])
    # real shapes: concave buildings, a fence that is not convex, a route through waypoints
    city = dict(route={"start_m": [30.0, 40.0], "goal_m": [270.0, 262.0],
                       "waypoints_m": [[75.0, 40.0], [120.0, 60.0], [200.0, 122.0], [232.0, 222.0]]},
                geofence={"polygons_m": [[[8, 8], [182, 8], [182, 92], [292, 92], [292, 292], [8, 292]]]},
                obstacles=[_polygon("L1", [(135, 70), (175, 70), (175, 86), (151, 86), (151, 110), (135, 110)]),
                           _polygon("U1", [(205, 150), (245, 150), (245, 196), (205, 196), (205, 184), (233, 184),
                                           (233, 162), (205, 162)]),
                           _static("O1", (60, 160))])
    city_start = [(30.0 + dn, 40.0 + de) for dn, de in ((0, 0), (4.3, -19.5), (-4.3, 19.5))]
    city_vehicles = _vehicles(TRIO)
    for v, (n, e) in zip(city_vehicles, city_start, strict=True):
        v["position_m"] = [round(n, 2), round(e, 2)]
    city["sim"] = {"duration_s": 300}
    add("city_block", "A route through four waypoints round an L-shaped building and a U-shaped one with a "
        "courtyard, inside a fence with a notch cut out of it: concave shapes at every turn.", city_vehicles,
        **city)
    add("city_crossing", "The city block with a moving obstacle crossing the first leg from the west at 12 s, "
        "where the fence's notch and the L-shaped building leave little room.", city_vehicles, **city,
        moving_obstacles=[{"id": "M1", "start_m": [88.0, -8.0], "speed_m_s": MOVING_SPEED, "heading_deg": 90,
                           "influence_m": MOVING_INFL, "safe_radius_m": MOVING_SAFE}])
    return out


def _polygon(oid: str, vertices, margin: float = 3.0, influence: float = 25.0) -> dict:
    """A polygon obstacle: vertices NED (north, east), its safe margin and influence from its edges."""
    return {"id": oid, "polygon_m": [list(map(float, v)) for v in vertices], "safe_margin_m": margin,
            "influence_m": influence, "threat_weight": 1.0}


def main() -> None:
    for name, doc in scenarios().items():
        (HERE / f"{name}.json").write_text(json.dumps(doc, indent=2) + "\n")
        print(f"{name}.json: {doc['description']}")


if __name__ == "__main__":
    main()
