"""The view's side of the control socket: one subscribed connection kept open (and re-opened), requests on their own.

`DaemonLink.run()` connects, asks for the `map`, `subscribe`s and reads the
stream; when the daemon goes away (a restart, a crash) it says so to every
listener and tries again every `retry_s`, asking for the map again (a restarted
daemon may have another). Listeners get ("status", frame), ("map", picture) and
("link", state) events on small queues: a page that reads slowly loses old
frames, never the newest, and never holds up the others.
"""

from __future__ import annotations

import asyncio
import json
from typing import Any

import structlog

log = structlog.get_logger(module="wheelchaird.view.link")

_LINE_LIMIT = 4 * 1024 * 1024  # a big map is one line
Event = tuple[str, Any]


class DaemonUnavailable(ConnectionError):
    """The control socket cannot be reached or did not answer in time."""


class DaemonLink:
    """The daemon as the page sees it: the latest frame, the map, whether it answers."""

    def __init__(self, socket_path: str, *, retry_s: float = 1.0, request_timeout_s: float = 5.0) -> None:
        self.socket_path = socket_path
        self.retry_s = retry_s
        self.request_timeout_s = request_timeout_s
        self.connected = False
        self.connections = 0  # subscriptions made; more than one: the daemon came back
        self.error: str | None = None  # why the last connection failed or ended
        self.map: dict[str, Any] | None = None
        self.latest: dict[str, Any] | None = None
        self._listeners: set[asyncio.Queue[Event]] = set()

    # ---- what the page gets -----------------------------------------------------------
    def state(self) -> dict[str, Any]:
        return {"connected": self.connected, "connections": self.connections, "error": self.error,
                "socket": self.socket_path}

    def listen(self, size: int = 16) -> asyncio.Queue[Event]:
        queue: asyncio.Queue[Event] = asyncio.Queue(maxsize=size)
        self._listeners.add(queue)
        return queue

    def unlisten(self, queue: asyncio.Queue[Event]) -> None:
        self._listeners.discard(queue)

    def _tell(self, event: Event) -> None:
        for queue in self._listeners:
            if queue.full():  # a slow page: drop its oldest event, keep the newest
                try:
                    queue.get_nowait()
                except asyncio.QueueEmpty:
                    pass
            queue.put_nowait(event)

    # ---- the stream -------------------------------------------------------------------
    async def run(self) -> None:
        """Keep a subscribed connection to the daemon, for ever (cancel to stop)."""
        while True:
            try:
                await self._session()
                self.error = "the daemon closed the connection"
            except (OSError, asyncio.IncompleteReadError, ValueError) as err:
                self.error = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
            if self.connected:
                log.warning("daemon_lost", socket=self.socket_path, error=self.error)
            self.connected = False
            self._tell(("link", self.state()))
            await asyncio.sleep(self.retry_s)

    async def _session(self) -> None:
        reader, writer = await asyncio.open_unix_connection(self.socket_path, limit=_LINE_LIMIT)
        try:
            writer.write(b'{"cmd": "map"}\n{"cmd": "subscribe"}\n')
            await writer.drain()
            picture = json.loads(await reader.readline() or b"null")
            if not isinstance(picture, dict) or not picture.get("ok"):
                raise ValueError(f"the daemon gave no map: {picture!r}")
            subscribed = json.loads(await reader.readline() or b"null")
            if not isinstance(subscribed, dict) or not subscribed.get("subscribed"):
                raise ValueError(f"the daemon refused subscribe: {subscribed!r}")
            self.map = {k: v for k, v in picture.items() if k != "ok"}
            self.connected = True
            self.connections += 1
            self.error = None
            log.info("daemon_connected", socket=self.socket_path, connections=self.connections)
            self._tell(("map", self.map))
            self._tell(("link", self.state()))
            while True:
                line = await reader.readline()
                if not line:
                    return
                frame = json.loads(line)
                if isinstance(frame, dict) and frame.get("stream") == "status":
                    self.latest = frame
                    self._tell(("status", frame))
        finally:
            writer.close()
            try:
                await writer.wait_closed()
            except OSError:
                pass

    # ---- requests ---------------------------------------------------------------------
    async def request(self, request: dict[str, Any]) -> dict[str, Any]:
        """One request on a connection of its own; the daemon's reply, or DaemonUnavailable."""
        line = json.dumps(request, allow_nan=False).encode() + b"\n"
        try:
            reader, writer = await asyncio.wait_for(
                asyncio.open_unix_connection(self.socket_path, limit=_LINE_LIMIT), self.request_timeout_s
            )
        except (OSError, asyncio.TimeoutError) as err:
            raise DaemonUnavailable(f"the daemon's socket {self.socket_path} does not answer ({err or 'timeout'})") from None
        try:
            writer.write(line)
            await writer.drain()
            reply_line = await asyncio.wait_for(reader.readline(), self.request_timeout_s)
        except (OSError, asyncio.TimeoutError) as err:
            raise DaemonUnavailable(f"the daemon did not answer {request.get('cmd')!r} ({err or 'timeout'})") from None
        finally:
            writer.close()
        if not reply_line:
            raise DaemonUnavailable(f"the daemon closed the connection before answering {request.get('cmd')!r}")
        reply = json.loads(reply_line)
        if not isinstance(reply, dict):
            raise DaemonUnavailable(f"the daemon's reply is not an object: {reply_line[:80]!r}")
        return reply
