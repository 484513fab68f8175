"""gcs.mission: the paper mission loads; every kind of bad input is named by its JSON path."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from gcs import mission
from gcs.errors import MissionError


def test_paper_mission_loads(paper_mission):
    m = paper_mission
    assert m.area.cell_m == 2.5 and m.area.cells == (80, 80)
    assert len(m.obstacles) == 5 and len(m.popup_obstacles) == 1 and len(m.moving_obstacles) == 1
    assert [v.id for v in m.vehicles] == ["UAV1", "UAV2", "UAV3"]
    assert m.vehicles[m.leader_index].id == "UAV2"
    assert m.vehicles[0].position_m == (10.0, 0.0) and m.vehicles[2].velocity_m_s == (4.0, 2.0)
    np.testing.assert_array_equal(m.adjacency, np.ones((3, 3)) - np.eye(3))
    assert m.limits.turn_radius_m == pytest.approx(5.0)
    assert m.sim.dt_s == 0.001 and m.sim.duration_s == 120          # a time limit: the run lasts until it arrives
    assert m.obstacles_known_at(0.0) == m.obstacles
    assert m.obstacles_known_at(1e9)[-1].id == "P1"
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.name = "x"  # frozen


def _mutations():
    """(description, mutate(doc), expected start of the error message)."""
    def setp(path, value):
        def f(d):
            *head, last = path
            for k in head:
                d = d[k]
            d[last] = value
        return f

    def delp(path):
        def f(d):
            *head, last = path
            for k in head:
                d = d[k]
            del d[last]
        return f

    return [
        ("unknown top-level key", setp(["colour"], "red"), "colour: unknown key"),
        ("unknown nested key", setp(["limits", "vmax"], 3), "limits.vmax: unknown key"),
        ("missing required", delp(["route", "goal_m"]), "route.goal_m: missing"),
        ("wrong type", setp(["limits", "v_max_m_s"], "fast"), "limits.v_max_m_s: expected a finite number"),
        ("bool is not a number", setp(["limits", "a_max_m_s2"], True), "limits.a_max_m_s2: expected a finite number"),
        ("zero size", setp(["area", "size_m"], [0, 200]), "area.size_m[0]: must be > 0"),
        ("negative radius", setp(["obstacles", 1, "radius_m"], -3), "obstacles[1].radius_m: must be > 0"),
        ("non-square cells", setp(["area", "cells"], [80, 40]), "area.cells: cells must be square"),
        ("v_min above v_max", setp(["limits", "v_min_m_s"], 12), "limits.v_min_m_s: 12 is above"),
        ("desired speed outside eq. 18 band", setp(["limits", "desired_speed_m_s"], 9), "limits.desired_speed_m_s"),
        ("vehicle outside area", setp(["vehicles", 2, "position_m"], [0, 260]), "vehicles[2].position_m"),
        ("goal outside area", setp(["route", "goal_m"], [-5, 10]), "route.goal_m"),
        ("start outside area", setp(["route", "start_m"], [201, 10]), "route.start_m"),
        ("duplicate vehicle id", setp(["vehicles", 2, "id"], "UAV1"), "vehicles: duplicate vehicle id 'UAV1'"),
        ("duplicate obstacle id", setp(["popup_obstacles", 0, "id"], "O3"),
         "obstacles / popup_obstacles / moving_obstacles: duplicate"),
        ("no leader", setp(["vehicles", 1, "role"], "follower"), "vehicles: no vehicle has role"),
        ("two leaders", lambda d: d["vehicles"][0].update(role="leader", offset_m=[0, 0, 0]),
         "vehicles[1].role: a second leader"),
        ("bad role", setp(["vehicles", 0, "role"], "boss"), "vehicles[0].role: must be one of leader, follower"),
        ("shared slot", setp(["vehicles", 2, "offset_m"], [0, -20, 0]),
         "vehicles[2].offset_m: [0.0, -20.0, 0.0] is the same formation slot"),
        ("leader offset", setp(["vehicles", 1, "offset_m"], [0, 5, 0]), "vehicles[1].offset_m: the leader's offset"),
        ("bad connection", setp(["vehicles", 0, "connection"], "carrier pigeon"), "vehicles[0].connection"),
        ("short vector", setp(["vehicles", 0, "position_m"], [1]),
         "vehicles[0].position_m: expected a list of 2 numbers"),
        ("safe radius below radius", setp(["obstacles", 0, "safe_radius_m"], 1),
         "obstacles[0].safe_radius_m: must be >= 5"),
        ("m_a out of range", setp(["planner", "m_a"], 1.5), "planner.m_a: must be <= 1"),
        ("bad planner mode", setp(["planner", "mode"], "dijkstra"), "planner.mode: must be one of plain, paper, cost"),
        ("bad comm edge", setp(["communication"], [["UAV1", "UAV9"]]), "communication[0]: unknown vehicle id 'UAV9'"),
        ("isolated vehicle", setp(["communication"], [["UAV1", "UAV2"], ["UAV2", "UAV1"]]),
         "communication: vehicle 'UAV3' receives from nobody"),
        ("physics step above control period", setp(["sim", "dt_s"], 0.1), "sim.dt_s"),
        ("pop-up known at 0", setp(["popup_obstacles", 0, "known_at_s"], 0),
         "popup_obstacles[0].known_at_s: must be > 0"),
        ("obstacles not a list", setp(["obstacles"], {"id": "x"}), "obstacles: expected a list"),
        ("vehicle not an object", setp(["vehicles", 0], 7), "vehicles[0]: expected an object"),
        ("non-finite", setp(["limits", "v_max_m_s"], float("inf")), "limits.v_max_m_s: expected a finite number"),
        ("negative clearance", setp(["control", "clearance_m"], -1), "control.clearance_m"),
        ("tracking gain a string", setp(["control", "track_kp"], "high"), "control.track_kp"),
    ]


@pytest.mark.parametrize("desc,mutate,expected", _mutations(), ids=[m[0] for m in _mutations()])
def test_invalid_missions_name_the_field(paper_doc, desc, mutate, expected):
    mutate(paper_doc)
    with pytest.raises(MissionError) as e:
        mission.parse(paper_doc)
    msg = str(e.value)
    assert msg.startswith(expected), msg
    assert "\n" not in msg


def test_root_must_be_object():
    with pytest.raises(MissionError, match="expected an object"):
        mission.parse([1, 2])


def test_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"name": "x",, }')
    with pytest.raises(MissionError, match=r"bad\.json: invalid JSON at line 1 column 14"):
        mission.load(bad)
    with pytest.raises(MissionError, match=r"missing\.json: cannot read mission file"):
        mission.load(tmp_path / "missing.json")
    with pytest.raises(MissionError, match=r"^papr: no such mission file, and no bundled mission of that name "
                                           r"\(bundled: paper, scenarios/city_block, "):
        mission.load("papr")


def test_bundled_missions_by_name_from_any_folder(tmp_path, monkeypatch):
    """The package carries the paper mission and the scenario suite (gcs fly paper after
    pipx install); a file of the same name in the folder comes first."""
    monkeypatch.chdir(tmp_path)
    assert mission.load("paper").name == "paper" and mission.load("paper.json").name == "paper"
    here = mission.BUNDLED / "scenarios" / "head_on.json"
    assert mission.resolve("head_on") == mission.resolve("scenarios/head_on") == here
    assert mission.load("head_on").name == "head_on"
    assert len(mission.bundled()) == 21 and mission.resolve("paper").is_relative_to(mission.BUNDLED)
    assert mission.resolve("scenarios") == mission.BUNDLED / "scenarios"           # the bundled folder (gcs sweep)
    doc = json.loads(mission.resolve("paper").read_text())
    doc["name"] = "mine"
    (tmp_path / "paper").write_text(json.dumps(doc))
    assert mission.load("paper").name == "mine"


def test_custom_graph_loads(paper_doc):
    paper_doc["communication"] = [["UAV1", "UAV2"], ["UAV3", "UAV2"], ["UAV2", "UAV1"]]
    m = mission.parse(paper_doc)
    np.testing.assert_array_equal(m.adjacency, [[0, 1, 0], [1, 0, 0], [0, 1, 0]])


@pytest.mark.parametrize("url", ["udpin:0.0.0.0:14540", "udp://:14541", "serial:///dev/ttyUSB0:57600",
                                 "tcp:127.0.0.1:5760"])
def test_connection_urls_accepted(paper_doc, url):
    paper_doc["vehicles"][0]["connection"] = url
    assert mission.parse(paper_doc).vehicles[0].connection == url


def test_cli_bad_mission_is_one_line_no_traceback(tmp_path, paper_doc):
    paper_doc["limits"]["v_min_m_s"] = 20
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(paper_doc))
    out = subprocess.run([sys.executable, "-m", "gcs", "plan", str(bad)], capture_output=True, text=True, timeout=60)
    assert out.returncode != 0
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert "Traceback" not in out.stderr
    assert lines[0].startswith("gcs: error: ") and "limits.v_min_m_s" in lines[0] and "bad.json" in lines[0]


def test_a_schema_pointer_is_accepted_and_must_be_a_string(paper_doc):
    """Editors put "$schema" at the top to validate as you type."""
    from gcs.mission import parse

    paper_doc["$schema"] = "https://example.org/formation-gcs/mission/mission.schema.json"
    assert parse(paper_doc).name == "paper"
    paper_doc["$schema"] = 3
    with pytest.raises(MissionError, match=r"^\$schema: expected a string"):
        parse(paper_doc)


def test_the_published_json_schema_is_what_the_loader_accepts(tmp_path):
    """gcs schema: the published schema is the one the loader's own getters
    record over missions/ (so it cannot fall behind the format); every mission there
    validates against it; an unknown key, a string for a number, a role outside its
    choices and a missing required key do not; it is valid draft 2020-12."""
    import copy
    from pathlib import Path

    import jsonschema

    root = Path(__file__).resolve().parents[1]
    docs = [json.loads(f.read_text()) for f in sorted((root / "missions").rglob("*.json"))]
    published = mission.json_schema()
    assert published == mission.json_schema(docs), "run: gcs schema --from missions > gcs/mission/mission.schema.json"
    jsonschema.Draft202012Validator.check_schema(published)
    check = jsonschema.Draft202012Validator(published)
    for d in docs:
        check.validate(d)
    paper = next(d for d in docs if d["name"] == "paper")
    for mutate in (lambda d: d.update(colour="red"), lambda d: d["limits"].update(a_max_m_s2="5"),
                   lambda d: d["vehicles"][0].update(role="wingman"), lambda d: d.pop("area"),
                   lambda d: d["obstacles"][0].update(radius_m=-1)):
        bad = copy.deepcopy(paper)
        mutate(bad)
        assert not check.is_valid(bad)
        with pytest.raises(MissionError):
            mission.parse(bad)
    out = subprocess.run([sys.executable, "-m", "gcs", "schema"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and json.loads(out.stdout) == published
