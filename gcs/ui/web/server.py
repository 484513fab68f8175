"""The map page's server: aiohttp in the caller's event loop (the flight's own, so no
thread touches the flight's state), loopback by default.

Routes: `/` the page, `/static/...` what it loads (shipped in the package: no CDN, no
build step), `/api/scene` the scene with the mode ("live" or "replay"), `/api/frames`
every frame so far (a page opened late draws the trails), `/ws` each new frame as it is
published (live mode). Frames are serialised once, when published, and kept as text:
a late page's history is a join of strings, not a json.dumps of thousands of dicts in
the flight's loop."""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections import deque
from collections.abc import Callable
from pathlib import Path

from aiohttp import WSMsgType, web

from gcs.errors import GcsError

STATIC = Path(__file__).with_name("static")
HISTORY_FRAMES = 36_000           # an hour at 10 Hz; older frames drop off the trails of a page opened late


class MapServer:
    """mode "live": publish() frames as the flight goes, scene from set_scene(); mode
    "replay": one scene and all frames given at once (gcs.ui.web.replay)."""

    def __init__(self, mode: str = "live"):
        self.mode = mode
        self._scene_text = "{}"
        self.scene_version = -1                  # set_scene's version: in live mode, how many plans it has
        self._frames: deque[str] = deque(maxlen=HISTORY_FRAMES)
        self._clients: set[web.WebSocketResponse] = set()
        self._runner: web.AppRunner | None = None
        self.url = ""

    # ---------------------------------------------------------------- data
    def set_scene(self, scene: dict, version: int = 0) -> None:
        self._scene_text = json.dumps({"mode": self.mode, **scene}, separators=(",", ":"))
        self.scene_version = version

    def set_frames(self, frames: list[dict]) -> None:
        self._frames = deque((json.dumps(f, separators=(",", ":")) for f in frames), maxlen=None)

    async def publish(self, frame: dict) -> None:
        """Keep the frame and send it to every open page (a page gone is dropped)."""
        text = json.dumps(frame, separators=(",", ":"))
        self._frames.append(text)
        for ws in list(self._clients):
            try:
                await ws.send_str(text)
            except (ConnectionError, RuntimeError):
                self._clients.discard(ws)

    async def publish_every(self, period_s: float, make_frame: Callable[[], dict], done: asyncio.Event) -> None:
        """publish(make_frame()) every period_s (real seconds) until done is set, then once more."""
        while not done.is_set():
            await self.publish(make_frame())
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(done.wait(), period_s)
        await self.publish(make_frame())

    # ---------------------------------------------------------------- serving
    async def start(self, host: str, port: int) -> str:
        """Listen on host:port (0: a free port); the page's URL returned and kept in .url."""
        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/api/scene", self._scene)
        app.router.add_get("/api/frames", self._history)
        app.router.add_get("/ws", self._ws)
        app.router.add_static("/static/", STATIC)
        self._runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, host, port)
        try:
            await site.start()
        except OSError as e:
            await self._runner.cleanup()
            raise GcsError(f"--web: cannot listen on {host}:{port} ({e.strerror or e})") from None
        bound = site._server.sockets[0].getsockname()          # type: ignore[union-attr]
        shown = f"[{bound[0]}]" if ":" in bound[0] else bound[0]
        self.url = f"http://{shown}:{bound[1]}/"
        return self.url

    async def stop(self) -> None:
        for ws in list(self._clients):
            await ws.close()
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None

    async def _index(self, request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC / "index.html")

    async def _scene(self, request: web.Request) -> web.Response:
        return web.Response(text=self._scene_text, content_type="application/json")

    async def _history(self, request: web.Request) -> web.Response:
        return web.Response(text="[" + ",".join(self._frames) + "]", content_type="application/json")

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        self._clients.add(ws)
        try:
            async for msg in ws:                       # the page sends nothing; this waits for its close
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self._clients.discard(ws)
        return ws
