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
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from firmware_protocol.registers import Mode
from tests.system.harness import MAPS, ROOT, bench_scenario
from wheelchaird.boards import Cb405Client
from wheelchaird.clock import MonotonicClock
from wheelchaird.config import DEFAULT_CONFIG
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
    text = DEFAULT_CONFIG.read_text()
    text = text.replace('port = "/dev/ttyUSB0"', f'port = "{links[0]}"')
    text = text.replace('port = "/dev/ttyUSB1"', f'port = "{links[1]}"')
    text = text.replace('parity = "E"', 'parity = "N"')  # a pty carries no parity
    text = text.replace('map = "maps/bedroom.toml"', f'map = "{MAPS / "open-room.toml"}"')
    text = text.replace('chair = "chair.toml"', f'chair = "{ROOT / "config" / "chair.toml"}"')
    text = text.replace('avoid = "fuzzy/avoid.toml"', f'avoid = "{ROOT / "config" / "fuzzy" / "avoid.toml"}"')
    text = text.replace('seek = "fuzzy/seek.toml"', f'seek = "{ROOT / "config" / "fuzzy" / "seek.toml"}"')
    text = text.replace('socket = "/run/wheelchaird/control.sock"', f'socket = "{sock}"')
    assert text.count('parity = "N"') == 2 and str(sock) in text
    path = tmp_path / "wheelchaird.toml"
    path.write_text(text)
    return path


def _status(sock: Path) -> dict[str, Any] | None:
    try:
        return send_request(str(sock), {"cmd": "status"})
    except CtlError:
        return None


def _board_health(sock: Path, board: str) -> str | None:
    reply = _status(sock)
    return None if reply is None else reply.get("boards", {}).get(board, {}).get("health")


