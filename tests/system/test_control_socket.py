"""The control socket in front of a running daemon: good requests act, bad ones get errors, the cycle goes on."""

from __future__ import annotations

import json
import os
import socket
import stat
import threading
from pathlib import Path

from firmware_protocol.registers import Mode
from tests.system.harness import bench_scenario, start
from wheelchaird.control import ControlServer, ControlSettings
from wheelchaird.ctl import format_status


def _client(path: Path) -> tuple[socket.socket, object]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(10.0)
    sock.connect(os.fspath(path))
    return sock, sock.makefile("rb")


def _ask(sock: socket.socket, reader: object, line: str) -> dict:
    sock.sendall(line.encode() + b"\n")
    return json.loads(reader.readline())  # type: ignore[attr-defined]


def test_requests_through_the_socket_while_the_cycle_runs(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path, time_limit=100000.0), goto=False)
    daemon = run.daemon
    path = tmp_path / "ctl.sock"
    server = ControlServer(ControlSettings(socket=str(path)), daemon.handle)
    server.start()
    done = threading.Event()
    records = []

    def loop() -> None:
        daemon.run(until=lambda r: records.append(r) is None and (done.is_set() or len(records) > 5000))

    thread = threading.Thread(target=loop)
    thread.start()
    try:
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o660
        sock, reader = _client(path)
        status = _ask(sock, reader, '{"cmd": "status"}')
        assert status["ok"] and status["mode"] == "idle" and "cb405" in status["boards"]
        bad = _ask(sock, reader, "this is not json")
        assert not bad["ok"] and "malformed JSON" in bad["error"]
        bad = _ask(sock, reader, '{"cmd": "goto", "x": "far", "y": 0}')
        assert not bad["ok"] and "x" in bad["error"]
        bad = _ask(sock, reader, '{"cmd": "fly"}')
        assert not bad["ok"] and "unknown cmd" in bad["error"]
        refused = _ask(sock, reader, '{"cmd": "goto", "x": 50.0, "y": 0.0}')
        assert not refused["ok"] and "outside the map" in refused["error"]
        assert daemon.modes.mode == "idle"
        ok = _ask(sock, reader, '{"cmd": "goto", "x": 2.0, "y": 0.5}')
        assert ok["ok"] and ok["mode"] == "seek", ok
        stopped = _ask(sock, reader, '{"cmd": "stop"}')
        assert stopped["ok"] and stopped["mode"] == "stopped"
        assert run.emulator.cb405.mode == Mode.STOP
        status = _ask(sock, reader, '{"cmd": "status"}')
        assert status["mode"] == "stopped" and status["goal"] == [2.0, 0.5]
        assert status["localisation"] == "sure"
        # wheelchairctl's reading of the daemon's own reply: both boards answer
        text = format_status(status)
        assert "board     cb405: ok" in text and "board     pic: ok" in text, text
        assert "LOST" not in text
        sock.close()
    finally:
        done.set()
        thread.join(30)
        server.close()
        run.finish()
    assert not thread.is_alive()
    assert records and records[-1].mode == "stopped"
