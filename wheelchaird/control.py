"""The control interface: a Unix socket, one JSON request a line in, one JSON reply a line out.

Requests (validated with pydantic; numbers must be finite and physically sane: x and y
within +-1000 m, theta within +-2 pi rad; extra fields are refused):

    {"cmd": "status"}
    {"cmd": "pose", "x": -6.0, "y": -5.0, "theta": 3.14159}   where the chair stands now
    {"cmd": "pose", "x": -6.0, "y": -5.0, "theta": 3.14159, "sd_xy": 0.5, "sd_theta": 0.3}   ... this unsure
    {"cmd": "goto", "x": 2.0, "y": 0.0}
    {"cmd": "stop"}
    {"cmd": "manual"}
    {"cmd": "resume"}
    {"cmd": "map"}          the map, the chair's footprint and sensor mounts (static; ask once)
    {"cmd": "subscribe"}    then one status line a cycle on this connection (see below)

Replies: `{"ok": true, ...}` with whatever the handler returned, or
`{"ok": false, "error": "..."}`. Malformed JSON, an unknown `cmd`, a bad field,
a handler that refuses (raises `Refused`) or fails, all get an error reply and
the server carries on; a line longer than `max_line_bytes` gets an error reply
and the connection is dropped (the rest of it cannot be trusted to be framed).
A client that sends nothing for `idle_timeout_s` (and is not subscribed to a
stream) gets a last error line and is closed, so idle connections cannot lock
the caregiver out; beyond `max_clients`, one more connection is taken for one
quick request (what `wheelchairctl` does): it must come within
`RESERVED_IDLE_S` and the connection is closed after its reply.

The `status` reply the daemon's handler gives (what `wheelchairctl status`
shows; every key optional, unknown keys shown as they are):

    {"ok": true, "mode": "seek", "reason": null, "t": 12.0, "k": 12,
     "pose": [x, y, theta], "cov": [[3x3]], "goal": [x, y] | null,
     "distance_to_goal": 3.2 | null,
     "boards": {"cb405": {"health": "ok", "failures_in_a_row": 0, ...}, "pic": {...}}}

After `subscribe` (answered `{"ok": true, "subscribed": true}`) the connection
gets the latest status frame at once and then one line per cycle, each the
status reply with `"stream": "status"` added (requests may still be sent on it;
their replies carry no `stream` key). The cycle thread hands a frame over with
`publish(frame)`, which only stores a reference and wakes the serving thread:
that thread encodes the frame once and queues it for every subscriber whose
unsent output is under `_MAX_STREAM_BACKLOG_BYTES`; a subscriber that reads
too slowly skips frames (`frames_dropped` counts them), so no subscriber
can hold up the cycle or grow the daemon's memory.

`ControlServer` runs one daemon thread with a selector: it owns the listening
socket (bound under a temporary name, chmod-ed, then renamed into place, so it
is never reachable with looser permissions; a stale socket from a crashed run
is replaced, a live one is an error), serves up to `max_clients` connections
and calls the handler from that thread: the handler must be thread-safe.
"""

from __future__ import annotations

import json
import math
import os
import selectors
import socket
import stat
import struct
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Annotated, Any, Literal

import structlog
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, FiniteFloat, TypeAdapter, ValidationError

from wheelchaird.clock import Clock, MonotonicClock
from wheelchaird.telemetry import to_json_value

log = structlog.get_logger(module="wheelchaird.control")

# sun_path is 108 bytes on Linux, including the terminating NUL.
_MAX_SOCKET_PATH_BYTES = 107
_MAX_PENDING_REPLY_BYTES = 256 * 1024  # a client that does not read its replies is dropped
_MAX_STREAM_BACKLOG_BYTES = 64 * 1024  # a subscriber with more unsent than this skips frames
# Largest |x|, |y| a request may name (m): beyond any building the chair drives in.
MAX_COORDINATE_M = 1000.0
# Largest |theta| a pose may give (rad): one turn either way.
MAX_HEADING_RAD = 2.0 * math.pi
# Longest the serving thread sleeps, so idle clients are closed on time (s).
_IDLE_CHECK_S = 0.25
# A client in the slot kept for a quick request (wheelchairctl) must send it within this (s);
# it is closed after its reply, so nobody can hold that slot.
RESERVED_IDLE_S = 1.0