def test_a_vanished_port_is_a_lost_board_that_is_found_again(tmp_path: Path) -> None:
    links = (tmp_path / "cb405", tmp_path / "pic")
    sock = tmp_path / "ctl.sock"
    scenario = bench_scenario(tmp_path, time_limit=3600.0)
    serve = _serve(links, scenario)
    daemon = None
    try:
        _until("the ptys", lambda: all(p.is_symlink() for p in links))
        daemon = subprocess.Popen(
            [sys.executable, "-m", "wheelchaird.cli", "--config", str(_config(tmp_path, links, sock))],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        _until("the daemon's boards", lambda: _board_health(sock, "cb405") == "ok" and _board_health(sock, "pic") == "ok")
        assert send_request(str(sock), {"cmd": "pose", "x": 0.0, "y": 0.0, "theta": 0.0})["ok"]
        assert send_request(str(sock), {"cmd": "goto", "x": 3.0, "y": 0.0})["ok"]

        # the adapters are pulled: both ptys close
        serve.send_signal(signal.SIGTERM)
        assert serve.wait(20) == 0
        lost = _until("the fault", lambda: (s := _status(sock)) and s.get("mode") == "fault" and s)
        assert "cb405" in str(lost["reason"]), lost
        _until("both boards lost", lambda: _board_health(sock, "cb405") == "lost" and _board_health(sock, "pic") == "lost")
        refused = send_request(str(sock), {"cmd": "resume"})
        assert refused["ok"] is False and "cb405" in refused["error"]
        time.sleep(2.5)  # a few cycles with the ports gone: retried in the background, no traceback
        assert _board_health(sock, "cb405") == "lost"

        # plugged back in: new ptys at the same paths
        serve = _serve(links, scenario)
        _until("the boards re-identified", lambda: _board_health(sock, "cb405") == "ok" and _board_health(sock, "pic") == "ok")
        status = _status(sock)
        assert status is not None and status["mode"] == "fault"  # nothing resumes by itself
        resumed = _until("resume granted", lambda: (r := send_request(str(sock), {"cmd": "resume"}))["ok"] and r)
        assert resumed["mode"] in ("seek", "avoid")
        _until("driving", lambda: (s := _status(sock)) and s.get("mode") in ("seek", "avoid"))

        daemon.send_signal(signal.SIGTERM)
        out, err = daemon.communicate(timeout=30)
        assert daemon.returncode == 0, err[-2000:]
        assert "Traceback" not in err and "Traceback" not in out, err[-3000:]
        events = [json.loads(line)["event"] for line in err.splitlines() if line.startswith("{")]
        assert "board_recovered" in events and "stopped" in events
        # what the board holds now: the daemon's last words were zero and MODE = STOP
        with BoardLink(str(links[0]), parity="N", clock=MonotonicClock(), timeout_s=0.5, name="cb405") as link:
            holding = Cb405Client(link).read_holding()
        assert holding["MODE"] == Mode.STOP and (holding["CMD_LEFT"], holding["CMD_RIGHT"]) == (0, 0)
    finally:
        for proc in (daemon, serve):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(10)


def test_sigterm_while_the_port_is_gone_exits_0_without_a_traceback(tmp_path: Path) -> None:
    links = (tmp_path / "cb405", tmp_path / "pic")
    sock = tmp_path / "ctl.sock"
    serve = _serve(links, bench_scenario(tmp_path, time_limit=3600.0))
    daemon = None
    try:
        _until("the ptys", lambda: all(p.is_symlink() for p in links))
        daemon = subprocess.Popen(
            [sys.executable, "-m", "wheelchaird.cli", "--config", str(_config(tmp_path, links, sock))],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        _until("the daemon's boards", lambda: _board_health(sock, "cb405") == "ok")
        assert send_request(str(sock), {"cmd": "pose", "x": 0.0, "y": 0.0, "theta": 0.0})["ok"]
        assert send_request(str(sock), {"cmd": "goto", "x": 3.0, "y": 0.0})["ok"]
        time.sleep(1.5)
        serve.send_signal(signal.SIGTERM)
        serve.wait(20)
        _until("the board lost", lambda: _board_health(sock, "cb405") == "lost")
        daemon.send_signal(signal.SIGTERM)
        _, err = daemon.communicate(timeout=30)
        assert daemon.returncode == 0, err[-2000:]
        assert "Traceback" not in err, err[-3000:]
    finally:
        for proc in (daemon, serve):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(10)


def test_sigterm_with_one_board_gone_leaves_mode_stop_on_the_one_that_hears(tmp_path: Path) -> None:
    """The PIC's adapter is pulled while driving (its pty vanishes): the CB405 still hears the daemon."""
    links = (tmp_path / "cb405", tmp_path / "pic")
    sock = tmp_path / "ctl.sock"
    unplug = '[[events]]\nkind = "unplug"\nat = 8.0\nboard = "pic"\n'
    serve = _serve(links, bench_scenario(tmp_path, unplug, time_limit=3600.0))
    daemon = None
    try:
        _until("the ptys", lambda: all(p.is_symlink() for p in links))
        daemon = subprocess.Popen(
            [sys.executable, "-m", "wheelchaird.cli", "--config", str(_config(tmp_path, links, sock))],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        _until("the daemon's boards", lambda: _board_health(sock, "cb405") == "ok" and _board_health(sock, "pic") == "ok")
        assert send_request(str(sock), {"cmd": "pose", "x": 0.0, "y": 0.0, "theta": 0.0})["ok"]
        assert send_request(str(sock), {"cmd": "goto", "x": 5.0, "y": 0.0})["ok"]
        fault = _until("the fault", lambda: (s := _status(sock)) and s.get("mode") == "fault" and s)
        assert "pic" in str(fault["reason"]), fault
        _until("the pic lost", lambda: _board_health(sock, "pic") == "lost")
        assert _board_health(sock, "cb405") == "ok"
        daemon.send_signal(signal.SIGTERM)
        _, err = daemon.communicate(timeout=30)
        assert daemon.returncode == 0 and "Traceback" not in err, err[-3000:]
        with BoardLink(str(links[0]), parity="N", clock=MonotonicClock(), timeout_s=0.5, name="cb405") as link:
            holding = Cb405Client(link).read_holding()
        assert holding["MODE"] == Mode.STOP and (holding["CMD_LEFT"], holding["CMD_RIGHT"]) == (0, 0)
    finally:
        for proc in (daemon, serve):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(10)
