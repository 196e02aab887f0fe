"""A real daemon on the emulator in real time, its control socket, and wheelchair-view's app in front of it."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest
import structlog

from tests.system.harness import bench_scenario, config
from wheelchaird.control import ControlServer
from wheelchaird.emulate import EmulatedRun


@dataclass
class LiveDaemon:
    run: EmulatedRun
    server: ControlServer
    socket: str


@pytest.fixture
def live_daemon(tmp_path: Path) -> Iterator[LiveDaemon]:
    """wheelchaird --emulate in real time (1 s cycles) with its control socket, cycling in a thread."""
    socket_path = str(tmp_path / "control.sock")
    cfg = config()
    cfg = cfg.model_copy(update={"control": cfg.control.model_copy(update={"socket": socket_path})})
    run = EmulatedRun(cfg, bench_scenario(tmp_path, time_limit=100000.0, goal_x=4.0), fast=False)
    run.begin(goto=False)
    server = ControlServer(cfg.control, run.daemon.handle)
    server.start()
    run.daemon.on_publish = server.publish
    done = threading.Event()
    thread = threading.Thread(target=lambda: run.daemon.run(until=lambda r: done.is_set()), daemon=True)
    thread.start()
    try:
        yield LiveDaemon(run, server, socket_path)
    finally:
        done.set()
        run.daemon.request_shutdown()
        thread.join(10.0)
        run.finish()
        server.close()
        structlog.reset_defaults()


def free_port() -> int:
    """A TCP port on loopback that nothing listens on just now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class ViewProcess:
    proc: subprocess.Popen[str]
    port: int
    url: str  # as printed, with the token
    token_file: Path
    stderr: str = ""


@contextmanager
def view_process(socket_path: str, tmp_path: Path) -> Iterator[ViewProcess]:
    """`wheelchair-view` as a process on a free port; SIGTERM at the end (its exit status in proc.returncode)."""
    port = free_port()
    token_file = tmp_path / "view" / "token"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wheelchaird.view.cli", "--socket", socket_path, "--listen", f"127.0.0.1:{port}",
         "--token-file", str(token_file), "--log-level", "warning"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    match = re.search(r"is at (http://127\.0\.0\.1:\d+/\?token=\S+)", line)
    view = ViewProcess(proc, port, match.group(1) if match else "", token_file)
    try:
        assert match, line + (proc.stderr.read() if proc.poll() is not None and proc.stderr else "")
        yield view
    finally:
        proc.send_signal(signal.SIGTERM)
        _, view.stderr = proc.communicate(timeout=20)
