"""The page in a real browser: headless Chromium against `wheelchaird --emulate --view` in real time.

Marked `browser` (deselected by default; `pytest -m browser` runs it, `.ci/run`
installs Debian's chromium first). It checks what a person would: the chair
moves on the screen between two screenshots, a tap on the map (confirmed)
becomes the daemon's goal, and STOP gives a zero command on the very next
cycle. Set WHEELCHAIR_VIEW_SHOTS=DIR to keep the screenshots.
"""

from __future__ import annotations

import asyncio
import io
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.system.harness import bench_scenario
from tests.view.cdp import Browser, find_chromium
from tests.view.conftest import LiveDaemon, free_port, view_process

pytestmark = pytest.mark.browser

CHROMIUM = find_chromium()
URL_LINE = re.compile(r"wheelchair-view: the chair's screen is at (http://\S+)")


class Stream:
    """The daemon's status stream, read in a thread: every frame with its arrival order."""

    def __init__(self, path: str) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.connect(path)
        self.sock.sendall(b'{"cmd": "subscribe"}\n')
        self.frames: list[dict[str, Any]] = []
        self.lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.sock.makefile("rb"):
            frame = json.loads(line)
            if frame.get("stream") == "status":
                with self.lock:
                    self.frames.append(frame)

    def latest(self) -> dict[str, Any]:
        with self.lock:
            return self.frames[-1]

    def first(self, holds: Any, timeout_s: float = 10.0) -> dict[str, Any]:
        """The first frame (in arrival order) for which holds(frame)."""
        deadline = time.monotonic() + timeout_s  # the test's own stopwatch, not the daemon's clock
        while time.monotonic() < deadline:
            with self.lock:
                found = [f for f in self.frames if holds(f)]
            if found:
                return found[0]
            time.sleep(0.05)
        raise AssertionError(f"no such frame within {timeout_s} s")

    def after(self, k: int, timeout_s: float = 10.0) -> dict[str, Any]:
        """The first frame of a cycle after cycle k."""
        return self.first(lambda f: f.get("k") is not None and f["k"] > k, timeout_s)


@pytest.fixture
def emulated_with_view(tmp_path: Path) -> Iterator[tuple[str, str, subprocess.Popen[str]]]:
    """`wheelchaird --emulate --view` as a person starts it; (the page's URL, the socket, the process)."""
    sock = str(tmp_path / "control.sock")
    scenario = bench_scenario(tmp_path, time_limit=100000.0, goal_x=4.5, name="browser")
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "wheelchaird.cli", "--emulate", "--scenario", str(scenario), "--socket", sock,
         "--view", f"127.0.0.1:{port}", "--log-level", "warning"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
    )
    lines: list[str] = []
    url: list[str] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            match = URL_LINE.search(line)
            if match:
                url.append(match.group(1))

    threading.Thread(target=read, daemon=True).start()
    deadline = time.monotonic() + 60
    while not url and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    try:
        assert url, "no URL printed:\n" + "".join(lines)
        assert f"127.0.0.1:{port}/?token=" in url[0]
        yield url[0], sock, proc
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)
        out = "".join(lines)
        assert proc.returncode == 0, out
        assert "Traceback" not in out, out


