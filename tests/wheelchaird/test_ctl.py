"""wheelchairctl against a real ControlServer on a Unix socket."""

from __future__ import annotations

import io
import json
import math
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from wheelchaird import ctl
from wheelchaird.control import ControlServer, ControlSettings, Refused

ROOT = Path(__file__).resolve().parents[2]

STATUS = {
    "mode": "seek",
    "reason": None,
    "t": 12.0,
    "k": 12,
    "pose": [-6.0, -5.0, math.pi],
    "cov": [[0.0004, 0.0, 0.0], [0.0, 0.0009, 0.0], [0.0, 0.0, 0.0001]],
    "goal": [2.0, 0.0],
    "distance_to_goal": 9.43,
    # the daemon's shape (wheelchaird.link BoardLink.summary plus failures_in_a_row); a made-up
    # {"ok": ...} shape here once hid that wheelchairctl showed every board as LOST
    "boards": {"cb405": {"name": "cb405", "url": "sim://cb405", "health": "ok", "failures_in_a_row": 0},
               "pic": {"name": "pic", "url": "sim://pic", "health": "lost", "failures_in_a_row": 5}},
}


class Daemonish:
    """The handler: remembers what it was asked, answers status like the daemon does."""

    def __init__(self) -> None:
        self.requests: list[Any] = []

    def __call__(self, request: Any) -> dict[str, Any]:
        self.requests.append(request)
        if request.cmd == "status":
            return dict(STATUS)
        if request.cmd == "goto" and request.x > 100:
            raise Refused("goal is outside the map")
        return {}


@pytest.fixture
def daemon(tmp_path: Path) -> Iterator[tuple[str, Daemonish]]:
    path = str(tmp_path / "control.sock")
    handler = Daemonish()
    with ControlServer(ControlSettings(socket=path), handler):
        yield path, handler


def run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    code = ctl.main(argv, stdout=out, stderr=err)
    return code, out.getvalue(), err.getvalue()


def test_status_shows_mode_pose_sigmas_goal_and_boards(daemon: tuple[str, Daemonish]) -> None:
    path, _ = daemon
    code, out, err = run(["status", "--socket", path])
    assert code == 0, err
    assert "mode      seek" in out
    assert "x=-6.000 m" in out and "y=-5.000 m" in out and "180.0°" in out
    assert "σx=0.020 m" in out and "σy=0.030 m" in out and f"σθ={math.degrees(0.01):.2f}°" in out
    assert "goal      x=2.000 m  y=0.000 m  (9.43 m to go)" in out
    assert "cb405: ok" in out and "pic: LOST" in out and "failures_in_a_row=5" in out
    assert "t " in out and "12.0" in out  # fields not laid out specially still show


def test_status_json_prints_the_reply(daemon: tuple[str, Daemonish]) -> None:
    path, _ = daemon
    for argv in (["--json", "--socket", path, "status"], ["status", "--socket", path, "--json"]):
        code, out, _ = run(argv)
        assert code == 0
        assert json.loads(out) == {"ok": True, **STATUS}


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["pose", "-6", "-5", "3.14"], {"cmd": "pose", "x": -6.0, "y": -5.0, "theta": 3.14, "sd_xy": None,
                                        "sd_theta": None}),
        (["pose", "1", "2", "90deg"], {"cmd": "pose", "x": 1.0, "y": 2.0, "theta": math.pi / 2, "sd_xy": None,
                                       "sd_theta": None}),
        (["pose", "1", "2", "0", "--sd-xy", "0.5", "--sd-theta", "10deg"],
         {"cmd": "pose", "x": 1.0, "y": 2.0, "theta": 0.0, "sd_xy": 0.5, "sd_theta": math.radians(10)}),
        (["goto", "2", "-0.5"], {"cmd": "goto", "x": 2.0, "y": -0.5}),
        (["stop"], {"cmd": "stop"}),
        (["manual"], {"cmd": "manual"}),
        (["resume"], {"cmd": "resume"}),
    ],
)
def test_commands_send_the_right_request(
    daemon: tuple[str, Daemonish], argv: list[str], expected: dict[str, Any]
) -> None:
    path, handler = daemon
    code, out, err = run([*argv, "--socket", path])
    assert code == 0, err
    assert out.strip() == "ok"
    assert handler.requests[-1].model_dump() == {
        k: pytest.approx(v) if isinstance(v, float) else v for k, v in expected.items()
    }


@pytest.mark.parametrize("argv", [["pose", "1", "2", "0", "--sd-xy", "0"], ["pose", "1", "2", "0", "--sd-xy", "nan"],
                                  ["pose", "1", "2", "0", "--sd-theta", "-0.1"], ["pose", "1", "2", "0", "--sd-theta", "4"]])
