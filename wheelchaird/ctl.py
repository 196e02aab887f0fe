"""wheelchairctl: the command-line client of the daemon's control socket.

    wheelchairctl status                  mode, pose, covariance, goal, distance to go, boards
    wheelchairctl pose X Y THETA          where the chair stands now (m, m, rad; or e.g. 90deg)
        [--sd-xy M] [--sd-theta RAD]      ... and how unsure that is (standard deviations)
    wheelchairctl goto X Y                drive there (m)
    wheelchairctl stop | manual | resume
    options: --socket PATH (default /run/wheelchaird/control.sock or $WHEELCHAIRD_SOCKET),
             --json (print the daemon's reply as it came), --timeout SECONDS

Exit status: 0 when the daemon accepted the request, 1 when it refused it or
is not there (the message says which), 2 on a usage error.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import sys
from collections.abc import Sequence
from typing import Any, TextIO

from wheelchaird.control import ControlSettings

DEFAULT_SOCKET = ControlSettings().socket


class CtlError(Exception):
    """The request could not be delivered or answered; the message is for the user."""


def send_request(socket_path: str, request: dict[str, Any], timeout_s: float = 5.0) -> dict[str, Any]:
    """Send one request to the daemon and return its reply (a dict with "ok")."""
    line = json.dumps(request, allow_nan=False).encode() + b"\n"
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(timeout_s)
        try:
            sock.connect(socket_path)
        except FileNotFoundError:
            raise CtlError(f"no control socket at {socket_path}: is wheelchaird running?") from None
        except ConnectionRefusedError:
            raise CtlError(f"nothing listening on {socket_path}: is wheelchaird running?") from None
        except PermissionError:
            raise CtlError(
                f"permission denied on {socket_path}: are you in the daemon's group (wheelchair)?"
            ) from None
        except OSError as err:
            raise CtlError(f"cannot connect to {socket_path}: {err.strerror or err}") from None
        try:
            sock.sendall(line)
            reply = bytearray()
            while not reply.endswith(b"\n"):
                chunk = sock.recv(65536)
                if not chunk:
                    break
                reply += chunk
        except TimeoutError:
            raise CtlError(f"no reply from wheelchaird within {timeout_s:g} s") from None
        except OSError as err:
            raise CtlError(f"connection to {socket_path} failed: {err.strerror or err}") from None
    if not reply:
        raise CtlError("wheelchaird closed the connection without a reply")
    try:
        answer = json.loads(reply)
    except json.JSONDecodeError as err:
        raise CtlError(f"wheelchaird sent a malformed reply ({err.msg})") from None
    if not isinstance(answer, dict) or "ok" not in answer:
        raise CtlError("wheelchaird sent a reply without 'ok'")
    return answer


def _angle(text: str) -> float:
    """Radians, or degrees with a 'deg' suffix."""
    try:
        value = math.radians(float(text[:-3])) if text.endswith("deg") else float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an angle: {text!r} (radians, or e.g. 90deg)") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite angle: {text!r}")
    return value


def _metres(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of metres: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def _positive_metres(text: str) -> float:
    value = _metres(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0: {text!r}")
    return value


def _positive_angle(text: str) -> float:
    value = _angle(text)
    if not 0.0 < value <= math.pi:
        raise argparse.ArgumentTypeError(f"must be > 0 and at most pi: {text!r}")
    return value


def _options(parser: argparse.ArgumentParser, defaults: bool) -> None:
    # The sub-commands take the options too (`wheelchairctl status --json`), but with
    # SUPPRESS defaults, or they would overwrite what was given before the command.
    def default(value: Any) -> Any:
        return value if defaults else argparse.SUPPRESS

    parser.add_argument(
        "--socket",
        default=default(os.environ.get("WHEELCHAIRD_SOCKET", DEFAULT_SOCKET)),
        help=f"control socket (default {DEFAULT_SOCKET}, or $WHEELCHAIRD_SOCKET)",
    )
    parser.add_argument("--json", action="store_true", default=default(False), help="print the reply as JSON")
    parser.add_argument(
        "--timeout", type=float, default=default(5.0), metavar="SECONDS", help="reply timeout (5 s)"
    )


def _parser() -> argparse.ArgumentParser:
    common = argparse.ArgumentParser(add_help=False)
    _options(common, defaults=False)
    parser = argparse.ArgumentParser(
        prog="wheelchairctl", description="Command the wheelchair daemon."
    )
    _options(parser, defaults=True)
    sub = parser.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    sub.add_parser("status", parents=[common], help="show mode, pose, goal and board health")
    pose = sub.add_parser("pose", parents=[common], help="tell the daemon where the chair stands")
    pose.add_argument("x", type=_metres)
    pose.add_argument("y", type=_metres)
    pose.add_argument("theta", type=_angle, help="heading: radians, or e.g. 90deg")
    pose.add_argument("--sd-xy", type=_positive_metres, default=None, metavar="M",
                      help="how unsure the position is (SD, m; default: the configured start uncertainty)")
    pose.add_argument("--sd-theta", type=_positive_angle, default=None, metavar="RAD",
                      help="how unsure the heading is (SD: radians, or e.g. 10deg)")
    goto = sub.add_parser("goto", parents=[common], help="drive to a point")
    goto.add_argument("x", type=_metres)
    goto.add_argument("y", type=_metres)
    sub.add_parser("stop", parents=[common], help="stop the chair (zero speeds)")
    sub.add_parser("manual", parents=[common], help="hand the chair to the joystick")
    sub.add_parser("resume", parents=[common], help="back to automatic (joystick centred)")
    return parser


def build_request(args: argparse.Namespace) -> dict[str, Any]:
    request: dict[str, Any] = {"cmd": args.cmd}
    for name in ("x", "y", "theta"):
        if hasattr(args, name):
            request[name] = getattr(args, name)
    for name in ("sd_xy", "sd_theta"):
        if getattr(args, name, None) is not None:
            request[name] = getattr(args, name)
    return request


def _num(value: Any, fmt: str = ".3f") -> str:
    return format(value, fmt) if isinstance(value, (int, float)) and value is not None else "?"


# A board's link counters worth a word when they are not zero (requests and replies always grow).
_BOARD_TROUBLE = ("timeouts", "crc_errors", "mismatches", "exceptions", "retries", "lost")


def _short(value: Any) -> str:
    """A value the status does not lay out specially, compactly: floats rounded, lists inline."""
    if isinstance(value, bool) or value is None:
        return str(value).lower() if isinstance(value, bool) else "none"
    if isinstance(value, float):
        return f"{value:.3f}".rstrip("0").rstrip(".") if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple)):
        if value and all(isinstance(v, (list, tuple)) for v in value):  # echoes, a route: for a screen
            return f"{len(value)} points"
        return "(" + ", ".join(_short(v) for v in value) + ")"
    if isinstance(value, dict):
        return ", ".join(f"{k}={_short(v)}" for k, v in value.items())
    return str(value)


def _board_line(name: str, health: Any) -> str:
    if not isinstance(health, dict):
        return f"board     {name}: {health}"
    # the daemon's link summary says "ok", "degraded" or "lost" under "health"
    state = str(health.get("health", "?"))
    state = state.upper() if state == "lost" else state
    details = []
    for key in ("failures_in_a_row", *_BOARD_TROUBLE):
        if isinstance(health.get(key), int) and health[key] > 0:
            details.append(f"{key}={health[key]}")
    return f"board     {name}: {state}" + (f" ({', '.join(details)})" if details else "")


def format_status(reply: dict[str, Any]) -> str:
    """The status reply as a few readable lines; fields the daemon left out are skipped."""
    shown = {"ok", "mode", "reason", "pose", "cov", "goal", "distance_to_goal", "boards", "t", "k", "odom",
             "calibration"}
    lines = []
    mode = reply.get("mode", "?")
    reason = reply.get("reason")
    lines.append(f"mode      {mode}" + (f"  ({reason})" if reason else ""))
    t = reply.get("t")
    if isinstance(t, (int, float)):
        k = reply.get("k")
        lines.append(f"t         {t:.1f} s" + (f"  (cycle {k})" if isinstance(k, int) else ""))
    pose = reply.get("pose")
    if isinstance(pose, (list, tuple)) and len(pose) == 3:
        theta = pose[2]
        degrees = f"{math.degrees(theta):.1f}°" if isinstance(theta, (int, float)) else "?"
        lines.append(f"pose      x={_num(pose[0])} m  y={_num(pose[1])} m  θ={_num(theta)} rad ({degrees})")
    cov = reply.get("cov")
    if isinstance(cov, list) and len(cov) == 3 and all(isinstance(row, list) and len(row) == 3 for row in cov):
        sigmas = []
        for i in range(3):
            var = cov[i][i]
            sigmas.append(math.sqrt(var) if isinstance(var, (int, float)) and var >= 0 else None)
        sd_theta = f"{math.degrees(sigmas[2]):.2f}°" if sigmas[2] is not None else "?"
        lines.append(f"σ         σx={_num(sigmas[0])} m  σy={_num(sigmas[1])} m  σθ={sd_theta}")
    goal = reply.get("goal")
    if isinstance(goal, (list, tuple)) and len(goal) == 2:
        to_go = reply.get("distance_to_goal")
        tail = f"  ({_num(to_go, '.2f')} m to go)" if isinstance(to_go, (int, float)) else ""
        lines.append(f"goal      x={_num(goal[0])} m  y={_num(goal[1])} m{tail}")
    elif "goal" in reply:
        lines.append("goal      none")
    calib = reply.get("calibration")
    if isinstance(calib, dict):
        parts = [f"{side} ×{_num(calib.get(side), '.4f')} ±{_num(calib.get('sd_' + side), '.4f')}"
                 for side in ("left", "right", "track")]
        state = calib.get("state")
        lines.append("calib     " + "  ".join(parts) + (f"  ({state})" if state else ""))
    boards = reply.get("boards")
    if isinstance(boards, dict):
        for name, health in boards.items():
            lines.append(_board_line(name, health))
    for key, value in reply.items():
        if key in shown or value is None or value == [] or value == {}:
            continue
        lines.append(f"{key:<9} {_short(value)}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None, stdout: TextIO | None = None, stderr: TextIO | None = None) -> int:
    try:
        return _main(argv, stdout, stderr)
    except BrokenPipeError:
        # `wheelchairctl status | head -1`: the reader left; not an error of ours. Point stdout
        # at /dev/null so the interpreter's last flush does not raise again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


def _main(argv: Sequence[str] | None, stdout: TextIO | None, stderr: TextIO | None) -> int:
    out = sys.stdout if stdout is None else stdout
    err = sys.stderr if stderr is None else stderr
    args = _parser().parse_args(argv)
    try:
        reply = send_request(args.socket, build_request(args), timeout_s=args.timeout)
    except CtlError as problem:
        print(f"wheelchairctl: {problem}", file=err)
        return 1
    if args.json:
        print(json.dumps(reply), file=out)
    elif not reply.get("ok"):
        pass
    elif args.cmd == "status":
        print(format_status(reply), file=out)
    else:
        extra = {k: v for k, v in reply.items() if k != "ok"}
        print("ok" + ("  " + _short(extra) if extra else ""), file=out)
    out.flush()  # here, where a closed pipe is caught, not at the interpreter's exit
    if not reply.get("ok"):
        print(f"wheelchairctl: {args.cmd} refused: {reply.get('error', 'no reason given')}", file=err)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
