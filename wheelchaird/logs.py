"""Logging set-up: structlog events, JSON lines for journald, readable lines on a terminal.

`configure_logging()` once at start. Not on a terminal (under systemd, piped,
redirected) each event is one JSON object a line; when stderr is the journal
($JOURNAL_STREAM names it) each line also starts with a `<N>` syslog priority,
so `journalctl -p warning -u wheelchaird` filters by level (systemd's
SyslogLevelPrefix= is on by default). On a terminal: a readable console line.

Log events, not cycles: the per-cycle record is telemetry's job. The event
names the daemon uses (keep to these, add new ones here):

    daemon_starting      config=PATH                      before anything is opened
    config_invalid       file= field= problem=            then exit non-zero
    board_opened         board=cb405|pic port= baudrate=
    board_identified     board= board_id= fw_version=
    board_mismatch       board= expected= got=            start check failed
    ready                period_s= watchdog_s=            after the start checks (sd READY=1)
    mode_changed         old= new= reason=
    pose_set             x= y= theta=                     EKF reset by a `pose` request
    goal_set             x= y=
    goal_refused         x= y= reason=
    arrived              x= y= distance_m=
    manual_override      joystick=                        the joystick took over
    board_lost           board= failures_in_a_row= error=
    board_recovered      board=
    sonar_stale          board=pic age_s= sweep_seq=
    fault                reason=                          zero command, motion only on request
    cycle_overrun        k= late_s= overruns=             rate-limited by the daemon
    control_listening / control_request / control_bad_request / control_refused /
    control_handler_error / control_client_rejected / control_closed   (wheelchaird.control)
    telemetry_opened     path=
    telemetry_failed     path= error=                     disk trouble; the run goes on without it
    stopping             signal=                          SIGTERM/SIGINT (sd STOPPING=1)
    stopped              result=
"""

from __future__ import annotations

import logging
import os
import sys
from typing import Any, TextIO

import structlog

LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}
# syslog priorities for the journal's `<N>` line prefix
_PRIORITY = {"debug": 7, "info": 6, "warning": 4, "warn": 4, "error": 3, "exception": 3, "critical": 2}


def _is_journal(stream: TextIO) -> bool:
    """Whether `stream` is the journal stream systemd connected ($JOURNAL_STREAM=dev:ino)."""
    value = os.environ.get("JOURNAL_STREAM", "")
    try:
        dev, ino = (int(part) for part in value.split(":"))
        info = os.fstat(stream.fileno())
    except (ValueError, OSError, AttributeError):
        return False
    return (info.st_dev, info.st_ino) == (dev, ino)


def _isatty(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


class _PriorityPrefix:
    """Renders the event as JSON preceded by its syslog priority, `<6>{...}`."""

    def __init__(self) -> None:
        self._json = structlog.processors.JSONRenderer(sort_keys=False)

    def __call__(self, logger: Any, method: str, event: dict[str, Any]) -> str:
        priority = _PRIORITY.get(event.get("level", method), 6)
        return f"<{priority}>" + self._json(logger, method, event)


class BeforeEachWrite:
    """A text stream that calls `before()` ahead of every write: `--emulate` wipes its live
    status line so that a log line starts on a clean terminal line instead of gluing onto it."""

    def __init__(self, stream: TextIO, before: Any) -> None:
        self._stream = stream
        self._before = before

    def write(self, text: str) -> int:
        self._before()
        return self._stream.write(text)

    def flush(self) -> None:
        self._stream.flush()

    def isatty(self) -> bool:
        return _isatty(self._stream)

    def fileno(self) -> int:
        return self._stream.fileno()


def configure_logging(level: str = "info", stream: TextIO | None = None, *, json: bool | None = None) -> None:
    """Route structlog to `stream` (stderr): JSON lines unless it is a terminal (or `json=` says)."""
    if level not in LEVELS:
        raise ValueError(f"log level {level!r} is not one of {', '.join(LEVELS)}")
    out = sys.stderr if stream is None else stream
    as_json = not _isatty(out) if json is None else json
    processors: list[Any] = [
        structlog.contextvars.merge_contextvars,
        structlog.processors.add_log_level,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
        structlog.processors.StackInfoRenderer(),
    ]
    if as_json:
        processors.append(structlog.processors.dict_tracebacks)
        processors.append(_PriorityPrefix() if _is_journal(out) else structlog.processors.JSONRenderer())
    else:
        processors.append(structlog.dev.ConsoleRenderer(colors=_isatty(out)))
    structlog.configure(
        processors=processors,
        wrapper_class=structlog.make_filtering_bound_logger(LEVELS[level]),
        logger_factory=structlog.WriteLoggerFactory(file=out),
        cache_logger_on_first_use=False,
    )


def get_logger(name: str) -> Any:
    """A structlog logger tagged with the module it logs for."""
    return structlog.get_logger(module=name)