class ControlSettings(BaseModel):
    """The `[control]` table of the daemon's config."""

    model_config = ConfigDict(extra="forbid")

    socket: str = Field(default="/run/wheelchaird/control.sock", description="Unix socket path")
    mode: int = Field(default=0o660, ge=0, le=0o777, description="socket file permissions")
    max_clients: int = Field(default=8, ge=1, le=1024, description="connections served at once")
    max_line_bytes: int = Field(default=4096, ge=64, description="longest request line accepted")
    idle_timeout_s: float = Field(
        default=5.0, gt=0.0, le=3600.0, description="a client sending nothing this long is closed (s)"
    )


def _coordinate(value: float) -> float:
    if abs(value) > MAX_COORDINATE_M:
        raise ValueError(f"{value:g} m is out of range (at most {MAX_COORDINATE_M:g} m from the map's origin)")
    return value


def _heading(value: float) -> float:
    if abs(value) > MAX_HEADING_RAD:
        raise ValueError(f"{value:g} rad is out of range (at most one turn, {MAX_HEADING_RAD:.4f} rad, either way)")
    return value


Coordinate = Annotated[FiniteFloat, AfterValidator(_coordinate)]
Heading = Annotated[FiniteFloat, AfterValidator(_heading)]


# The widest position uncertainty a pose may be given with (m): a building, not a city.
MAX_SD_XY_M = 10.0


