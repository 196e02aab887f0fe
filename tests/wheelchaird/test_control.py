"""The control socket: a real Unix socket, every request kind, bad input, many clients."""

from __future__ import annotations

import json
import os
import socket
import time
import stat
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from wheelchaird.control import (
    COMMANDS,
    ControlError,
    ControlServer,
    ControlSettings,
    GotoRequest,
    PoseRequest,
    Refused,
    RequestError,
    StatusRequest,
    parse_request,
)


class Recorder:
    """A small thread-safe handler: remembers requests, refuses far goals, can be made to fail."""

    def __init__(self) -> None:
        self.requests: list[Any] = []
        self.lock = threading.Lock()

    def __call__(self, request: Any) -> dict[str, Any]:
        with self.lock:
            self.requests.append(request)
        if request.cmd == "goto" and abs(request.x) > 10:
            raise Refused(f"goal ({request.x}, {request.y}) is outside the map")
        if request.cmd == "manual" and getattr(self, "explode", False):
            raise ZeroDivisionError("boom")
        if request.cmd == "status":
            return {"mode": "idle", "pose": [0.0, 0.0, 0.0], "nan": float("nan")}
        return {"cmd": request.cmd}


@pytest.fixture
def sock_path(tmp_path: Path) -> str:
    return str(tmp_path / "control.sock")


@pytest.fixture
def handler() -> Recorder:
    return Recorder()


@pytest.fixture
def server(sock_path: str, handler: Recorder) -> Iterator[ControlServer]:
    srv = ControlServer(ControlSettings(socket=sock_path, max_clients=4), handler)
    srv.start()
    yield srv
    srv.close()


class Client:
    def __init__(self, path: str) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(10)
        self.sock.connect(path)
        self.buffer = b""

    def send(self, data: bytes) -> None:
        self.sock.sendall(data)

    def reply(self) -> dict[str, Any] | None:
        while b"\n" not in self.buffer:
            chunk = self.sock.recv(65536)
            if not chunk:
                return None
            self.buffer += chunk
        line, self.buffer = self.buffer.split(b"\n", 1)
        return json.loads(line)

    def ask(self, request: dict[str, Any] | bytes) -> dict[str, Any] | None:
        data = request if isinstance(request, bytes) else json.dumps(request).encode()
        self.send(data + b"\n")
        return self.reply()

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def client(server: ControlServer, sock_path: str) -> Iterator[Client]:
    c = Client(sock_path)
    yield c
    c.close()


# ---- parsing --------------------------------------------------------------------------


def test_parse_every_request_kind() -> None:
    assert parse_request(b'{"cmd": "status"}') == StatusRequest(cmd="status")
    assert parse_request(b'{"cmd": "pose", "x": -6, "y": -5.0, "theta": 3.14}') == PoseRequest(
        cmd="pose", x=-6.0, y=-5.0, theta=3.14
    )
    assert parse_request(b'{"cmd": "pose", "x": 1, "y": 2, "theta": 0, "sd_xy": 0.5, "sd_theta": 0.2}') == PoseRequest(
        cmd="pose", x=1.0, y=2.0, theta=0.0, sd_xy=0.5, sd_theta=0.2
    )
    assert parse_request('{"cmd": "goto", "x": 2.0, "y": 0}') == GotoRequest(cmd="goto", x=2.0, y=0.0)
    for cmd in ("stop", "manual", "resume"):
        assert parse_request(json.dumps({"cmd": cmd}).encode()).cmd == cmd
    assert parse_request(b'{"cmd": "map"}').cmd == "map"
    assert parse_request(b'{"cmd": "subscribe"}').cmd == "subscribe"
    assert COMMANDS == ("status", "pose", "goto", "stop", "manual", "resume", "map", "subscribe")


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        (b"{", "malformed JSON"),
        (b"\xff\xfe", "malformed JSON"),
        (b'"status"', "JSON object"),
        (b'{"x": 1}', "missing 'cmd'"),
        (b'{"cmd": "fly"}', "unknown cmd 'fly'"),
        (b'{"cmd": "goto", "x": 1}', "goto: field 'y': field required"),
        (b'{"cmd": "goto", "x": "1", "y": 0}', "field 'x': input should be a valid number"),
        (b'{"cmd": "goto", "x": true, "y": 0}', "field 'x'"),
        (b'{"cmd": "goto", "x": NaN, "y": 0}', "finite"),
        (b'{"cmd": "pose", "x": 0, "y": 0, "theta": Infinity}', "field 'theta': input should be a finite"),
        (b'{"cmd": "goto", "x": 1e999, "y": 0}', "finite"),
        (b'{"cmd": "stop", "force": true}', "stop: field 'force': extra inputs are not permitted"),
        (b'{"cmd": "pose", "x": 0, "y": 0, "theta": 0, "sd_xy": 0}', "field 'sd_xy': input should be greater than 0"),
        (b'{"cmd": "pose", "x": 0, "y": 0, "theta": 0, "sd_xy": NaN}', "field 'sd_xy'"),
        (b'{"cmd": "pose", "x": 0, "y": 0, "theta": 0, "sd_xy": 50}', "field 'sd_xy': input should be less than"),
        (b'{"cmd": "pose", "x": 0, "y": 0, "theta": 0, "sd_theta": -1}', "field 'sd_theta'"),
        (b'{"cmd": "pose", "x": 0, "y": 0, "theta": 0, "sd_theta": 7}', "field 'sd_theta'"),
    ],
)
def test_parse_errors_say_what_is_wrong(line: bytes, problem: str) -> None:
    with pytest.raises(RequestError) as err:
        parse_request(line)
    assert problem in str(err.value)
    assert isinstance(err.value, ValueError)