def _changed_pixels(a: bytes, b: bytes) -> int:
    from matplotlib.image import imread

    x, y = imread(io.BytesIO(a), format="png"), imread(io.BytesIO(b), format="png")
    assert x.shape == y.shape
    return int((abs(x - y).sum(axis=2) > 0.05).sum())


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_the_page_in_chromium_shows_the_chair_moving_takes_a_tapped_goal_and_stops(
    emulated_with_view: tuple[str, str, subprocess.Popen[str]], tmp_path: Path
) -> None:
    url, sock, proc = emulated_with_view
    shots = Path(os.environ.get("WHEELCHAIR_VIEW_SHOTS") or tmp_path)
    shots.mkdir(parents=True, exist_ok=True)
    stream = Stream(sock)
    assert CHROMIUM is not None

    async def drive() -> None:
        async with Browser(CHROMIUM, tmp_path / "profile") as browser:
            await browser.goto(url)
            await browser.wait_for("window.wheelchairView && wheelchairView.map && wheelchairView.chairScreen")
            assert await browser.eval("document.getElementById('link').textContent") == "Connected"
            words = await browser.wait_for(
                "(() => { const t = document.getElementById('mode').textContent; return t.startsWith('Going') && t; })()")
            assert "Going to the goal (4.5, 0.0)" in words
            assert await browser.eval("getComputedStyle(document.getElementById('stop')).display") != "none"
            # the chair moves on the screen between two screenshots
            first_at = await browser.eval("wheelchairView.chairScreen")
            first = await browser.screenshot(shots / "view-1.png")
            await asyncio.sleep(3.5)
            second_at = await browser.eval("wheelchairView.chairScreen")
            second = await browser.screenshot(shots / "view-2.png")
            moved_px = math.dist(first_at, second_at)
            assert moved_px > 10, (first_at, second_at)
            assert _changed_pixels(first, second) > 200
            # tap the map at (1.0, 1.5) m, confirm, and the daemon takes that goal
            target = (1.0, 1.5)
            at = await browser.eval(
                "(() => { const r = document.getElementById('map').getBoundingClientRect();"
                f" const p = wheelchairView.toScreen({target[0]}, {target[1]}); return [r.left + p[0], r.top + p[1]]; }})()"
            )
            await browser.tap(*at)
            question = await browser.wait_for(
                "!document.getElementById('confirm').hidden && document.getElementById('confirm-text').textContent")
            assert question.startswith("Go to (1.0") or question.startswith("Go to (0.9"), question
            assert stream.latest()["goal"] == [4.5, 0.0]  # nothing happens before the confirmation
            await browser.screenshot(shots / "view-confirm.png")
            await browser.tap_element("confirm-yes")
            deadline = asyncio.get_running_loop().time() + 5
            while asyncio.get_running_loop().time() < deadline:
                goal = stream.latest()["goal"]
                if goal != [4.5, 0.0]:
                    break
                await asyncio.sleep(0.05)
            assert goal is not None and math.dist(goal, target) < 0.1, goal
            await browser.wait_for(
                "document.getElementById('mode').textContent.includes('(1.0, 1.5)')")
            await asyncio.sleep(2.5)
            await browser.screenshot(shots / "view-going.png")
            # STOP: a zero command on the next cycle, and the page says so
            before = stream.latest()
            assert before["mode"] in ("seek", "avoid") and before["cmd"] != [0.0, 0.0], before
            await browser.tap_element("stop")
            stopped = stream.first(lambda f: f["mode"] == "stopped")
            assert stopped["cmd"] == [0.0, 0.0], stopped  # the stop wrote zero at once
            after = stream.after(stopped["k"])  # and the next cycle commands zero too
            assert after["mode"] == "stopped" and after["cmd"] == [0.0, 0.0], after
            assert after["k"] <= before["k"] + 2, (before["k"], after["k"])
            await browser.wait_for("document.getElementById('mode').textContent.startsWith('Stopped')")
            assert not await browser.eval("document.getElementById('resume').hidden")
            await browser.screenshot(shots / "view-stopped.png")
            # Set position: press where the chair stands, drag the way it faces, confirm
            await browser.tap_element("setpose")

            async def page_xy(x: float, y: float) -> list[float]:
                return await browser.eval(
                    "(() => { const r = document.getElementById('map').getBoundingClientRect();"
                    f" const p = wheelchairView.toScreen({x}, {y}); return [r.left + p[0], r.top + p[1]]; }})()")

            await browser.drag(tuple(await page_xy(0.5, -1.0)), tuple(await page_xy(0.5, 0.0)))  # facing +y
            question = await browser.wait_for(
                "!document.getElementById('confirm').hidden && document.getElementById('confirm-text').textContent")
            assert question.startswith("Set the chair at (0.5") and "facing 90" in question, question
            await browser.tap_element("confirm-yes")
            # the daemon's own reply, as the page got it: the pose it took
            answer = await browser.wait_for("wheelchairView.lastReply && wheelchairView.lastReply.cmd === 'pose'"
                                            " && wheelchairView.lastReply")
            assert answer["status"] == 200 and answer["reply"]["ok"], answer
            x, y, theta = answer["reply"]["pose"]
            assert math.dist((x, y), (0.5, -1.0)) < 0.05 and abs(theta - math.pi / 2) < 0.05, answer
            later = stream.after(stream.latest()["k"])
            assert later["mode"] == "stopped"  # a new pose does not start the chair
            assert not [c for c in browser.console if c.startswith("exception")], browser.console

    asyncio.run(drive())
    assert proc.poll() is None  # the daemon is still running, stopped


@pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)")
def test_the_page_says_when_the_daemon_is_away_and_when_it_is_back(live_daemon: LiveDaemon, tmp_path: Path) -> None:
    """The daemon's socket goes away and comes back (a restart): the page says so, then draws again."""
    from wheelchaird.control import ControlServer

    assert CHROMIUM is not None
    with view_process(live_daemon.socket, tmp_path) as view:

        async def drive() -> None:
            async with Browser(CHROMIUM, tmp_path / "profile") as browser:
                await browser.goto(view.url)
                await browser.wait_for("document.getElementById('link').textContent === 'Connected'")
                k0 = await browser.wait_for("wheelchairView.status && wheelchairView.status.k")
                live_daemon.server.close()
                away = await browser.wait_for(
                    "(() => { const t = document.getElementById('link').textContent;"
                    " return t.includes('not answering') && t; })()")
                assert "The chair's daemon is not answering: reconnecting" in away
                assert (await browser.eval("document.getElementById('mode').textContent")).startswith("Last known:")
                assert not await browser.eval("document.getElementById('stop').hidden")  # STOP stays
                again = ControlServer(live_daemon.server.settings, live_daemon.run.daemon.handle)
                again.start()
                live_daemon.run.daemon.on_publish = again.publish
                live_daemon.server = again  # closed by the fixture
                back = await browser.wait_for(
                    "(() => { const t = document.getElementById('link').textContent;"
                    " return t.startsWith('Connected') && t; })()", timeout_s=20)
                assert back == "Connected (the daemon restarted)"
                await browser.wait_for(f"wheelchairView.status.k > {k0 + 1}")  # frames again
                assert not (await browser.eval("document.getElementById('mode').textContent")).startswith("Last")
                assert not [c for c in browser.console if c.startswith("exception")], browser.console

        asyncio.run(drive())
    assert view.proc.returncode == 0, view.stderr