class _Request(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class StatusRequest(_Request):
    cmd: Literal["status"]


class PoseRequest(_Request):
    """Where the chair stands now (world frame, m and rad), and how unsure that is: the estimator restarts from it.

    sd_xy / sd_theta: standard deviations of the position (m) and heading (rad); left out, the
    configured start uncertainty ([ekf] p0). The particle filter seeds its cloud that wide.
    """

    cmd: Literal["pose"]
    x: Coordinate
    y: Coordinate
    theta: Heading
    sd_xy: FiniteFloat | None = Field(default=None, gt=0.0, le=MAX_SD_XY_M)
    sd_theta: FiniteFloat | None = Field(default=None, gt=0.0, le=math.pi)


class GotoRequest(_Request):
    """Drive to (x, y), metres in the world frame."""

    cmd: Literal["goto"]
    x: Coordinate
    y: Coordinate


class StopRequest(_Request):
    cmd: Literal["stop"]


class ManualRequest(_Request):
    cmd: Literal["manual"]


class ResumeRequest(_Request):
    cmd: Literal["resume"]


class MapRequest(_Request):
    """The static picture: walls, polygons, the chair's footprint and sensor mounts."""

    cmd: Literal["map"]


class SubscribeRequest(_Request):
    """Stream one status line per cycle on this connection (answered by the server itself)."""

    cmd: Literal["subscribe"]


Request = Annotated[
    StatusRequest | PoseRequest | GotoRequest | StopRequest | ManualRequest | ResumeRequest
    | MapRequest | SubscribeRequest,
    Field(discriminator="cmd"),
]
COMMANDS = ("status", "pose", "goto", "stop", "manual", "resume", "map", "subscribe")
_REQUEST = TypeAdapter(Request)

Handler = Callable[[Request], dict[str, Any]]


class RequestError(ValueError):
    """A request line that is not a valid request; the message says why."""


class Refused(Exception):
    """Raised by a handler to refuse a valid request, e.g. a goal inside an obstacle."""


class ControlError(OSError):
    """The control socket cannot be set up (path too long, in use, not a socket, ...)."""


def _describe(err: ValidationError) -> str:
    problems = []
    for item in err.errors():
        kind = item["type"]
        if kind == "json_invalid":
            problems.append(f"malformed JSON ({item.get('ctx', {}).get('error', item['msg'])})")
        elif kind == "union_tag_invalid":
            tag = item.get("ctx", {}).get("tag")
            problems.append(f"unknown cmd {tag!r} (expected one of {', '.join(COMMANDS)})")
        elif kind == "union_tag_not_found":
            problems.append(f"missing 'cmd' (one of {', '.join(COMMANDS)})")
        elif kind in ("model_attributes_type", "dict_type", "model_type"):
            problems.append("a request must be a JSON object")
        elif kind == "value_error":
            loc = [str(part) for part in item["loc"]]
            why = str(item.get("ctx", {}).get("error", item["msg"]))
            problems.append(f"{loc[0]}: field {'.'.join(loc[1:])!r}: {why}")
        else:
            loc = [str(part) for part in item["loc"]]
            where = f"{loc[0]}: field {'.'.join(loc[1:])!r}" if len(loc) > 1 else ".".join(loc)
            problems.append(f"{where}: {item['msg'].lower()}")
    return "; ".join(problems)


def parse_request(line: bytes | str) -> Request:
    """The request on one line (a `Request` model), or `RequestError` saying what is wrong."""
    if isinstance(line, str):
        try:
            line = line.encode("utf-8")
        except UnicodeEncodeError as err:  # a lone surrogate: no UTF-8 (and no JSON) can carry it
            raise RequestError(f"not valid UTF-8: character {err.start} is a lone surrogate") from None
    try:
        return _REQUEST.validate_json(line)
    except ValidationError as err:
        raise RequestError(_describe(err)) from None


def _is_subscribe(line: bytes) -> bool:
    """Whether a line is a valid `subscribe` request (the server answers those itself)."""
    if b"subscribe" not in line:
        return False
    try:
        return parse_request(line).cmd == "subscribe"
    except RequestError:
        return False


def _stream_line(frame: dict[str, Any]) -> bytes:
    return encode_reply({**frame, "stream": "status"})


def error_reply(message: str) -> dict[str, Any]:
    return {"ok": False, "error": message}


def encode_reply(reply: dict[str, Any]) -> bytes:
    """One reply line (JSON, non-finite numbers as null, newline-terminated)."""
    return json.dumps(to_json_value(reply), allow_nan=False, separators=(",", ":")).encode() + b"\n"


@dataclass(eq=False)
class _Client:
    sock: socket.socket
    peer: dict[str, int] | None  # pid, uid, gid of the connecting process
    inbuf: bytearray = field(default_factory=bytearray)
    outbuf: bytearray = field(default_factory=bytearray)
    closing: bool = False  # no more reading; close once outbuf is sent
    last_request_s: float = 0.0  # when it connected or last sent a request line (the server's clock)
    subscribed: bool = False  # a stream client being written to is never idle
    reserved: bool = False  # in the slot kept for one quick request (wheelchairctl): closed after it


def _peer_credentials(sock: socket.socket) -> dict[str, int] | None:
    """Who connected (pid, uid, gid from SO_PEERCRED), for the log of who commanded what."""
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    except (OSError, AttributeError):
        return None
    pid, uid, gid = struct.unpack("3i", raw)
    return {"pid": pid, "uid": uid, "gid": gid}


class ControlServer:
    """Serves the control socket from a daemon thread; `start()` binds, `close()` removes it."""

    def __init__(self, settings: ControlSettings, handler: Handler, clock: Clock | None = None) -> None:
        self.settings = settings
        self.handler = handler
        self.clock = clock or MonotonicClock()
        self.path = Path(settings.socket)
        self._listener: socket.socket | None = None
        self._inode: tuple[int, int] | None = None
        self._selector: selectors.BaseSelector | None = None
        self._wake_r: socket.socket | None = None
        self._wake_w: socket.socket | None = None
        self._clients: dict[socket.socket, _Client] = {}
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._closed = False
        self.requests_served = 0
        self.errors_replied = 0
        self.frames_dropped = 0  # stream frames skipped for subscribers that read too slowly
        self._latest: dict[str, Any] | None = None
        self._pub_r: socket.socket | None = None
        self._pub_w: socket.socket | None = None
        self.idle_closed = 0

    # ---- setting up -------------------------------------------------------------------
    def _check_path(self) -> None:
        if len(os.fsencode(self.path)) + 1 > _MAX_SOCKET_PATH_BYTES:
            raise ControlError(
                f"control socket path {str(self.path)!r} is too long "
                f"(a Unix socket path has at most {_MAX_SOCKET_PATH_BYTES - 1} bytes)"
            )
        if not self.path.parent.is_dir():
            raise ControlError(
                f"control socket directory {str(self.path.parent)!r} does not exist "
                "(under systemd, RuntimeDirectory=wheelchaird creates /run/wheelchaird)"
            )
        try:
            info = os.lstat(self.path)
        except FileNotFoundError:
            return
        if not stat.S_ISSOCK(info.st_mode):
            raise ControlError(f"control socket path {str(self.path)!r} exists and is not a socket")
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            probe.connect(os.fspath(self.path))
        except (ConnectionRefusedError, FileNotFoundError):
            return  # stale: left by a run that died; replaced below
        finally:
            probe.close()
        raise ControlError(f"control socket {str(self.path)!r} is in use: is another wheelchaird running?")

    def start(self) -> None:
        """Bind the socket (errors raise here, in the caller) and start serving."""
        with self._lock:
            if self._closed:
                raise RuntimeError("control server: start() after close()")
            if self._thread is not None:
                return
            self._check_path()
            temporary = self.path.with_name(self.path.name + "~")
            try:
                if stat.S_ISSOCK(os.lstat(temporary).st_mode):
                    os.unlink(temporary)
            except FileNotFoundError:
                pass
            listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                listener.bind(os.fspath(temporary))
                os.chmod(temporary, self.settings.mode)
                listener.listen(self.settings.max_clients)
                os.replace(temporary, self.path)
                info = os.stat(self.path)
            except OSError:
                listener.close()
                try:
                    os.unlink(temporary)
                except FileNotFoundError:
                    pass
                raise
            listener.setblocking(False)
            self._listener = listener
            self._inode = (info.st_dev, info.st_ino)
            self._wake_r, self._wake_w = socket.socketpair()
            self._wake_r.setblocking(False)
            self._pub_r, self._pub_w = socket.socketpair()
            self._pub_r.setblocking(False)
            self._pub_w.setblocking(False)
            self._selector = selectors.DefaultSelector()
            self._selector.register(listener, selectors.EVENT_READ, "listen")
            self._selector.register(self._wake_r, selectors.EVENT_READ, "wake")
            self._selector.register(self._pub_r, selectors.EVENT_READ, "publish")
            self._thread = threading.Thread(target=self._run, name="wheelchaird-control", daemon=True)
            self._thread.start()
        log.info("control_listening", socket=str(self.path), mode=oct(self.settings.mode))

    @property
    def alive(self) -> bool:
        """Whether the serving thread is running (the daemon may treat a dead one as a fault)."""
        return self._thread is not None and self._thread.is_alive()

    # ---- the serving thread -----------------------------------------------------------
    def _run(self) -> None:
        assert self._selector is not None
        try:
            while True:
                for key, mask in self._selector.select(_IDLE_CHECK_S):
                    if key.data == "wake":
                        return
                    if key.data == "listen":
                        self._accept()
                    elif key.data == "publish":
                        self._broadcast()
                    else:
                        self._service(key.data, mask)
                self._close_idle()
        except Exception:
            log.exception("control_server_crashed")
            raise

    def _accept(self) -> None:
        assert self._listener is not None and self._selector is not None
        while True:
            try:
                conn, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as err:  # e.g. EMFILE: keep serving those already connected
                log.warning("control_accept_failed", error=str(err))
                return
            conn.setblocking(False)
            client = _Client(conn, _peer_credentials(conn), last_request_s=self.clock.now())
            ordinary = sum(1 for c in self._clients.values() if not c.reserved)
            if ordinary >= self.settings.max_clients:
                # the caregiver's wheelchairctl still gets in while others hold every slot: one more
                # connection, for one request sent at once (SO_PEERCRED cannot say who is who: under
                # ProtectProc=invisible the daemon does not see other users' processes)
                client.reserved = not any(c.reserved for c in self._clients.values())
            if ordinary >= self.settings.max_clients and not client.reserved:
                log.warning("control_client_rejected", reason="too many clients", peer=client.peer)
                try:
                    conn.send(encode_reply(error_reply(f"too many clients (at most {self.settings.max_clients})")))
                except OSError:
                    pass
                conn.close()
                continue
            self._clients[conn] = client
            self._selector.register(conn, selectors.EVENT_READ, client)

    def _close_idle(self) -> None:
        """Close the clients that sent nothing for idle_timeout_s (a subscribed one is not idle)."""
        now = self.clock.now()
        for client in list(self._clients.values()):
            limit = RESERVED_IDLE_S if client.reserved else self.settings.idle_timeout_s
            if client.subscribed or client.closing or now - client.last_request_s <= limit:
                continue
            log.info("control_client_rejected", reason="idle", idle_s=round(now - client.last_request_s, 1), peer=client.peer)
            self.idle_closed += 1
            self._queue(client, error_reply(f"idle for more than {limit:g} s; closing the connection"))
            client.closing = True
            try:
                self._flush(client)
            except OSError:
                self._drop(client)

    def _service(self, client: _Client, mask: int) -> None:
        try:
            if mask & selectors.EVENT_READ and not client.closing:
                self._read(client)
            self._flush(client)
        except OSError as err:
            log.debug("control_client_error", error=str(err), peer=client.peer)
            self._drop(client)

    def _read(self, client: _Client) -> None:
        data = client.sock.recv(65536)
        if not data:
            # The client closed (or half-closed) its side: answer a last unterminated line too.
            if client.inbuf.strip():
                self._answer(client, bytes(client.inbuf))
            client.inbuf.clear()
            client.closing = True
            return
        client.inbuf += data
        if b"\n" in data:
            client.last_request_s = self.clock.now()
        limit = self.settings.max_line_bytes
        while not client.closing:
            end = client.inbuf.find(b"\n")
            if end < 0:
                if len(client.inbuf) > limit:
                    self._too_long(client)
                return
            line = bytes(client.inbuf[:end])
            del client.inbuf[: end + 1]
            if len(line) > limit:
                self._too_long(client)
                return
            if line.strip():
                self._answer(client, line)
                client.last_request_s = self.clock.now()  # idle counts from the reply, not the request

    def _too_long(self, client: _Client) -> None:
        limit = self.settings.max_line_bytes
        log.warning("control_bad_request", error="line too long", limit=limit, peer=client.peer)
        self.errors_replied += 1
        self._queue(client, error_reply(f"request line longer than {limit} bytes; closing the connection"))
        client.inbuf.clear()
        client.closing = True

    def _answer(self, client: _Client, line: bytes) -> None:
        if client.reserved:  # one request in the kept slot, then it is free again
            client.closing = True
            if _is_subscribe(line):
                self._queue(client, error_reply("subscribe needs an ordinary slot: too many clients"))
                return
        if _is_subscribe(line):
            self._subscribe(client)
            return
        self._queue(client, self.reply_for(line, client.peer))

    # ---- the status stream ------------------------------------------------------------
    def publish(self, frame: dict[str, Any]) -> None:
        """Hand the latest status frame to the subscribers (any thread; never blocks).

        Only a reference is stored (the caller must not change the dict
        afterwards) and one byte written to a non-blocking socket pair; a full
        pair means a wake-up is already pending, which will take this frame.
        """
        self._latest = frame
        w = self._pub_w
        if w is None or self._closed:
            return
        try:
            w.send(b"p")
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:  # closed under us by close(): nobody to tell
            pass

    def _subscribe(self, client: _Client) -> None:
        log.info("control_request", request={"cmd": "subscribe"}, peer=client.peer)
        self.requests_served += 1
        client.subscribed = True
        self._queue(client, {"ok": True, "subscribed": True})
        latest = self._latest
        if latest is not None:
            client.outbuf += _stream_line(latest)

    def _broadcast(self) -> None:
        assert self._pub_r is not None
        try:
            while self._pub_r.recv(4096):
                pass
        except (BlockingIOError, InterruptedError):
            pass
        frame = self._latest
        subscribers = [c for c in self._clients.values() if c.subscribed and not c.closing]
        if frame is None or not subscribers:
            return
        try:
            data = _stream_line(frame)
        except (TypeError, ValueError) as err:
            log.error("control_frame_unserialisable", error=str(err))
            return
        for client in subscribers:
            if len(client.outbuf) > _MAX_STREAM_BACKLOG_BYTES:
                self.frames_dropped += 1
                continue
            client.outbuf += data
            try:
                self._flush(client)
            except OSError as err:
                log.debug("control_client_error", error=str(err), peer=client.peer)
                self._drop(client)

    def reply_for(self, line: bytes, peer: dict[str, int] | None = None) -> dict[str, Any]:
        """The reply to one request line (parsing, the handler, errors); never raises."""
        try:
            request = parse_request(line)
        except RequestError as err:
            log.info("control_bad_request", error=str(err), peer=peer)
            self.errors_replied += 1
            return error_reply(str(err))
        log_event = log.debug if request.cmd == "status" else log.info
        log_event("control_request", request=request.model_dump(), peer=peer)
        try:
            result = self.handler(request)
        except Refused as err:
            log.info("control_refused", cmd=request.cmd, reason=str(err), peer=peer)
            self.errors_replied += 1
            return error_reply(str(err))
        except Exception as err:
            log.exception("control_handler_error", cmd=request.cmd)
            self.errors_replied += 1
            return error_reply(f"internal error handling {request.cmd!r}: {type(err).__name__}: {err}")
        self.requests_served += 1
        if not isinstance(result, dict):
            return {"ok": True}
        if "ok" in result:
            return result
        return {"ok": True, **result}

    def _queue(self, client: _Client, reply: dict[str, Any]) -> None:
        try:
            data = encode_reply(reply)
        except (TypeError, ValueError) as err:
            log.error("control_reply_unserialisable", error=str(err))
            data = encode_reply(error_reply(f"internal error: reply not serialisable ({err})"))
        client.outbuf += data
        if len(client.outbuf) > _MAX_PENDING_REPLY_BYTES:
            log.warning("control_client_rejected", reason="not reading its replies", peer=client.peer)
            client.outbuf.clear()
            client.closing = True

    def _flush(self, client: _Client) -> None:
        assert self._selector is not None
        while client.outbuf:
            try:
                sent = client.sock.send(client.outbuf)
            except (BlockingIOError, InterruptedError):
                break
            del client.outbuf[:sent]
        if client.closing and not client.outbuf:
            self._drop(client)
            return
        events = 0 if client.closing else selectors.EVENT_READ
        if client.outbuf:
            events |= selectors.EVENT_WRITE
        if events:
            self._selector.modify(client.sock, events, client)

    def _drop(self, client: _Client) -> None:
        assert self._selector is not None
        if self._clients.pop(client.sock, None) is None:
            return
        try:
            self._selector.unregister(client.sock)
        except (KeyError, ValueError):
            pass
        client.sock.close()

    # ---- tearing down -----------------------------------------------------------------
    def close(self) -> None:
        """Stop serving, close every connection and remove the socket file (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            thread = self._thread
        if thread is not None:
            assert self._wake_w is not None
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass
            if thread is not threading.current_thread():
                thread.join()
        for client in list(self._clients.values()):
            if self._selector is not None:
                self._drop(client)
        if self._selector is not None:
            self._selector.close()
        for sock in (self._listener, self._wake_r, self._wake_w, self._pub_r, self._pub_w):
            if sock is not None:
                sock.close()
        if self._inode is not None:
            try:
                info = os.stat(self.path)
                if (info.st_dev, info.st_ino) == self._inode:  # only our own socket
                    os.unlink(self.path)
            except FileNotFoundError:
                pass
            log.info("control_closed", socket=str(self.path))

    def __enter__(self) -> ControlServer:
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