def test_settings_are_validated() -> None:
    assert ControlSettings().socket == "/run/wheelchaird/control.sock"
    assert ControlSettings().mode == 0o660
    with pytest.raises(ValidationError, match="mode"):
        ControlSettings(mode=0o1777)
    with pytest.raises(ValidationError, match="sock"):
        ControlSettings.model_validate({"sock": "/tmp/x"})


# ---- the server -----------------------------------------------------------------------


def test_socket_file_has_mode_0660(server: ControlServer, sock_path: str) -> None:
    info = os.stat(sock_path)
    assert stat.S_ISSOCK(info.st_mode)
    assert stat.S_IMODE(info.st_mode) == 0o660


def test_socket_mode_comes_from_settings(tmp_path: Path, handler: Recorder) -> None:
    path = str(tmp_path / "c.sock")
    with ControlServer(ControlSettings(socket=path, mode=0o600), handler):
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o600


def test_every_request_kind_reaches_the_handler(client: Client, handler: Recorder) -> None:
    assert client.ask({"cmd": "status"}) == {"ok": True, "mode": "idle", "pose": [0.0, 0.0, 0.0], "nan": None}
    assert client.ask({"cmd": "pose", "x": 1.0, "y": 2.0, "theta": 0.5}) == {"ok": True, "cmd": "pose"}
    assert client.ask({"cmd": "goto", "x": 2.0, "y": 0.0}) == {"ok": True, "cmd": "goto"}
    for cmd in ("stop", "manual", "resume"):
        assert client.ask({"cmd": cmd}) == {"ok": True, "cmd": cmd}
    assert client.ask({"cmd": "map"}) == {"ok": True, "cmd": "map"}
    # subscribe is the server's own (it streams), the handler never sees it
    assert client.ask({"cmd": "subscribe"}) == {"ok": True, "subscribed": True}
    assert [r.cmd for r in handler.requests] == [c for c in COMMANDS if c != "subscribe"]
    assert handler.requests[1] == PoseRequest(cmd="pose", x=1.0, y=2.0, theta=0.5)


def test_a_refused_request_gets_its_reason(client: Client) -> None:
    reply = client.ask({"cmd": "goto", "x": 50.0, "y": 0.0})
    assert reply == {"ok": False, "error": "goal (50.0, 0.0) is outside the map"}


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        (b"garbage", "malformed JSON"),
        (b'{"cmd": "warp"}', "unknown cmd"),
        (b'{"cmd": "goto", "x": NaN, "y": 0}', "finite"),
        (b'{"cmd": "status", "verbose": 1}', "extra"),
        (b"[]", "JSON object"),
    ],
)
def test_malformed_input_gets_an_error_and_the_connection_keeps_working(
    client: Client, handler: Recorder, line: bytes, problem: str
) -> None:
    reply = client.ask(line)
    assert reply is not None and reply["ok"] is False and problem in reply["error"]
    assert handler.requests == []  # nothing bad reached the daemon
    assert client.ask({"cmd": "stop"}) == {"ok": True, "cmd": "stop"}


