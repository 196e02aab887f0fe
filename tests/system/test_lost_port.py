"""A serial port that goes away (a USB adapter unplugged): a real wheelchaird on `wheelchair-sim serve` ptys.

The serve process is stopped (its ptys close: what the daemon sees when an
adapter is pulled) and started again at the same paths. The daemon must zero,
fault naming the board, show it `lost`, re-open the port in the background,
re-identify the board, accept `resume`, and still exit 0 on SIGTERM leaving
MODE = STOP on the board. No traceback anywhere.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from firmware_protocol.registers import Mode
from tests.system.harness import ROOT, bench_scenario, config_file
from wheelchaird.boards import Cb405Client
from wheelchaird.clock import MonotonicClock
from wheelchaird.ctl import CtlError, send_request
from wheelchaird.link import BoardLink

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs ptys")


def _serve(links: tuple[Path, Path], scenario: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "sim_hw.cli", "serve", "--cb405", str(links[0]), "--pic", str(links[1]),
         "--scenario", str(scenario)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )


def _until(what: str, predicate: Any, limit_s: float = 30.0) -> Any:
    deadline = time.monotonic() + limit_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def _config(tmp_path: Path, links: tuple[Path, Path], sock: Path) -> Path:
    # a pty carries no parity
    return config_file(tmp_path, cb405=str(links[0]), pic=str(links[1]), socket=str(sock), parity="N")


def _status(sock: Path) -> dict[str, Any] | None:
    try:
        return send_request(str(sock), {"cmd": "status"})
    except CtlError:
        return None


def _board_health(sock: Path, board: str) -> str | None:
    reply = _status(sock)
    return None if reply is None else reply.get("boards", {}).get(board, {}).get("health")


@dataclass
class Bench:
    """`wheelchair-sim serve` (restartable) and a real `wheelchaird` on its ptys."""

    tmp: Path
    links: tuple[Path, Path]
    sock: Path
    scenario: Path
    serve: subprocess.Popen[str]
    daemon: subprocess.Popen[str] | None = None

    def restart_serve(self) -> None:
        self.serve = _serve(self.links, self.scenario)

    def drive(self, x: float) -> None:
        assert send_request(str(self.sock), {"cmd": "pose", "x": 0.0, "y": 0.0, "theta": 0.0})["ok"]
        assert send_request(str(self.sock), {"cmd": "goto", "x": x, "y": 0.0})["ok"]

    def status(self) -> dict[str, Any] | None:
        return _status(self.sock)

    def health(self, board: str) -> str | None:
        return _board_health(self.sock, board)

    def sigterm(self) -> tuple[str, str]:
        """SIGTERM to the daemon: its exit status must be 0 and its output free of tracebacks."""
        assert self.daemon is not None
        self.daemon.send_signal(signal.SIGTERM)
        out, err = self.daemon.communicate(timeout=30)
        assert self.daemon.returncode == 0, err[-2000:]
        assert "Traceback" not in err and "Traceback" not in out, err[-3000:]
        return out, err

    def cb405_holding(self) -> dict[str, int]:
        """What the CB405 holds, read over its pty after the daemon has gone."""
        with BoardLink(str(self.links[0]), parity="N", clock=MonotonicClock(), timeout_s=0.5, name="cb405") as link:
            return Cb405Client(link).read_holding()


@contextmanager
def bench(tmp_path: Path, events: str = "") -> Iterator[Bench]:
    links = (tmp_path / "cb405", tmp_path / "pic")
    scenario = bench_scenario(tmp_path, events, time_limit=3600.0)
    b = Bench(tmp_path, links, tmp_path / "ctl.sock", scenario, _serve(links, scenario))
    try:
        _until("the ptys", lambda: all(p.is_symlink() for p in links))
        b.daemon = subprocess.Popen(
            [sys.executable, "-m", "wheelchaird.cli", "--config", str(_config(tmp_path, links, b.sock))],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        _until("the daemon's boards", lambda: b.health("cb405") == "ok" and b.health("pic") == "ok")
        yield b
    finally:
        for proc in (b.daemon, b.serve):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(10)


def test_a_vanished_port_is_a_lost_board_that_is_found_again(tmp_path: Path) -> None:
    with bench(tmp_path) as b:
        b.drive(3.0)
        # the adapters are pulled: both ptys close
        b.serve.send_signal(signal.SIGTERM)
        assert b.serve.wait(20) == 0
        lost = _until("the fault", lambda: (s := b.status()) and s.get("mode") == "fault" and s)
        assert "cb405" in str(lost["reason"]), lost
        _until("both boards lost", lambda: b.health("cb405") == "lost" and b.health("pic") == "lost")
        refused = send_request(str(b.sock), {"cmd": "resume"})
        assert refused["ok"] is False and "cb405" in refused["error"]
        time.sleep(2.5)  # a few cycles with the ports gone: retried in the background, no traceback
        assert b.health("cb405") == "lost"

        # plugged back in: new ptys at the same paths
        b.restart_serve()
        _until("the boards re-identified", lambda: b.health("cb405") == "ok" and b.health("pic") == "ok")
        status = b.status()
        assert status is not None and status["mode"] == "fault"  # nothing resumes by itself
        resumed = _until("resume granted", lambda: (r := send_request(str(b.sock), {"cmd": "resume"}))["ok"] and r)
        assert resumed["mode"] in ("seek", "avoid")
        _until("driving", lambda: (s := b.status()) and s.get("mode") in ("seek", "avoid"))

        out, err = b.sigterm()
        events = [json.loads(line)["event"] for line in err.splitlines() if line.startswith("{")]
        assert "board_recovered" in events and "stopped" in events
        # what the board holds now: the daemon's last words were zero and MODE = STOP
        holding = b.cb405_holding()
        assert holding["MODE"] == Mode.STOP and (holding["CMD_LEFT"], holding["CMD_RIGHT"]) == (0, 0)


def test_sigterm_while_the_port_is_gone_exits_0_without_a_traceback(tmp_path: Path) -> None:
    with bench(tmp_path) as b:
        b.drive(3.0)
        time.sleep(1.5)
        b.serve.send_signal(signal.SIGTERM)
        b.serve.wait(20)
        _until("the board lost", lambda: b.health("cb405") == "lost")
        b.sigterm()


def test_sigterm_with_one_board_gone_leaves_mode_stop_on_the_one_that_hears(tmp_path: Path) -> None:
    """The PIC's adapter is pulled while driving (its pty vanishes): the CB405 still hears the daemon."""
    with bench(tmp_path, '[[events]]\nkind = "unplug"\nat = 8.0\nboard = "pic"\n') as b:
        b.drive(5.0)
        fault = _until("the fault", lambda: (s := b.status()) and s.get("mode") == "fault" and s)
        assert "pic" in str(fault["reason"]), fault
        _until("the pic lost", lambda: b.health("pic") == "lost")
        assert b.health("cb405") == "ok"
        b.sigterm()
        holding = b.cb405_holding()
        assert holding["MODE"] == Mode.STOP and (holding["CMD_LEFT"], holding["CMD_RIGHT"]) == (0, 0)
