"""gcs.api, the notebook API: what it returns, and that drawing never touches the
caller's matplotlib backend (no pyplot import, no backend switch)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from gcs import api
from gcs.errors import MissionError
from tests.conftest import PAPER


def test_load_plan_simulate_give_arrays_shaped_by_vehicle_count(paper_doc):
    m = api.load_mission(paper_doc)
    assert m.name == api.load_mission(PAPER).name == api.load_mission("paper").name == "paper"
    assert m.vehicles == api.load_mission(PAPER).vehicles
    n = len(m.vehicles)
    p = api.plan(m)
    assert p.collision_free and p.vehicle_paths_m.shape[0] == n and p.vehicle_paths_m.shape[1] == len(p.s_m)
    np.testing.assert_allclose(p.vehicle_paths_m[m.leader_index, 0], m.start_m, atol=1.0)
    s = api.simulate(m, "improved", seed=2, duration_s=20.0)
    t = len(s.t_s)
    assert s.pos_m.shape == (t, n, 2) and s.error_m.shape == (t, n) and s.moving_m.shape[1] == 1
    np.testing.assert_allclose(s.error_m, np.linalg.norm(s.zeta_m, axis=2))
    assert s.seed == 2 and s.metrics["violations"] == 0 and s.vehicle_ids == [v.id for v in m.vehicles]


def test_bad_input_names_what_is_wrong(paper_doc):
    paper_doc["limits"]["v_max_m_s"] = -1
    with pytest.raises(MissionError, match="v_max_m_s"):
        api.load_mission(paper_doc)
    with pytest.raises(MissionError, match="expected a path, a name or a dict"):
        api.load_mission(42)
    with pytest.raises(TypeError, match="no picture for int"):
        api.figure(3)


def test_sweep_in_process_and_its_columns():
    r = api.sweep(["head_on"], seeds=2, overrides={"control.l1_m": 20}, duration_s=15.0)
    assert [row["seed"] for row in r.rows] == [0, 1] and {row["overrides"] for row in r.rows} == {"control.l1_m=20"}
    assert r.summary[0]["runs"] == 2 and r.column("min_separation_m").shape == (2,)


def test_figures_leave_the_backend_alone_and_never_import_pyplot():
    code = """
import sys, matplotlib
matplotlib.use("svg")
from gcs import api
m = api.load_mission("paper")
s = api.simulate(m, "improved", duration_s=10.0)
figs = [api.figure(api.plan(m)), api.figure(s), api.figure([s]), api.figure(api.sweep(["head_on"], seeds=1,
        duration_s=10.0))]
print(json.dumps({"backend": matplotlib.get_backend(), "pyplot": "matplotlib.pyplot" in sys.modules,
                  "types": sorted({type(f).__name__ for f in figs}), "axes": [len(f.axes) for f in figs]}))
"""
    out = subprocess.run([sys.executable, "-c", "import json\n" + code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["backend"] == "svg" and got["pyplot"] is False and got["types"] == ["Figure"]
    assert all(a >= 1 for a in got["axes"])