def test_a_handler_exception_is_an_error_reply(client: Client, handler: Recorder) -> None:
    handler.explode = True  # type: ignore[attr-defined]
    reply = client.ask({"cmd": "manual"})
    assert reply is not None and reply["ok"] is False
    assert "ZeroDivisionError" in reply["error"] and "manual" in reply["error"]
    assert client.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]


def test_a_handler_may_answer_ok_false_itself(sock_path: str) -> None:
    def handler(request: Any) -> dict[str, Any]:
        return {"ok": False, "error": "joystick not centred"}

    with ControlServer(ControlSettings(socket=sock_path), handler):
        c = Client(sock_path)
        assert c.ask({"cmd": "resume"}) == {"ok": False, "error": "joystick not centred"}
        c.close()


def test_several_requests_in_one_write_and_one_request_in_pieces(client: Client) -> None:
    client.send(b'{"cmd": "stop"}\n\n{"cmd": "resume"}\n{"cmd": "sta')
    assert client.reply() == {"ok": True, "cmd": "stop"}
    assert client.reply() == {"ok": True, "cmd": "resume"}
    for piece in (b'tus"', b"}", b"\n"):
        client.send(piece)
    assert client.reply()["mode"] == "idle"  # type: ignore[index]


def test_a_last_line_without_newline_is_answered_on_half_close(server: ControlServer, sock_path: str) -> None:
    c = Client(sock_path)
    c.send(b'{"cmd": "stop"}')
    c.sock.shutdown(socket.SHUT_WR)  # like `printf ... | nc -U`
    assert c.reply() == {"ok": True, "cmd": "stop"}
    assert c.reply() is None  # and then the server closes
    c.close()


def test_an_over_long_line_gets_an_error_and_the_connection_is_dropped(
    server: ControlServer, sock_path: str, handler: Recorder
) -> None:
    c = Client(sock_path)
    c.send(b'{"cmd": "goto", "x": 1, "y": 2, "pad": "' + b"x" * 10000)
    reply = c.reply()
    assert reply is not None and reply["ok"] is False and "longer than 4096 bytes" in reply["error"]
    assert c.reply() is None
    c.close()
    also_long = Client(sock_path)  # a long line arriving whole, newline included
    assert also_long.ask(b" " * 5000 + b'{"cmd": "stop"}')["ok"] is False  # type: ignore[index]
    also_long.close()
    fresh = Client(sock_path)
    assert fresh.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
    fresh.close()
    assert handler.requests == [StatusRequest(cmd="status")]


