"""A small Chrome DevTools Protocol client over aiohttp's WebSocket: headless Chromium for the browser tests.

Debian's `chromium` is started with `--remote-debugging-port=0`; it prints the
browser's WebSocket address on stderr; a page target is opened with
`Target.createTarget` and driven in flat session mode. Only what the tests
use: evaluate, screenshots, mouse taps, waiting for a condition.
"""

from __future__ import annotations

import asyncio
import base64
import itertools
import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import aiohttp

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")


def find_chromium() -> str | None:
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


class CdpError(RuntimeError):
    """The browser answered a command with an error, or did not answer."""


class Browser:
    """A headless Chromium process and one page in it."""

    def __init__(self, binary: str, profile: Path, width: int = 1280, height: int = 800) -> None:
        self.binary = binary
        self.profile = profile
        self.width = width
        self.height = height
        self.proc: subprocess.Popen[bytes] | None = None
        self._session: aiohttp.ClientSession | None = None
        self._ws: aiohttp.ClientWebSocketResponse | None = None
        self._ids = itertools.count(1)
        self._pending: dict[int, asyncio.Future[dict[str, Any]]] = {}
        self._reader: asyncio.Task[None] | None = None
        self.page_session: str | None = None
        self.console: list[str] = []

    async def __aenter__(self) -> Browser:
        self.proc = subprocess.Popen(
            [self.binary, "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
             "--no-first-run", "--no-default-browser-check", "--disable-extensions", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", "--metrics-recording-only", "--mute-audio",
             f"--user-data-dir={self.profile}", "--remote-debugging-address=127.0.0.1",
             "--remote-debugging-port=0", f"--window-size={self.width},{self.height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        )
        url = await asyncio.wait_for(asyncio.to_thread(self._devtools_url), 60)
        self._session = aiohttp.ClientSession()
        self._ws = await self._session.ws_connect(url, max_msg_size=64 * 1024 * 1024)
        self._reader = asyncio.create_task(self._read())
        target = await self.send("Target.createTarget", {"url": "about:blank"})
        attached = await self.send("Target.attachToTarget", {"targetId": target["targetId"], "flatten": True})
        self.page_session = attached["sessionId"]
        await self.page("Page.enable")
        await self.page("Runtime.enable")
        await self.page("Emulation.setDeviceMetricsOverride",
                        {"width": self.width, "height": self.height, "deviceScaleFactor": 1, "mobile": False})
        return self

    def _devtools_url(self) -> str:
        assert self.proc is not None and self.proc.stderr is not None
        seen = []
        for raw in self.proc.stderr:
            line = raw.decode(errors="replace")
            seen.append(line)
            match = re.search(r"DevTools listening on (ws://\S+)", line)
            if match:
                return match.group(1)
        raise CdpError("chromium exited before its DevTools address:\n" + "".join(seen[-20:]))

    async def __aexit__(self, *exc: object) -> None:
        if self._reader is not None:
            self._reader.cancel()
        if self._ws is not None:
            await self._ws.close()
        if self._session is not None:
            await self._session.close()
        if self.proc is not None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)

    async def _read(self) -> None:
        assert self._ws is not None
        async for msg in self._ws:
            if msg.type != aiohttp.WSMsgType.TEXT:
                continue
            data = json.loads(msg.data)
            if "id" in data and data["id"] in self._pending:
                self._pending.pop(data["id"]).set_result(data)
            elif data.get("method") == "Runtime.consoleAPICalled":
                args = data["params"].get("args", [])
                self.console.append(" ".join(str(a.get("value", a.get("description", ""))) for a in args))
            elif data.get("method") == "Runtime.exceptionThrown":
                self.console.append("exception: " + json.dumps(data["params"].get("exceptionDetails", {}))[:500])

    async def send(self, method: str, params: dict[str, Any] | None = None, session: str | None = None,
                   timeout_s: float = 30.0) -> dict[str, Any]:
        assert self._ws is not None
        ident = next(self._ids)
        future: asyncio.Future[dict[str, Any]] = asyncio.get_running_loop().create_future()
        self._pending[ident] = future
        message: dict[str, Any] = {"id": ident, "method": method, "params": params or {}}
        if session is not None:
            message["sessionId"] = session
        await self._ws.send_str(json.dumps(message))
        try:
            reply = await asyncio.wait_for(future, timeout_s)
        except asyncio.TimeoutError:
            raise CdpError(f"{method}: no answer in {timeout_s} s") from None
        if "error" in reply:
            raise CdpError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    async def page(self, method: str, params: dict[str, Any] | None = None) -> dict[str, Any]:
        return await self.send(method, params, session=self.page_session)

    async def goto(self, url: str) -> None:
        await self.page("Page.navigate", {"url": url})

    async def eval(self, expression: str) -> Any:
        result = await self.page("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                                      "awaitPromise": True})
        if "exceptionDetails" in result:
            raise CdpError(f"{expression}: {result['exceptionDetails'].get('text')}")
        return result["result"].get("value")

    async def wait_for(self, expression: str, timeout_s: float = 30.0, every_s: float = 0.1) -> Any:
        """Poll `expression` until it is truthy; its value. An expression that throws (the page
        not loaded yet) counts as false until the time is up."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        error: CdpError | None = None
        while True:
            try:
                value = await self.eval(expression)
            except CdpError as err:
                value, error = None, err
            if value:
                return value
            if loop.time() > deadline:
                raise CdpError(f"timed out waiting for {expression} (last error: {error}); console: {self.console[-5:]}")
            await asyncio.sleep(every_s)

    async def screenshot(self, path: Path) -> bytes:
        data = base64.b64decode((await self.page("Page.captureScreenshot", {"format": "png"}))["data"])
        path.write_bytes(data)
        return data

    async def tap(self, x: float, y: float) -> None:
        """A press and release of the left button at page coordinates (pointerdown, pointerup, click)."""
        for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
            params: dict[str, Any] = {"type": kind, "x": x, "y": y}
            if kind != "mouseMoved":
                params.update(button="left", clickCount=1, buttons=1 if kind == "mousePressed" else 0)
            await self.page("Input.dispatchMouseEvent", params)

    async def drag(self, start: tuple[float, float], end: tuple[float, float], steps: int = 8) -> None:
        """Press at `start`, move to `end` with the button held, release there."""
        await self.page("Input.dispatchMouseEvent", {"type": "mouseMoved", "x": start[0], "y": start[1]})
        await self.page("Input.dispatchMouseEvent", {"type": "mousePressed", "x": start[0], "y": start[1],
                                                     "button": "left", "buttons": 1, "clickCount": 1})
        for i in range(1, steps + 1):
            x = start[0] + (end[0] - start[0]) * i / steps
            y = start[1] + (end[1] - start[1]) * i / steps
            await self.page("Input.dispatchMouseEvent", {"type": "mouseMoved", "x": x, "y": y, "button": "left",
                                                         "buttons": 1})
        await self.page("Input.dispatchMouseEvent", {"type": "mouseReleased", "x": end[0], "y": end[1],
                                                     "button": "left", "buttons": 0, "clickCount": 1})

    async def tap_element(self, element_id: str) -> None:
        box = await self.eval(
            f"(() => {{ const r = document.getElementById({json.dumps(element_id)}).getBoundingClientRect();"
            " return [r.left + r.width / 2, r.top + r.height / 2, r.width, r.height]; })()"
        )
        assert box[2] > 0 and box[3] > 0, f"#{element_id} is not visible"
        await self.tap(box[0], box[1])
