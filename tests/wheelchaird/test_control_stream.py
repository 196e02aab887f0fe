"""The control socket's status stream: subscribe, one line per published frame, slow readers skip frames."""

from __future__ import annotations

import json
import os
import socket
from pathlib import Path
from typing import Any

from wheelchaird.control import ControlServer, ControlSettings


def _handler(request: Any) -> dict[str, Any]:
    if request.cmd == "map":
        return {"walls": [[[0.0, 0.0], [1.0, 0.0]]]}
    return {"mode": "idle"}


def _connect(path: Path) -> tuple[socket.socket, Any]:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(5.0)
    sock.connect(os.fspath(path))
    return sock, sock.makefile("rb")


def test_a_subscriber_gets_the_latest_frame_then_one_line_per_frame(tmp_path: Path) -> None:
    path = tmp_path / "c.sock"
    with ControlServer(ControlSettings(socket=str(path)), _handler) as server:
        server.publish({"ok": True, "k": 0, "mode": "idle"})
        sock, reader = _connect(path)
        sock.sendall(b'{"cmd": "subscribe"}\n')
        assert json.loads(reader.readline()) == {"ok": True, "subscribed": True}
        first = json.loads(reader.readline())
        assert first["stream"] == "status" and first["k"] == 0
        for k in range(1, 4):
            server.publish({"ok": True, "k": k, "mode": "seek", "pose": [k, 0.0, float("nan")]})
            line = json.loads(reader.readline())
            assert line["k"] == k and line["stream"] == "status"
            assert line["pose"] == [k, 0.0, None]  # non-finite numbers as null, as in replies
        # requests still work on a subscribed connection; their replies carry no stream key
        sock.sendall(b'{"cmd": "map"}\n')
        while True:
            reply = json.loads(reader.readline())
            if "stream" not in reply:
                break
        assert reply["ok"] and reply["walls"] == [[[0.0, 0.0], [1.0, 0.0]]]
        # a plain client (not subscribed) gets no stream lines
        other, other_reader = _connect(path)
        server.publish({"ok": True, "k": 9})
        assert json.loads(reader.readline())["k"] == 9
        other.sendall(b'{"cmd": "status"}\n')
        assert json.loads(other_reader.readline()) == {"ok": True, "mode": "idle"}
        other.close()
        sock.close()


def test_a_subscriber_that_does_not_read_skips_frames_and_the_publisher_never_waits(tmp_path: Path) -> None:
    path = tmp_path / "c.sock"
    with ControlServer(ControlSettings(socket=str(path)), _handler) as server:
        slow, _ = _connect(path)
        slow.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        slow.sendall(b'{"cmd": "subscribe"}\n')
        fast, fast_reader = _connect(path)
        fast.sendall(b'{"cmd": "subscribe"}\n')
        assert json.loads(fast_reader.readline())["subscribed"]
        big = "x" * 4000
        n = 400  # 1.6 MB in all: far more than the socket buffers and the backlog bound
        for k in range(n):
            server.publish({"ok": True, "k": k, "pad": big})
            # the fast reader keeps up and sees every frame, in order
            assert json.loads(fast_reader.readline())["k"] == k
        assert server.frames_dropped > 0
        # the slow one was not dropped: it reads, and gets whole lines, then the newest frames
        slow.settimeout(0.5)
        data = b""
        try:  # read what was queued for it, to the end of its backlog
            while True:
                data += slow.recv(65536)
        except TimeoutError:
            pass
        lines = [json.loads(line) for line in data.splitlines()]  # whole lines only
        assert lines[0]["subscribed"]
        seen = [line["k"] for line in lines[1:]]
        assert seen == sorted(seen) and len(set(seen)) == len(seen) and 0 < len(seen) < n
        slow.settimeout(5.0)
        server.publish({"ok": True, "k": n})  # caught up: it gets the next frame again
        assert json.loads(slow.makefile("rb").readline())["k"] == n
        slow.close()
        fast.close()


def test_publish_after_close_is_harmless(tmp_path: Path) -> None:
    server = ControlServer(ControlSettings(socket=str(tmp_path / "c.sock")), _handler)
    server.start()
    server.close()
    server.publish({"ok": True, "k": 1})  # the cycle may publish while the server is going away
    assert not server.alive