def test_concurrent_clients_each_get_their_own_replies(server: ControlServer, sock_path: str) -> None:
    failures: list[str] = []

    def worker(n: int) -> None:
        try:
            c = Client(sock_path)
            for i in range(50):
                x = float(n * 1000 + i)
                reply = c.ask({"cmd": "goto", "x": x / 1000, "y": 0.0})
                if reply != {"ok": True, "cmd": "goto"}:
                    failures.append(f"client {n}: {reply}")
            c.close()
        except Exception as err:  # noqa: BLE001 - reported below
            failures.append(f"client {n}: {err!r}")

    threads = [threading.Thread(target=worker, args=(n,)) for n in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert failures == []
    assert server.requests_served == 200


def test_the_number_of_clients_is_bounded(server: ControlServer, sock_path: str) -> None:
    clients = [Client(sock_path) for _ in range(4)]
    for c in clients:
        assert c.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
    kept = Client(sock_path)  # the one slot kept beyond max_clients for a quick request
    extra = Client(sock_path)
    reply = extra.reply()
    assert reply is not None and reply["ok"] is False and "too many clients" in reply["error"]
    assert extra.reply() is None
    extra.close()
    kept.close()
    clients.pop().close()
    # a place is free again (the server notices the close before the next accept)
    # under load the server thread may take a while; a refused try may also see the
    # connection closed under it, so retry for up to 10 s
    deadline = time.monotonic() + 10.0
    while True:
        again = Client(sock_path)
        try:
            reply = again.ask({"cmd": "status"})
        except OSError:
            reply = None
        finally:
            again.close()
        if (reply is not None and reply.get("ok")) or time.monotonic() > deadline:
            break
        time.sleep(0.01)
    assert reply is not None and reply["ok"] is True
    for c in clients:
        c.close()


def test_a_client_vanishing_mid_request_does_not_disturb_the_others(
    server: ControlServer, sock_path: str
) -> None:
    rude = Client(sock_path)
    rude.send(b'{"cmd": "go')
    rude.close()
    polite = Client(sock_path)
    assert polite.ask({"cmd": "stop"}) == {"ok": True, "cmd": "stop"}
    polite.close()
    assert server.alive


def test_close_removes_the_socket_and_is_idempotent(sock_path: str, handler: Recorder) -> None:
    srv = ControlServer(ControlSettings(socket=sock_path), handler)
    srv.start()
    srv.start()  # idempotent too
    c = Client(sock_path)
    assert c.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
    srv.close()
    assert not os.path.exists(sock_path)
    assert c.reply() is None  # connections are closed too
    c.close()
    srv.close()
    assert not srv.alive
    with pytest.raises(RuntimeError):
        srv.start()


def test_a_stale_socket_is_replaced(sock_path: str, handler: Recorder) -> None:
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(sock_path)
    stale.close()  # the file stays, nobody listens: a crashed run's leftover
    with ControlServer(ControlSettings(socket=sock_path), handler):
        c = Client(sock_path)
        assert c.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
        c.close()


def test_a_live_socket_is_not_stolen(server: ControlServer, sock_path: str, handler: Recorder) -> None:
    with pytest.raises(ControlError, match="another wheelchaird"):
        ControlServer(ControlSettings(socket=sock_path), handler).start()
    c = Client(sock_path)  # the first server is untouched
    assert c.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
    c.close()


def test_a_regular_file_at_the_path_is_not_deleted(tmp_path: Path, handler: Recorder) -> None:
    path = tmp_path / "control.sock"
    path.write_text("precious")
    with pytest.raises(ControlError, match="not a socket"):
        ControlServer(ControlSettings(socket=str(path)), handler).start()
    assert path.read_text() == "precious"


def test_bad_paths_give_clear_errors(tmp_path: Path, handler: Recorder) -> None:
    with pytest.raises(ControlError, match="does not exist"):
        ControlServer(ControlSettings(socket=str(tmp_path / "no" / "c.sock")), handler).start()
    with pytest.raises(ControlError, match="too long"):
        ControlServer(ControlSettings(socket=str(tmp_path / ("x" * 120))), handler).start()


def test_commands_are_logged_with_who_sent_them(client: Client) -> None:
    import io

    import structlog

    from wheelchaird.logs import configure_logging

    stream = io.StringIO()
    configure_logging("info", stream, json=True)
    try:
        assert client.ask({"cmd": "goto", "x": 1.0, "y": 2.0})["ok"] is True  # type: ignore[index]
        assert client.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]  # debug: not logged
        assert client.ask(b"junk")["ok"] is False  # type: ignore[index]
    finally:
        structlog.reset_defaults()
    events = [json.loads(line) for line in stream.getvalue().splitlines()]
    assert [e["event"] for e in events] == ["control_request", "control_bad_request"]
    assert events[0]["request"] == {"cmd": "goto", "x": 1.0, "y": 2.0}
    assert events[0]["peer"]["uid"] == os.getuid() and events[0]["peer"]["pid"] == os.getpid()


# ---- idle clients, the wheelchairctl slot, sane numbers (issue 12 items 4, 5) -----------


