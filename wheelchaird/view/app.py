"""The view's web routes (aiohttp): the page and its assets, the map, the status and its stream, the requests.

    GET  /                 the page            GET /static/...   its script and style
    GET  /api/map          walls, polygons, footprint, sensors (503 while the daemon is away)
    GET  /api/status       {"link": {...}, "status": latest frame | null}
    GET  /api/stream       Server-Sent Events: `status` each cycle, `map`, `link` (daemon lost / back)
    POST /api/stop         no token: anyone who sees the screen may stop the chair
    POST /api/goto {x,y}, /api/pose {x,y,theta}, /api/resume    header X-Wheelchair-Token

Replies are JSON. 400: the body is not what the route takes (the reason says
which field); 403: no or wrong token; 409: the daemon refused (its reason);
503: the daemon's socket does not answer. Nothing a request carries can stop
the view: every failure is a reply.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Awaitable, Callable
from importlib import resources
from pathlib import Path
from typing import Any

import structlog
from aiohttp import web
from pydantic import BaseModel, ConfigDict, FiniteFloat, ValidationError

from wheelchaird.view.access import matches
from wheelchaird.view.link import DaemonLink, DaemonUnavailable

log = structlog.get_logger(module="wheelchaird.view.app")

STATIC = Path(str(resources.files("wheelchaird.view") / "static"))
TOKEN_HEADER = "X-Wheelchair-Token"
MAX_BODY_BYTES = 4096
HEARTBEAT_S = 15.0
LINK: web.AppKey[DaemonLink] = web.AppKey("link", DaemonLink)
TOKEN: web.AppKey[str] = web.AppKey("token", str)
LOCAL_ONLY: web.AppKey[bool] = web.AppKey("local_only", bool)
_LOCAL_HOSTS = ("127.0.0.1", "localhost", "[::1]")
_HEADERS = {
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; frame-ancestors 'none'; base-uri 'none'",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",  # the page's URL carries the token
    "Cache-Control": "no-store",
}


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class GotoBody(_Body):
    x: FiniteFloat
    y: FiniteFloat


class PoseBody(_Body):
    x: FiniteFloat
    y: FiniteFloat
    theta: FiniteFloat


class EmptyBody(_Body):
    pass


def _error(status: int, message: str) -> web.Response:
    return web.json_response({"ok": False, "error": message}, status=status)


@web.middleware
async def _guard(request: web.Request, handler: Callable[[web.Request], Awaitable[web.StreamResponse]]) -> web.StreamResponse:
    """Security headers on every reply; on loopback, only a loopback Host (no DNS rebinding)."""
    if request.app[LOCAL_ONLY]:
        host = (request.host or "").rsplit(":", 1)[0] if not (request.host or "").endswith("]") else request.host
        if host not in _LOCAL_HOSTS:
            return _error(421, f"Host {request.host!r} is not this machine's loopback address")
    try:
        response = await handler(request)
    except web.HTTPException as exc:
        if exc.status >= 400 and exc.content_type != "application/json":
            response = _error(exc.status, exc.reason)
        else:
            raise
    for name, value in _HEADERS.items():
        response.headers.setdefault(name, value)
    return response


async def _page(request: web.Request) -> web.StreamResponse:
    return web.FileResponse(STATIC / "index.html", headers={"Content-Type": "text/html; charset=utf-8"})


async def _map(request: web.Request) -> web.Response:
    link = request.app[LINK]
    if link.map is None:
        return _error(503, f"no map yet: the daemon's socket {link.socket_path} has not answered")
    return web.json_response(link.map)


async def _status(request: web.Request) -> web.Response:
    link = request.app[LINK]
    return web.json_response({"link": link.state(), "status": link.latest})


def _sse(event: str, data: Any) -> bytes:
    return f"event: {event}\ndata: {json.dumps(data, separators=(',', ':'))}\n\n".encode()


async def _stream(request: web.Request) -> web.StreamResponse:
    link = request.app[LINK]
    response = web.StreamResponse(headers={"Content-Type": "text/event-stream", "Cache-Control": "no-store",
                                           "X-Accel-Buffering": "no"})
    await response.prepare(request)
    queue = link.listen()
    try:
        await response.write(b"retry: 1000\n\n" + _sse("link", link.state()))
        if link.latest is not None:
            await response.write(_sse("status", link.latest))
        while True:
            try:
                event, data = await asyncio.wait_for(queue.get(), HEARTBEAT_S)
            except asyncio.TimeoutError:
                await response.write(b": heartbeat\n\n")
                continue
            await response.write(_sse(event, data))
    except (ConnectionResetError, asyncio.CancelledError):
        pass
    finally:
        link.unlisten(queue)
    return response


async def _body(request: web.Request, model: type[_Body]) -> _Body:
    if request.content_length is not None and request.content_length > MAX_BODY_BYTES:
        raise _Bad(f"body longer than {MAX_BODY_BYTES} bytes")
    raw = await request.content.read(MAX_BODY_BYTES + 1)
    if len(raw) > MAX_BODY_BYTES:
        raise _Bad(f"body longer than {MAX_BODY_BYTES} bytes")
    try:
        return model.model_validate_json(raw or b"{}")
    except ValidationError as err:
        problems = []
        for item in err.errors():
            if item["type"] == "json_invalid":
                problems.append("the body is not JSON")
            else:
                where = ".".join(str(p) for p in item["loc"]) or "body"
                problems.append(f"{where}: {item['msg'].lower()}")
        raise _Bad("; ".join(problems)) from None


class _Bad(ValueError):
    """A request body that is not what the route takes."""


def _command(cmd: str, model: type[_Body], needs_token: bool) -> Callable[[web.Request], Awaitable[web.Response]]:
    async def handle(request: web.Request) -> web.Response:
        if needs_token and not matches(request.headers.get(TOKEN_HEADER), request.app[TOKEN]):
            log.info("view_refused", cmd=cmd, reason="no token", peer=request.remote)
            return _error(403, f"{cmd} moves the chair: it needs the view's token (the URL wheelchair-view printed carries it)")
        try:
            body = await _body(request, model)
        except _Bad as err:
            return _error(400, f"{cmd}: {err}")
        try:
            reply = await request.app[LINK].request({"cmd": cmd, **body.model_dump()})
        except DaemonUnavailable as err:
            return _error(503, str(err))
        log.info("view_request", cmd=cmd, ok=reply.get("ok"), peer=request.remote)
        return web.json_response(reply, status=200 if reply.get("ok") else 409)

    return handle


def make_app(link: DaemonLink, token: str, *, local_only: bool = True, run_link: bool = True) -> web.Application:
    """The view's application; with `run_link` the link's stream runs as long as the app does."""
    app = web.Application(middlewares=[_guard], client_max_size=MAX_BODY_BYTES)
    app[LINK] = link
    app[TOKEN] = token
    app[LOCAL_ONLY] = local_only
    app.router.add_get("/", _page)
    app.router.add_static("/static/", STATIC, follow_symlinks=False)
    app.router.add_get("/api/map", _map)
    app.router.add_get("/api/status", _status)
    app.router.add_get("/api/stream", _stream)
    app.router.add_post("/api/stop", _command("stop", EmptyBody, needs_token=False))
    app.router.add_post("/api/resume", _command("resume", EmptyBody, needs_token=True))
    app.router.add_post("/api/goto", _command("goto", GotoBody, needs_token=True))
    app.router.add_post("/api/pose", _command("pose", PoseBody, needs_token=True))
    if run_link:
        async def stream_ctx(app: web.Application):  # type: ignore[no-untyped-def]
            task = asyncio.create_task(link.run())
            yield
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass

        app.cleanup_ctx.append(stream_ctx)
    return app