def test_a_pose_uncertainty_that_is_not_positive_and_finite_is_a_usage_error(
        argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        run([*argv, "--socket", "/nonexistent"])
    assert exit_.value.code == 2 and "--sd-" in capsys.readouterr().err


def test_status_shows_the_learnt_calibration() -> None:
    text = ctl.format_status({"ok": True, "mode": "seek", "method": "pf", "calibration": {
        "left": 1.031, "right": 0.978, "track": 1.004, "sd_left": 0.004, "sd_right": 0.005, "sd_track": 0.02,
        "state": "learning"}})
    assert "calib     left ×1.0310 ±0.0040  right ×0.9780 ±0.0050  track ×1.0040 ±0.0200  (learning)" in text
    assert "method    pf" in text


def test_a_refusal_is_reported_and_exits_1(daemon: tuple[str, Daemonish]) -> None:
    path, _ = daemon
    code, out, err = run(["goto", "500", "0", "--socket", path])
    assert code == 1
    assert "goto refused: goal is outside the map" in err


def test_no_daemon_is_a_clear_error_and_exit_1(tmp_path: Path) -> None:
    code, _, err = run(["status", "--socket", str(tmp_path / "absent.sock")])
    assert code == 1
    assert "no control socket" in err and "is wheelchaird running?" in err
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(tmp_path / "stale.sock"))
    stale.close()
    code, _, err = run(["stop", "--socket", str(tmp_path / "stale.sock")])
    assert code == 1 and "nothing listening" in err


def test_a_daemon_that_does_not_answer_times_out(tmp_path: Path) -> None:
    path = str(tmp_path / "mute.sock")
    mute = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    mute.bind(path)
    mute.listen(1)
    try:
        code, _, err = run(["status", "--socket", path, "--timeout", "0.2"])
    finally:
        mute.close()
    assert code == 1 and "no reply" in err


def test_a_garbled_reply_is_an_error(tmp_path: Path) -> None:
    path = str(tmp_path / "garble.sock")
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(path)
    listener.listen(1)

    def serve() -> None:
        conn, _ = listener.accept()
        conn.recv(1024)
        conn.sendall(b"hello\n")
        conn.close()

    thread = threading.Thread(target=serve)
    thread.start()
    code, _, err = run(["status", "--socket", path])
    thread.join(timeout=10)
    listener.close()
    assert code == 1 and "malformed reply" in err


@pytest.mark.parametrize("argv", [["pose", "1", "2"], ["goto", "x", "1"], ["goto", "nan", "1"], ["fly"], []])
def test_usage_errors_exit_2(argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        run(argv)
    assert exit_.value.code == 2


def test_socket_from_the_environment(daemon: tuple[str, Daemonish], monkeypatch: pytest.MonkeyPatch) -> None:
    path, handler = daemon
    monkeypatch.setenv("WHEELCHAIRD_SOCKET", path)
    code, _, _ = run(["stop"])
    assert code == 0 and handler.requests[-1].cmd == "stop"


def test_the_console_script_runs_as_a_program(daemon: tuple[str, Daemonish]) -> None:
    path, handler = daemon
    proc = subprocess.run(
        [sys.executable, "-m", "wheelchaird.ctl", "goto", "1.5", "2.5", "--socket", path],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert handler.requests[-1].model_dump() == {"cmd": "goto", "x": 1.5, "y": 2.5}


def test_status_with_nulls_and_missing_fields_still_prints() -> None:
    text = ctl.format_status(
        {"ok": True, "mode": "fault", "reason": "pic silent", "pose": [None, 1.0, None],
         "cov": [[None, 0, 0], [0, -1.0, 0], [0, 0, None]], "goal": None}
    )
    assert "mode      fault  (pic silent)" in text
    assert "x=? m" in text and "θ=? rad (?)" in text
    assert "σx=? m" in text and "σy=? m" in text and "σθ=?" in text
    assert "goal      none" in text
    assert ctl.format_status({"ok": True}) == "mode      ?"


def test_status_is_short_and_rounded_with_the_daemons_whole_reply() -> None:
    """The daemon's reply as it is (link summaries with every counter, warnings, raw floats)."""
    board = {"name": "cb405", "url": "/dev/wheelchair-cb405", "health": "degraded", "requests": 123456,
             "replies": 123400, "timeouts": 50, "crc_errors": 6, "mismatches": 0, "exceptions": 0,
             "retries": 56, "lost": 0, "consecutive_failures": 0, "failures_in_a_row": 0}
    text = ctl.format_status(
        {"ok": True, "mode": "seek", "reason": None, "goal": [2.0, 0.0], "warnings": [],
         "t": 5.887271739000084, "k": 5, "pose": [1.23456789, -0.000123, 0.5], "odom": [1.2345678, 0.0, 0.5],
         "cov": [[0.0004, 0, 0], [0, 0.0004, 0], [0, 0, 0.0001]], "distance_to_goal": 0.76543219,
         "boards": {"cb405": board, "pic": {**board, "name": "pic", "health": "ok", "timeouts": 0,
                                            "crc_errors": 0, "retries": 0}},
         "localisation": "sure", "overruns": 0, "stage_ms": {"poll": 12.345678, "plan": 0.1}}
    )
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 80, text
    assert "t         5.9 s  (cycle 5)" in lines
    assert "board     cb405: degraded (timeouts=50, crc_errors=6, retries=56)" in lines
    assert "board     pic: ok" in lines
    assert "stage_ms  poll=12.346, plan=0.1" in lines
    assert "warnings" not in text and "5.88727" not in text and "requests" not in text
    assert "localisation sure" in lines


def test_a_reader_that_leaves_early_is_no_traceback(daemon: tuple[str, Daemonish]) -> None:
    """`wheelchairctl status | head -1`: the pipe is closed before wheelchairctl writes."""
    import os

    path, _ = daemon
    read_end, write_end = os.pipe()
    os.close(read_end)  # `head` has read its line and gone
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "wheelchaird.ctl", "status", "--socket", path],
            stdout=write_end, stderr=subprocess.PIPE, text=True, cwd=ROOT, timeout=60,
        )
    finally:
        os.close(write_end)
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr
    assert proc.returncode == 0
