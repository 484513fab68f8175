"""The live map's cost to the control loop: `gcs fly` on the bundled stub in real time,
once without the map (the baseline) and once with `--web` and a page open in headless
Chromium (an aiohttp WebSocket client where no Chromium is installed), alternating;
prints each run's tick lateness p50/p99/max and the median p99 difference. Asserts nothing.

    .venv/bin/python benchmarks/web.py [--vehicles 10] [--seconds 30] [--repeats 2]

The target (issue: the live map) is the p99 unchanged within 1 ms with the page open.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import queue
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
from fly import mission  # noqa: E402

CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")


def _watch_chromium(url: queue.Queue, stop: threading.Event) -> str:
    """Chromium is started before the flight (what is measured is the page open, not a
    browser starting up beside the flight), then opens the URL when it is known."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"])
        page = browser.new_page(viewport={"width": 1400, "height": 850})
        page.goto(url.get(timeout=120))
        while not stop.wait(0.2):
            page.evaluate("() => window.mapState && window.mapState.last && window.mapState.last.t_s")
        browser.close()
    return "Chromium"


def _watch_ws(urlq: queue.Queue, stop: threading.Event) -> str:
    import aiohttp

    url = urlq.get(timeout=120)

    async def go() -> None:
        async with aiohttp.ClientSession() as s:
            await (await s.get(url + "api/scene")).text()
            await (await s.get(url + "api/frames")).text()
            async with s.ws_connect(url.replace("http", "ws") + "ws") as ws:
                while not stop.is_set():
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(ws.receive(), 0.5)
    asyncio.run(go())
    return "WebSocket client"


def run(n: int, seconds: float, k: float, web: bool, client: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        path, out = Path(tmp) / "m.json", Path(tmp) / "run"
        path.write_text(json.dumps(mission(n, seconds)))
        cmd = [sys.executable, "-m", "gcs", "fly", str(path), "--quiet", "--no-plots", "--hold", "--out", str(out),
               "--speed-factor", str(k)] + (["--web", "127.0.0.1:0", "--web-linger", "0"] if web else [])
        viewer, stop, box, urlq = None, threading.Event(), {}, queue.Queue()
        if web:
            watch = _watch_chromium if client == "chromium" else _watch_ws
            viewer = threading.Thread(target=lambda: box.update(by=watch(urlq, stop)), daemon=True)
            viewer.start()
            time.sleep(3.0)                    # the browser up and idle before the flight starts
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if web:
            line = proc.stdout.readline()
            if not line.startswith("map: "):
                proc.kill()
                stop.set()
                return {"error": f"no map URL ({line.strip() or proc.stderr.read().strip()[-200:]})"}
            urlq.put(line.split()[1])
        _, err = proc.communicate(timeout=600)
        stop.set()
        if viewer is not None:
            viewer.join(30)
        if proc.returncode not in (0, 4):           # 4: completed, cut short by the time limit (what is measured)
            return {"error": (err.strip().splitlines() or ["?"])[-1]}
        summary = json.loads((out / "summary.json").read_text())
        return {**summary["tick_lateness_ms"], "by": box.get("by", "-")}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--vehicles", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=30.0, help="formation flight time per run")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--speed-factor", type=float, default=1.0, help="for smoke runs; the figures are for 1")
    ap.add_argument("--no-baseline", dest="baseline", action="store_false",
                    help="only the run with the page open (the suite's smoke run: half the time)")
    ap.add_argument("--client", choices=("chromium", "ws"), default="chromium" if CHROMIUM else "ws",
                    help="what watches the page: headless Chromium (default where installed) or a WebSocket client")
    a = ap.parse_args()
    print(f"## gcs fly --web: {a.vehicles} stub vehicles, 50 Hz, {a.seconds:g} s of formation, "
          f"speed factor {a.speed_factor:g}, {a.repeats} run(s) each, alternating")
    print(f"{'run':<22} {'late p50 ms':>12} {'p99 ms':>8} {'max ms':>8}  page")
    p99: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(a.repeats):
        for web in (False, True) if a.baseline else (True,):
            r = run(a.vehicles, a.seconds, a.speed_factor, web, a.client)
            name = "with the page open" if web else "baseline (no --web)"
            if "error" in r:
                print(f"{name:<22}  failed: {r['error']}")
                continue
            p99[web].append(r["p99"])
            print(f"{name:<22} {r['p50']:>12.2f} {r['p99']:>8.2f} {r['max']:>8.2f}  {r['by']}")
    if p99[False] and p99[True]:
        d = float(np.median(p99[True]) - np.median(p99[False]))
        print(f"median p99 with the page open minus baseline: {d:+.2f} ms (target: within 1 ms)")


if __name__ == "__main__":
    main()
