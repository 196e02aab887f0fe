"""wheelchair-view over HTTP against a real daemon on the emulator: page, assets, map, stream, token, bad input."""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import Awaitable, Callable
from typing import Any

from aiohttp import ClientSession
from aiohttp.test_utils import TestClient, TestServer

from tests.view.conftest import LiveDaemon
from wheelchaird.view.app import TOKEN_HEADER, make_app
from wheelchaird.view.link import DaemonLink

TOKEN = "test-token-0123456789"


def _with_view(socket: str, body: Callable[[TestClient], Awaitable[None]], **kw: Any) -> None:
    async def main() -> None:
        link = DaemonLink(socket, retry_s=0.2)
        async with TestClient(TestServer(make_app(link, TOKEN, **kw))) as client:
            for _ in range(100):  # the link's first connection
                if link.connected and link.latest is not None:
                    break
                await asyncio.sleep(0.05)
            await body(client)

    asyncio.run(main())


async def _events(client: TestClient, want: int, timeout_s: float = 10.0) -> list[tuple[str, Any]]:
    """The first `want` events of /api/stream."""
    events: list[tuple[str, Any]] = []
    async with client.get("/api/stream") as resp:
        assert resp.status == 200 and resp.headers["Content-Type"].startswith("text/event-stream")
        name = None

        async def read() -> None:
            nonlocal name
            async for raw in resp.content:
                line = raw.decode().rstrip("\n")
                if line.startswith("event: "):
                    name = line[7:]
                elif line.startswith("data: "):
                    events.append((str(name), json.loads(line[6:])))
                    if len(events) >= want:
                        return

        await asyncio.wait_for(read(), timeout_s)
    return events


def test_the_page_and_its_assets_are_served(live_daemon: LiveDaemon) -> None:
    async def body(client: TestClient) -> None:
        page = await client.get("/")
        assert page.status == 200 and page.content_type == "text/html"
        html = await page.text()
        assert 'id="stop"' in html and "/static/app.js" in html and "/static/style.css" in html
        assert "http" not in html.replace("http-equiv", "")  # nothing fetched from elsewhere
        assert "default-src 'self'" in page.headers["Content-Security-Policy"]
        for asset, kind in (("/static/app.js", "javascript"), ("/static/style.css", "text/css")):
            resp = await client.get(asset)
            assert resp.status == 200 and kind in resp.content_type, (asset, resp.content_type)
            assert len(await resp.text()) > 1000
        assert (await client.get("/static/../cli.py")).status in (403, 404)
        assert (await client.get("/static/nothing.js")).status == 404

    _with_view(live_daemon.socket, body)


def test_map_status_and_stream_carry_what_the_page_draws(live_daemon: LiveDaemon) -> None:
    daemon = live_daemon.run.daemon

    async def body(client: TestClient) -> None:
        m = await (await client.get("/api/map")).json()
        assert len(m["walls"]) == len(daemon.building.walls) and m["walls"]
        assert m["footprint"]["width"] == daemon.chair.footprint.width
        assert len(m["sensors"]) == len(daemon.chair.sensors)
        status = await (await client.get("/api/status")).json()
        assert status["link"]["connected"] is True
        st = status["status"]
        assert st["mode"] == "idle" and st["words"].startswith("Waiting")
        events = await _events(client, 4)
        frames = [data for name, data in events if name == "status"]
        assert events[0][0] == "link" and events[0][1]["connected"]
        assert len(frames) >= 2 and frames[-1]["k"] > frames[0]["k"]  # a new frame each cycle
        f = frames[-1]
        assert len(f["pose"]) == 3 and len(f["cov"]) == 3 and all(math.isfinite(v) for v in f["pose"])
        assert f["localisation"] in ("sure", "unsure", "suspect")
        assert set(f["boards"]) == {"cb405", "pic"}
        assert 20.0 < f["battery_v"] < 30.0
        # the open room's walls are within the sonars' reach: echoes drawn as world points in the room
        assert f["echoes"], f
        x0, y0, x1, y1 = m["bounds"]
        assert all(x0 - 0.5 <= x <= x1 + 0.5 and y0 - 0.5 <= y <= y1 + 0.5 for x, y in f["echoes"])
        assert "route" in f and "goal" in f

    _with_view(live_daemon.socket, body)


