"""gcs plan from the command line, as a user runs it."""

import json
import subprocess
import sys

from tests.conftest import PAPER


def _gcs(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=timeout)


def test_help_lists_subcommands():
    out = _gcs("--help")
    assert out.returncode == 0
    for cmd in ("plan", "check"):
        assert cmd in out.stdout


def test_plan_json_has_every_mode_and_key(tmp_path):
    png = tmp_path / "fig8.png"
    out = _gcs("plan", str(PAPER), "--json", "--plot", str(png))
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert set(data["modes"]) == {"plain", "paper", "cost"}
    for v in data["modes"].values():
        assert {"length_m", "threat_cost", "expanded", "time_ms", "collision_free"} <= set(v)
        assert v["collision_free"] is True and v["expanded"] > 0 and v["length_m"] > 0
    assert data["modes"]["paper"]["threat_cost"] < data["modes"]["plain"]["threat_cost"]
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"


def test_plan_table_and_single_mode():
    out = _gcs("plan", str(PAPER))
    assert out.returncode == 0, out.stderr
    assert "threat cost" in out.stdout and "vs plain" in out.stdout and "paper" in out.stdout
    one = json.loads(_gcs("plan", str(PAPER), "--mode", "cost", "--json").stdout)
    assert list(one["modes"]) == ["cost"]


def test_unreachable_goal_is_one_line(tmp_path, paper_doc):
    paper_doc["obstacles"].append({"id": "WALL", "center_m": [180, 180], "radius_m": 12, "influence_m": 20})
    bad = tmp_path / "walled.json"
    bad.write_text(json.dumps(paper_doc))
    out = _gcs("plan", str(bad))
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "Traceback" not in out.stderr
    assert out.stderr.startswith("gcs: error: goal (180.0, 180.0) m is inside")


def test_check_and_missing_file(tmp_path):
    assert _gcs("check", str(PAPER)).returncode == 0
    out = _gcs("check", str(tmp_path / "nope.json"))
    assert out.returncode == 2 and "nope.json: cannot read mission file" in out.stderr


def test_a_piped_table_keeps_every_header_whole():
    """Captured (not a terminal), gcs sim's table is as wide as it needs, no header cut to
    'vehic…' and no colour codes."""
    out = _gcs("sim", str(PAPER), "--method", "improved")
    assert out.returncode == 0, out.stderr
    assert "…" not in out.stdout and "\x1b[" not in out.stdout
    for header in ("vehicle", "err RMS holding (m)", "err max whole (m)", "min clearance (m)", "max accel (m/s2)"):
        assert header in out.stdout


def test_export_kml_rebuilds_tracks_and_names_a_bad_run_folder(tmp_path):
    """gcs export RUN --kml: from timeseries.csv and mission.json where tracks.geojson is
    missing (it writes that too); a folder that is not a run, or garbage in the series, is
    one line naming the file, exit 2."""
    doc = json.loads(PAPER.read_text())
    run = tmp_path / "run"
    run.mkdir()
    (run / "mission.json").write_text(json.dumps(doc))
    ids = [v["id"] for v in doc["vehicles"]]
    header = ["t_s", "phase"] + [f"{v}_{q}" for v in ids for q in ("n_m", "e_m", "d_m")]
    rows = [[0.0, "formation"] + [x for k in range(3) for x in (10.0 * k, 5.0, -10.0)],
            [1.0, "formation"] + [x for k in range(3) for x in (10.0 * k + 4.0, 5.0, -10.0)]]
    (run / "timeseries.csv").write_text("\n".join(",".join(map(str, r)) for r in [header] + rows) + "\n")
    out = _gcs("export", str(run), "--kml", str(tmp_path / "a.kml"))
    assert out.returncode == 0, out.stderr
    assert (run / "tracks.geojson").exists() and "<Placemark>" in (tmp_path / "a.kml").read_text()
    bad = _gcs("export", str(tmp_path / "nowhere"), "--kml", str(tmp_path / "b.kml"))
    assert bad.returncode == 2 and "not a run folder" in bad.stderr and "Traceback" not in bad.stderr
    (run / "tracks.geojson").unlink()
    (run / "timeseries.csv").write_text("t_s,phase\nx,formation\n")
    bad = _gcs("export", str(run), "--kml", str(tmp_path / "c.kml"))
    assert bad.returncode == 2 and "timeseries.csv: not a gcs fly time series" in bad.stderr, bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_gcs_warm_compiles_the_kernels_make_setup_relies_on():
    out = _gcs("warm")
    assert out.returncode == 0 and out.stdout.startswith("kernels compiled and cached in "), out.stderr
