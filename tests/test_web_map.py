"""The live map (`gcs fly --web`) and its replay (`gcs view`), in a real browser: headless
Chromium (Debian's `chromium`, driven by Playwright) opens the page during a stub flight;
the vehicles' markers must move and sit where the telemetry (timeseries.csv) puts them at
the frame's time; a screenshot goes into the run folder. Skipped with a reason where no
Chromium or no Playwright is installed (.ci/run installs both)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import PAPER, low

pytestmark = pytest.mark.timeout(240)

CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
try:
    from playwright.sync_api import sync_playwright
except ImportError:                                 # pragma: no cover - the test extra has it
    sync_playwright = None
needs_browser = pytest.mark.skipif(CHROMIUM is None or sync_playwright is None,
                                   reason="no Chromium (apt install chromium, or $CHROMIUM) or no playwright")

MARKERS_JS = """() => [...document.querySelectorAll('#layer-vehicles .vehicle')].map(g => {
    const c = g.querySelector('circle');
    return {id: g.dataset.id, visible: g.getAttribute('visibility') === 'visible',
            n: g.dataset.n === undefined ? null : Number(g.dataset.n),
            e: g.dataset.e === undefined ? null : Number(g.dataset.e),
            t: g.dataset.t === undefined ? null : Number(g.dataset.t),
            cx: Number(c.getAttribute('cx')), cy: Number(c.getAttribute('cy'))};
})"""


def _series(run: Path, ids: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """timeseries.csv: t (k,) and positions (k, n, 2) north, east."""
    import csv

    with open(run / "timeseries.csv", newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    cols = [(head.index(f"{i}_n_m"), head.index(f"{i}_e_m")) for i in ids]
    body = [r for r in rows[1:] if len(r) == len(head)]
    t = np.array([float(r[0]) for r in body])
    pos = np.array([[[float(r[a]), float(r[b])] for a, b in cols] for r in body])
    return t, pos


def _at(t: np.ndarray, pos: np.ndarray, i: int, t_s: float) -> np.ndarray:
    return np.array([np.interp(t_s, t, pos[:, i, 0]), np.interp(t_s, t, pos[:, i, 1])])


def _url_from(proc: subprocess.Popen, timeout_s: float = 30.0) -> str:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if line.startswith("map: http"):
            return line.split()[1]
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f"no map URL printed: {proc.stderr.read()}")


def _browser(p):
    return p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])


@pytest.fixture(scope="module")
def mission_doc(tmp_path_factory) -> tuple[Path, dict]:
    doc = low(json.loads(PAPER.read_text()))
    doc["sim"]["duration_s"] = 22                     # the formation well under way, the moving obstacle on the move
    path = tmp_path_factory.mktemp("web") / "mission.json"
    path.write_text(json.dumps(doc))
    return path, doc


@needs_browser
def test_the_live_map_follows_the_flight_in_a_browser_and_replays_it(mission_doc, tmp_path):
    path, doc = mission_doc
    ids = [v["id"] for v in doc["vehicles"]]
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "gcs", "fly", str(path), "--speed-factor", "4", "--quiet",
                             "--no-plots", "--out", str(run), "--web", "127.0.0.1:0", "--web-linger", "30"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    samples: list[dict] = []
    try:
        url = _url_from(proc)
        assert url.startswith("http://127.0.0.1:")
        with sync_playwright() as p:
            browser = _browser(p)
            page = browser.new_page(viewport={"width": 1400, "height": 850})
            errors: list[str] = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            page.wait_for_function("() => window.mapState && window.mapState.scene !== null", timeout=15000)
            end = time.monotonic() + 150
            while time.monotonic() < end:
                samples += [dict(s, phase=page.inner_text("#phase")) for s in page.evaluate(MARKERS_JS)]
                if page.evaluate("() => !!(window.mapState.last && window.mapState.last.done)"):
                    break
                time.sleep(0.25)
            # the flight is over and its final picture is still served: a page opened now shows it
            final = browser.new_page()
            final.goto(url)
            final.wait_for_function("() => window.mapState.last && window.mapState.last.done", timeout=15000)
            final.screenshot(path=str(run / "map.png"))
            scene = page.evaluate("() => window.mapState.scene")
            paths = page.locator("#layer-paths polyline").count()
            moving = page.locator("#layer-moving .moving").count()
            browser.close()
        assert not errors, errors
    finally:
        proc.terminate()
        out, err = proc.communicate(timeout=30)
    assert (run / "map.png").stat().st_size > 10_000
    assert json.loads((run / "summary.json").read_text())["completed"], err
    assert paths >= len(ids) and moving == len(doc["moving_obstacles"]) >= 1
    n_area = scene["area_m"][0]
    t, pos = _series(run, ids)
    seen = [s for s in samples if s["visible"] and s["t"] is not None]
    assert {s["id"] for s in seen} == set(ids)
    for i, vid in enumerate(ids):
        mine = [s for s in seen if s["id"] == vid]
        ne = np.array([[s["n"], s["e"]] for s in mine])
        # the markers moved: over the formation the vehicles fly well over a hundred metres
        assert np.ptp(ne[:, 0]) + np.ptp(ne[:, 1]) > 100, vid
        for s in mine:
            # drawn where its data says (x east, y north up) ...
            assert s["cx"] == pytest.approx(s["e"], abs=1e-6) and s["cy"] == pytest.approx(n_area - s["n"], abs=1e-6)
            # ... and where the telemetry put the vehicle at that moment
            if t[0] <= s["t"] <= t[-1]:
                assert np.linalg.norm(_at(t, pos, i, s["t"]) - [s["n"], s["e"]]) < 1.0, (vid, s)
    assert any("formation" in s["phase"] for s in samples)

    # the same page replays the run folder, with a time slider
    view = subprocess.Popen([sys.executable, "-m", "gcs", "view", str(run), "--web", "127.0.0.1:0",
                             "--web-linger", "60"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = _url_from(view)
        with sync_playwright() as p:
            browser = _browser(p)
            page = browser.new_page()
            page.goto(url)
            page.wait_for_function("() => window.mapState.mode === 'replay' && window.mapState.frames.length > 0",
                                   timeout=15000)
            assert page.is_visible("#slider")
            n_frames = page.evaluate("() => window.mapState.frames.length")
            page.eval_on_selector("#slider", "(s, k) => { s.value = k; s.dispatchEvent(new Event('input')); }",
                                  n_frames // 2)
            markers = page.evaluate(MARKERS_JS)
            t_mid = page.evaluate("() => window.mapState.frames[window.mapState.index].t_s")
            browser.close()
    finally:
        view.terminate()
        view.communicate(timeout=30)
    assert t[0] < t_mid < t[-1]
    for i, s in enumerate(markers):
        assert s["t"] == pytest.approx(t_mid)
        assert np.linalg.norm(_at(t, pos, i, t_mid) - [s["n"], s["e"]]) < 0.05, s


# ---------------------------------------------------------------- without a browser
def test_web_address_parsing_and_a_bad_one_is_one_line_naming_the_option(tmp_path):
    from gcs.errors import GcsError
    from gcs.ui.web.address import parse_address

    assert parse_address("8080") == ("127.0.0.1", 8080)                 # loopback unless a host is given
    assert parse_address("0.0.0.0:0") == ("0.0.0.0", 0)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    for bad in ("", "host:", "x:99999", "abc"):
        with pytest.raises(GcsError, match="--web"):
            parse_address(bad)
    out = subprocess.run([sys.executable, "-m", "gcs", "fly", str(PAPER), "--web", "nope", "--out",
                          str(tmp_path / "run")], capture_output=True, text=True, timeout=60)
    assert out.returncode != 0 and "Traceback" not in out.stderr
    assert out.stderr.strip().splitlines()[-1].startswith("gcs: error: --web: expected [HOST:]PORT"), out.stderr
    assert not (tmp_path / "run").exists()                                # stopped before anything was made


def test_view_of_a_folder_that_is_not_a_run_is_one_line_naming_it(tmp_path):
    (tmp_path / "mission.json").write_text(PAPER.read_text())
    for folder, what in ((tmp_path / "absent", "no such directory"), (tmp_path, "no timeseries.csv")):
        out = subprocess.run([sys.executable, "-m", "gcs", "view", str(folder), "--web", "127.0.0.1:0"],
                             capture_output=True, text=True, timeout=60)
        assert out.returncode != 0 and "Traceback" not in out.stderr
        assert str(folder) in out.stderr and what in out.stderr, out.stderr


def test_the_server_serves_the_page_its_scripts_and_frames_on_loopback(paper_mission):
    import asyncio

    import aiohttp

    from gcs.ui.web import scene
    from gcs.ui.web.server import MapServer

    async def go() -> None:
        server = MapServer("live")
        server.set_scene(scene.scene(paper_mission, []))
        url = await server.start("127.0.0.1", 0)
        n = len(paper_mission.vehicles)
        first = scene.frame(paper_mission, 1.0, None, "climb", np.zeros((n, 3)), np.zeros((n, 2)), None,
                            ["ok"] * n, ["OFFBOARD"] * n, [True] * n)
        await server.publish(first)
        try:
            async with aiohttp.ClientSession() as s:
                page = await (await s.get(url)).text()
                loads = re.findall(r'(?:src|href)="([^"]+)"', page)
                assert "/static/map.js" in loads and all(u.startswith("/static/") for u in loads), loads  # no CDN
                js = await s.get(url + "static/map.js")
                assert js.status == 200 and "WebSocket" in await js.text()
                got = await (await s.get(url + "api/scene")).json()
                assert got["mode"] == "live" and len(got["vehicles"]) == n
                assert (await (await s.get(url + "api/frames")).json()) == [first]
                async with s.ws_connect(url + "ws") as ws:
                    await asyncio.sleep(0.05)
                    second = dict(first, t_s=2.0)
                    await server.publish(second)
                    assert json.loads((await ws.receive(timeout=5)).data) == second
        finally:
            await server.stop()

    asyncio.run(go())


def test_a_failing_map_is_one_event_and_never_an_exception_in_the_flight():
    """serve_flight runs in the flight's TaskGroup, where an exception aborts the flight."""
    import asyncio
    from types import SimpleNamespace

    from gcs.ui.web.live import serve_flight
    from gcs.ui.web.server import MapServer

    events: list[str] = []
    broken = SimpleNamespace(plans=())                   # a snapshot with no mission

    async def go() -> None:
        await asyncio.wait_for(serve_flight(MapServer("live"), lambda: broken, asyncio.Event(), events.append), 5.0)

    asyncio.run(go())
    assert len(events) == 1 and events[0].startswith("map: stopped (AttributeError") and "goes on" in events[0]