def test_moving_requests_need_the_token_and_stop_does_not(live_daemon: LiveDaemon) -> None:
    daemon = live_daemon.run.daemon

    async def body(client: TestClient) -> None:
        for path, payload in (("/api/goto", {"x": 3.0, "y": 0.5}), ("/api/pose", {"x": 0.0, "y": 0.0, "theta": 0.0}),
                              ("/api/resume", {})):
            for headers in ({}, {TOKEN_HEADER: "wrong"}):
                resp = await client.post(path, json=payload, headers=headers)
                assert resp.status == 403, (path, headers)
                assert "token" in (await resp.json())["error"]
        assert daemon.modes.mode == "idle" and daemon.modes.goal is None
        ok = await client.post("/api/goto", json={"x": 3.0, "y": 0.5}, headers={TOKEN_HEADER: TOKEN})
        reply = await ok.json()
        assert ok.status == 200 and reply["ok"] and reply["goal"] == [3.0, 0.5]
        assert daemon.modes.goal == (3.0, 0.5) and daemon.modes.mode in ("seek", "avoid")
        # the stream shows the goal and the words
        frames = [d for n, d in await _events(client, 4) if n == "status"]
        assert frames[-1]["goal"] == [3.0, 0.5] and frames[-1]["words"].startswith("Going")
        # the route is planned by the cycles after the goal: from the chair to the goal
        routes = [f["route"] for f in frames if f["route"]]
        assert routes, frames
        assert len(routes[-1]) >= 2 and math.dist(routes[-1][-1], [3.0, 0.5]) < 0.3, routes[-1]
        stop = await client.post("/api/stop")  # no token, no body
        assert stop.status == 200 and (await stop.json())["ok"]
        assert daemon.modes.mode == "stopped"
        refused = await client.post("/api/goto", json={"x": 50.0, "y": 0.0}, headers={TOKEN_HEADER: TOKEN})
        assert refused.status == 409 and "outside the map" in (await refused.json())["error"]
        resumed = await client.post("/api/resume", headers={TOKEN_HEADER: TOKEN})
        assert resumed.status == 200, await resumed.text()
        assert daemon.modes.mode in ("seek", "avoid", "arrived")
        posed = await client.post("/api/pose", json={"x": 0.5, "y": 0.0, "theta": 0.1}, headers={TOKEN_HEADER: TOKEN})
        assert posed.status == 200 and (await posed.json())["pose"] == [0.5, 0.0, 0.1]
        await client.post("/api/stop")

    _with_view(live_daemon.socket, body)


def test_malformed_requests_get_a_4xx_with_a_reason_and_the_view_runs_on(live_daemon: LiveDaemon) -> None:
    auth = {TOKEN_HEADER: TOKEN}

    async def body(client: TestClient) -> None:
        cases = [
            ("/api/goto", b"{not json", "not JSON"),
            ("/api/goto", json.dumps({"x": "far", "y": 0}).encode(), "x"),
            ("/api/goto", json.dumps({"x": 1.0}).encode(), "y: field required"),
            ("/api/goto", b'{"x": NaN, "y": 0}', "finite"),
            ("/api/goto", json.dumps({"x": 1.0, "y": 0.0, "speed": 9}).encode(), "speed"),
            ("/api/pose", json.dumps({"x": 1.0, "y": 0.0, "theta": 1e400}).encode(), "theta"),
            ("/api/stop", json.dumps({"now": True}).encode(), "now"),
            ("/api/goto", b"x" * 10000, "longer than"),
        ]
        for path, data, reason in cases:
            resp = await client.post(path, data=data, headers={**auth, "Content-Type": "application/json"})
            assert 400 <= resp.status < 500, (path, data[:40], resp.status)
            error = (await resp.json())["error"]
            assert reason in error, (path, error)
        assert (await client.get("/api/goto")).status == 405
        assert (await client.get("/no/such/page")).status == 404
        # and it still serves, and the daemon still cycles
        status = await (await client.get("/api/status")).json()
        assert status["link"]["connected"] and status["status"]["mode"] == "idle"

    _with_view(live_daemon.socket, body)


def test_a_foreign_host_header_is_refused_on_loopback(live_daemon: LiveDaemon) -> None:
    async def body(client: TestClient) -> None:
        resp = await client.get("/api/status", headers={"Host": "evil.example:8405"})
        assert resp.status == 421
        assert (await client.get("/api/status", headers={"Host": "localhost:8405"})).status == 200

    _with_view(live_daemon.socket, body)


def test_the_view_says_the_daemon_went_away_and_reconnects_when_it_is_back(live_daemon: LiveDaemon) -> None:
    from wheelchaird.control import ControlServer

    async def body(client: TestClient) -> None:
        assert (await (await client.get("/api/status")).json())["link"]["connections"] == 1
        live_daemon.server.close()  # the daemon's socket goes away, as in a restart
        events = await _events(client, 4)
        gone = [d for n, d in events if n == "link" and not d["connected"]]
        assert gone and gone[0]["error"], events
        assert (await client.get("/api/status")).status == 200  # the view runs on
        reply = await client.post("/api/stop")
        assert reply.status == 503 and "does not answer" in (await reply.json())["error"]
        again = ControlServer(live_daemon.server.settings, live_daemon.run.daemon.handle)
        again.start()
        live_daemon.run.daemon.on_publish = again.publish
        live_daemon.server = again  # closed by the fixture
        for _ in range(100):
            state = (await (await client.get("/api/status")).json())["link"]
            if state["connected"]:
                break
            await asyncio.sleep(0.1)
        assert state["connected"] and state["connections"] == 2
        frames = [d for n, d in await _events(client, 3) if n == "status"]
        assert frames, "the stream carries frames again"

    _with_view(live_daemon.socket, body)
