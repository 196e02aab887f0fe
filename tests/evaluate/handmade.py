"""Hand-made worlds and telemetry for the evaluation tests: files written by the real writers."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from wheelchaird.telemetry import TelemetryWriter

FOOTPRINT = {"length": 1.1, "width": 0.65, "axle_to_back": 0.3}
SENSORS = [
    {"name": "left", "x": 0.75, "y": 0.30, "theta": 1.05},
    {"name": "front", "x": 0.80, "y": 0.0, "theta": 0.0},
    {"name": "right", "x": 0.75, "y": -0.30, "theta": -1.05},
    {"name": "rear", "x": -0.30, "y": 0.0, "theta": 3.141592653589793},
]


def room_walls(x0: float, y0: float, x1: float, y1: float) -> list[list[list[float]]]:
    """Four walls around the box (x0, y0)-(x1, y1)."""
    return [
        [[x0, y0], [x1, y0]],
        [[x1, y0], [x1, y1]],
        [[x1, y1], [x0, y1]],
        [[x0, y1], [x0, y0]],
    ]


def _toml_value(value: Any) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    return repr(float(value)) if isinstance(value, float) else str(value)


def write_map(path: Path, walls: list, polygons: Sequence[Sequence[Sequence[float]]] = ()) -> Path:
    lines = ['name = "test"', f"walls = {_toml_value(walls)}"]
    for i, pts in enumerate(polygons):
        lines += ["[[polygons]]", f'name = "p{i}"', f"points = {_toml_value([list(p) for p in pts])}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_scenario(
    path: Path,
    map_name: str,
    start: tuple[float, float, float],
    goal: tuple[float, float],
    circles: Sequence[tuple[float, float, float]] = (),
) -> Path:
    lines = [
        'name = "test-scenario"',
        f"map = {_toml_value(map_name)}",
        f"start = {{ x = {start[0]}, y = {start[1]}, theta = {start[2]} }}",
        f"goal = {{ x = {goal[0]}, y = {goal[1]} }}",
        "time_limit = 100.0",
        "seed = 1",
    ]
    for i, (x, y, r) in enumerate(circles):
        lines += ["[[unmapped]]", f'name = "c{i}"', f"circle = {{ x = {x}, y = {y}, r = {r} }}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_telemetry(
    path: Path,
    truth: np.ndarray,
    *,
    pose: np.ndarray | None = None,
    odom: np.ndarray | None = None,
    cov: np.ndarray | None = None,
    modes: Sequence[str] | None = None,
    result: str | None = "arrived",
    scenario: str | None = None,
    map_path: str | None = None,
    period: float = 1.0,
    extra: Callable[[int], dict[str, Any]] | None = None,
    with_truth: bool = True,
) -> Path:
    """A telemetry file of len(truth) cycles, written by the daemon's own TelemetryWriter."""
    truth = np.asarray(truth, dtype=float)
    n = len(truth)
    pose = truth if pose is None else pose
    odom = truth if odom is None else odom
    cov = np.tile(np.diag([0.01, 0.01, 0.001]), (n, 1, 1)) if cov is None else cov
    modes = ["seek"] * n if modes is None else modes
    header: dict[str, Any] = {"period": period, "footprint": FOOTPRINT, "sensors": SENSORS}
    if scenario is not None:
        header["scenario"] = scenario
    if map_path is not None:
        header["map"] = map_path
    with TelemetryWriter(path, keep_previous=0) as writer:
        writer.start(header)
        for k in range(n):
            record: dict[str, Any] = {
                "k": k,
                "t": k * period,
                "mode": modes[k],
                "pose": pose[k],
                "cov": cov[k],
                "odom": odom[k],
                "ranges": [1.0, 2.0, None, 3.0],
                "wheel": [0.1, 0.1],
                "cmd": [0.1, 0.1],
                "goal": [float(truth[-1, 0]), float(truth[-1, 1])],
                "compute_ms": 0.2,
                "latency_ms": 40.0,
            }
            if with_truth:
                record["truth"] = truth[k]
            if extra is not None:
                record.update(extra(k))
            writer.cycle(record)
        if result is not None:
            writer.end(result, (n - 1) * period, "test")
    return path


def straight(x0: float, y0: float, x1: float, y1: float, n: int) -> np.ndarray:
    """n poses on a straight line, heading along it."""
    f = np.linspace(0.0, 1.0, n)[:, None]
    xy = np.array([x0, y0]) + f * np.array([x1 - x0, y1 - y0])
    theta = np.full((n, 1), np.arctan2(y1 - y0, x1 - x0))
    return np.hstack([xy, theta])