def test_replay_reads_a_run_killed_mid_write_and_names_a_damaged_series(tmp_path, paper_doc):
    """timeseries.csv's last line cut short (the flight killed mid-write) is left out, as
    gcs export's reader (the same one, gcs.io.geo.read_tracks) does; any other bad cell is a
    one-line error naming the file."""
    from gcs.errors import GcsError
    from gcs.flight.recorder import SERIES_FIELDS
    from gcs.ui.web import replay

    (tmp_path / "mission.json").write_text(json.dumps(paper_doc))
    ids = [v["id"] for v in paper_doc["vehicles"]]
    header = ["t_s", "phase"] + [f"{v}_{q}" for v in ids for q in SERIES_FIELDS]
    rows = [[f"{0.1 * k:.1f}", "formation"] + [f"{k + i}" for i in range(len(ids) * len(SERIES_FIELDS))]
            for k in range(5)]
    lines = [",".join(r) for r in [header] + rows]
    (tmp_path / "timeseries.csv").write_text("\n".join(lines) + "\n" + lines[-1][: len(lines[-1]) // 2] + "\n")
    _, frames = replay.load(tmp_path)
    assert [f["t_s"] for f in frames] == [0.0, 0.1, 0.2, 0.3, 0.4] and frames[-1]["done"]
    assert frames[2]["vehicles"][0]["pos_m"] == [2.0, 3.0, 4.0]          # the columns by name: n, e, d
    (tmp_path / "timeseries.csv").write_text("\n".join(lines[:2] + ["0.5,formation," + "x," * 35 + "x"] + lines[2:]))
    with pytest.raises(GcsError, match=r"timeseries\.csv: not a gcs fly time series"):
        replay.load(tmp_path)