class SteppedClock:
    """A clock the test moves by hand: idleness without waiting for it."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)


def _wait_for(predicate: Any, limit_s: float = 10.0) -> bool:
    deadline = time.monotonic() + limit_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def test_an_idle_client_is_closed_and_a_busy_or_subscribed_one_is_not(sock_path: str, handler: Recorder) -> None:
    clock = SteppedClock()
    with ControlServer(ControlSettings(socket=sock_path, max_clients=8, idle_timeout_s=5.0), handler, clock) as srv:
        idle, busy, stream = Client(sock_path), Client(sock_path), Client(sock_path)
        assert idle.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
        assert stream.ask({"cmd": "subscribe"}) == {"ok": True, "subscribed": True}
        assert _wait_for(lambda: len(srv._clients) == 3)
        clock.t = 4.0
        assert busy.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
        clock.t = 5.5  # idle and stream 5.5 s since their last request, busy 1.5 s
        reply = idle.reply()
        assert reply is not None and reply["ok"] is False and "idle for more than 5 s" in reply["error"]
        assert idle.reply() is None  # and closed
        assert srv.idle_closed == 1
        assert busy.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
        assert stream.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
        for c in (idle, busy, stream):
            c.close()


def test_idle_clients_do_not_lock_the_caregiver_out(sock_path: str, handler: Recorder) -> None:
    clock = SteppedClock()
    with ControlServer(ControlSettings(socket=sock_path, max_clients=2, idle_timeout_s=5.0), handler, clock):
        squatters = [Client(sock_path), Client(sock_path)]
        for s in squatters:
            assert s.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
        squatters.append(Client(sock_path))  # the slot kept for a quick request, held too
        locked_out = Client(sock_path).reply()
        assert locked_out is not None and "too many clients" in locked_out["error"]
        clock.t = 6.0
        for s in squatters:  # the server closes them within a second of their going idle
            assert s.reply()["ok"] is False  # type: ignore[index]
            assert s.reply() is None
        late = Client(sock_path)
        assert late.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
        late.close()


def test_one_slot_is_kept_for_wheelchairctl(sock_path: str, handler: Recorder, tmp_path: Path) -> None:
    import subprocess
    import sys

    with ControlServer(ControlSettings(socket=sock_path, max_clients=2, idle_timeout_s=600.0), handler):
        squatters = [Client(sock_path), Client(sock_path)]
        for s in squatters:
            assert s.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
        squatter = Client(sock_path)  # takes the kept slot and sends nothing: closed within a second or so
        assert squatter.reply() == {"ok": False, "error": "idle for more than 1 s; closing the connection"}
        assert squatter.reply() is None
        ctl = Path(sys.executable).with_name("wheelchairctl")
        done = subprocess.run(
            [str(ctl), "--socket", sock_path, "--json", "status"], capture_output=True, text=True, timeout=60
        )
        assert done.returncode == 0, done.stderr
        assert json.loads(done.stdout)["ok"] is True
        quick = Client(sock_path)  # one request in the kept slot, then it is closed
        assert quick.ask({"cmd": "status"})["ok"] is True  # type: ignore[index]
        assert quick.reply() is None
        crowd = Client(sock_path), Client(sock_path)  # the kept slot is one: the next is refused
        refused = crowd[1].reply()
        assert refused is not None and "too many clients" in refused["error"]
        for c in (*squatters, *crowd, squatter, quick):
            c.close()


@pytest.mark.parametrize(
    ("request_", "field_", "why"),
    [
        ({"cmd": "pose", "x": 1.0, "y": 1.0, "theta": 1e300}, "theta", "out of range"),
        ({"cmd": "pose", "x": 1.0, "y": 1.0, "theta": -7.0}, "theta", "at most one turn"),
        ({"cmd": "pose", "x": 1e6, "y": 1.0, "theta": 0.0}, "x", "out of range"),
        ({"cmd": "goto", "x": 0.0, "y": -5e4}, "y", "at most 1000 m"),
    ],
)
def test_numbers_out_of_physical_range_are_refused_with_a_reason(
    client: Client, handler: Recorder, request_: dict[str, Any], field_: str, why: str
) -> None:
    reply = client.ask(request_)
    assert reply is not None and reply["ok"] is False
    assert f"field {field_!r}" in reply["error"] and why in reply["error"], reply
    assert handler.requests == []  # never reached the daemon
    assert client.ask({"cmd": "pose", "x": 999.0, "y": -999.0, "theta": -6.28})["ok"] is True  # type: ignore[index]
