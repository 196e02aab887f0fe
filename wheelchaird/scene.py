"""What the chair's screen draws: the map once (`map_picture`), and per cycle the echoes and the mode in words.

The daemon answers the control socket's `map` request with `map_picture` and
adds `echoes` (`echo_points`) and `words` (`describe`) to every status frame.
Both per-cycle parts are a handful of float operations: they run on the cycle
thread, so they must stay that small.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

from wheelchaird.chairconfig import ChairConfig
from wheelchaird.mapfile import MapModel

_BOARDS = {"cb405": "the CB405 board", "pic": "the PIC board"}


def map_picture(building: MapModel, chair: ChairConfig) -> dict[str, Any]:
    """The static picture: walls, polygons, their bounds, the chair's footprint and sensor mounts."""
    walls = [[[float(a[0]), float(a[1])], [float(b[0]), float(b[1])]] for a, b in building.walls]
    polygons = [{"name": p.name, "points": [[float(x), float(y)] for x, y in p.points]} for p in building.polygons]
    xs = [pt[0] for w in walls for pt in w] + [pt[0] for p in polygons for pt in p["points"]]
    ys = [pt[1] for w in walls for pt in w] + [pt[1] for p in polygons for pt in p["points"]]
    bounds = [min(xs), min(ys), max(xs), max(ys)] if xs else [-1.0, -1.0, 1.0, 1.0]
    fp = chair.footprint
    return {
        "name": building.name,
        "walls": walls,
        "polygons": polygons,
        "bounds": bounds,
        "footprint": {"length": fp.length, "width": fp.width, "axle_to_back": fp.axle_to_back},
        "sensors": [
            {"name": s.name, "x": s.x, "y": s.y, "theta": s.theta, "half_angle": s.half_angle,
             "max_range": s.max_range}
            for s in chair.sensors
        ],
    }


def echo_points(
    pose: Sequence[float] | None, chair: ChairConfig, ranges: Sequence[float | None]
) -> list[list[float]]:
    """Each sensor's latest echo as a world point, on its axis at the estimate (none without a pose)."""
    if pose is None or not all(math.isfinite(v) for v in pose):
        return []
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    points: list[list[float]] = []
    for mount, r in zip(chair.sensors, ranges):
        if r is None or not math.isfinite(r):
            continue
        bx = mount.x + r * math.cos(mount.theta)
        by = mount.y + r * math.sin(mount.theta)
        points.append([x + c * bx - s * by, y + s * bx + c * by])
    return points


def _board_words(reason: str) -> str:
    """A fault reason in a person's words, e.g. 'pic not answering (2 ...)' -> "the PIC board is not answering"."""
    m = re.match(r"(cb405|pic) not answering", reason)
    if m:
        return f"{_BOARDS[m.group(1)]} is not answering"
    m = re.match(r"(cb405|pic) (?:lost|port)", reason)
    if m:
        return f"{_BOARDS[m.group(1)]} is not connected"
    if reason.startswith("localisation lost"):
        return "the chair does not know where it is (set its position on the map)"
    if reason == "estop":
        return "the emergency stop is pressed"
    if reason == "user stop":
        return "stop was pressed"
    return reason


def describe(mode: str, reason: str | None, goal: Sequence[float] | None = None) -> str:
    """The mode in words for the screen: "Going to the goal", "Stopped: the PIC board is not answering"."""
    where = f" ({goal[0]:.1f}, {goal[1]:.1f})" if goal is not None else ""
    if mode == "seek":
        return f"Going to the goal{where}"
    if mode == "avoid":
        return f"Going round an obstacle to the goal{where}"
    if mode == "arrived":
        return "Arrived at the goal"
    if mode == "manual":
        return "Manual: joystick"
    if mode == "idle":
        return "Waiting: tap the map to choose where to go"
    if mode in ("stopped", "fault"):
        return "Stopped" + (f": {_board_words(reason)}" if reason else "")
    return mode
