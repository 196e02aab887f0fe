"""A real daemon on the emulator in real time, its control socket, and wheelchair-view's app in front of it."""

from __future__ import annotations

import threading
from collections.abc import Iterator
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
