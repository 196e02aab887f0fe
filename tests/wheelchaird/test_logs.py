"""Logging: JSON lines off a terminal (with journal priorities when on the journal), console on one."""

from __future__ import annotations

import io
import json
import os
import pty
from collections.abc import Iterator
from pathlib import Path

import pytest
import structlog

from wheelchaird.logs import configure_logging, get_logger


@pytest.fixture(autouse=True)
def _restore_structlog() -> Iterator[None]:
    yield
    structlog.reset_defaults()


def test_json_lines_when_not_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("JOURNAL_STREAM", raising=False)
    stream = io.StringIO()
    configure_logging("info", stream)
    log = get_logger("wheelchaird.test")
    log.info("mode_changed", old="idle", new="seek", reason="goto")
    log.debug("too_chatty")
    log.warning("board_lost", board="pic", failures_in_a_row=3)
    lines = [json.loads(line) for line in stream.getvalue().splitlines()]
    assert [line["event"] for line in lines] == ["mode_changed", "board_lost"]
    assert lines[0]["new"] == "seek" and lines[0]["level"] == "info"
    assert lines[0]["module"] == "wheelchaird.test"
    assert lines[1]["level"] == "warning" and lines[1]["failures_in_a_row"] == 3
    assert lines[0]["timestamp"].endswith("Z")


def test_exceptions_are_structured_in_json() -> None:
    stream = io.StringIO()
    configure_logging("info", stream, json=True)
    try:
        1 / 0
    except ZeroDivisionError:
        structlog.get_logger().exception("control_handler_error", cmd="status")
    line = json.loads(stream.getvalue())
    assert line["level"] == "error"
    assert "ZeroDivisionError" in json.dumps(line["exception"])


def test_debug_level_lets_debug_through() -> None:
    stream = io.StringIO()
    configure_logging("debug", stream, json=True)
    structlog.get_logger().debug("control_request", cmd="status")
    assert json.loads(stream.getvalue())["event"] == "control_request"


def test_unknown_level_is_refused() -> None:
    with pytest.raises(ValueError, match="log level 'loud'"):
        configure_logging("loud", io.StringIO())


def test_console_output_on_a_terminal() -> None:
    master, slave = pty.openpty()
    try:
        with os.fdopen(slave, "w", closefd=False) as terminal:
            configure_logging("info", terminal)
            structlog.get_logger().info("ready", period_s=1.0)
            terminal.flush()
        text = os.read(master, 65536).decode(errors="replace")
    finally:
        os.close(master)
        os.close(slave)
    assert "ready" in text and "period_s" in text
    with pytest.raises(json.JSONDecodeError):
        json.loads(text.strip())


def test_journal_stream_gets_syslog_priority_prefixes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "journal"
    with open(path, "w") as stream:
        info = os.fstat(stream.fileno())
        monkeypatch.setenv("JOURNAL_STREAM", f"{info.st_dev}:{info.st_ino}")
        configure_logging("info", stream)
        log = structlog.get_logger()
        log.info("ready")
        log.warning("cycle_overrun", k=3)
        log.error("fault", reason="pic silent")
    lines = path.read_text().splitlines()
    assert [line[:3] for line in lines] == ["<6>", "<4>", "<3>"]
    assert json.loads(lines[2][3:])["reason"] == "pic silent"


def test_another_stream_named_in_journal_stream_is_not_prefixed(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("JOURNAL_STREAM", "1:2")
    stream = io.StringIO()
    configure_logging("info", stream)
    structlog.get_logger().info("ready")
    assert json.loads(stream.getvalue())["event"] == "ready"
