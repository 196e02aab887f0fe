"""A telemetry file as numpy arrays: the columns the evaluation needs, checked once at the edge.

Reads with `wheelchaird.telemetry.read_telemetry` (shared spec v1) and turns
the cycle records into arrays; `null` (no echo, no value) becomes NaN. A
column a writer left out (`truth` outside emulation, `odom`, ...) is None,
and the metrics that need it are reported as missing, not invented.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from wheelchaird.evaluate.geometry import Box
from wheelchaird.telemetry import read_telemetry

__all__ = ["Sensor", "Trace", "load_trace", "trace_from_records"]


class _FootprintHeader(BaseModel):
    model_config = ConfigDict(extra="ignore")
    length: float = Field(gt=0.0)
    width: float = Field(gt=0.0)
    axle_to_back: float = Field(ge=0.0)


class _SensorHeader(BaseModel):
    model_config = ConfigDict(extra="ignore")
    name: str = ""
    x: float
    y: float
    theta: float


class _Header(BaseModel):
    model_config = ConfigDict(extra="ignore")
    period: float = Field(default=1.0, gt=0.0)
    footprint: _FootprintHeader
    sensors: list[_SensorHeader] = Field(default_factory=list)


@dataclass(frozen=True)
class Sensor:
    """A sonar mount in the body frame (x forward, y left), radians from +x."""

    name: str
    x: float
    y: float
    theta: float


@dataclass
class Trace:
    """One run, column by column; N cycles. Missing columns are None."""

    path: Path
    header: dict[str, Any]
    box: Box
    footprint: dict[str, float]
    sensors: list[Sensor]
    period_s: float
    t: np.ndarray  # (N,)
    modes: list[str]
    pose: np.ndarray  # (N, 3) EKF estimate
    cov: np.ndarray | None  # (N, 3, 3)
    odom: np.ndarray | None  # (N, 3)
    truth: np.ndarray | None  # (N, 3)
    ranges: np.ndarray | None  # (N, M), NaN = no echo
    wheel: np.ndarray | None  # (N, 2) measured, m/s, (left, right)
    cmd: np.ndarray | None  # (N, 2) commanded, m/s
    goal: np.ndarray | None  # (N, 2), NaN = no goal
    compute_ms: np.ndarray | None
    latency_ms: np.ndarray | None
    result: str | None  # None: the run has no end line (crashed or still running)
    end_t: float | None
    reason: str = ""

    @property
    def cycles(self) -> int:
        return len(self.t)

    @property
    def driven(self) -> np.ndarray:
        """The best record of where the chair really went: truth when present, else the EKF."""
        return self.truth if self.truth is not None else self.pose


def _number(value: Any) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"expected a number, got {value!r}")
    return float(value)


def _column(cycles: list[dict[str, Any]], name: str, shape: tuple[int, ...], source: Path) -> np.ndarray | None:
    """`name` over all cycles as floats of `shape` each; None when no cycle has it."""
    if not any(name in c and c[name] is not None for c in cycles):
        return None
    size = int(np.prod(shape)) if shape else 1
    out = np.full((len(cycles), size), np.nan)
    for i, record in enumerate(cycles):
        value = record.get(name)
        if value is None:
            continue
        flat = np.ravel(np.asarray(value, dtype=object)) if shape else [value]
        if len(flat) != size:
            raise ValueError(
                f"{source}: cycle {record.get('k', i)}: '{name}' has {len(flat)} values, expected {size}"
            )
        try:
            out[i] = [_number(v) for v in flat]
        except TypeError as exc:
            raise ValueError(f"{source}: cycle {record.get('k', i)}: '{name}': {exc}") from exc
    return out.reshape((len(cycles), *shape)) if shape else out[:, 0]


def trace_from_records(
    path: Path, header: dict[str, Any], cycles: list[dict[str, Any]], end: dict[str, Any] | None
) -> Trace:
    """A Trace from already parsed records (the reader's output, or records built in a test)."""
    try:
        head = _Header.model_validate(header)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
        raise ValueError(f"{path}: start line: {problems}") from exc
    fp = head.footprint
    sensors = [Sensor(s.name, s.x, s.y, s.theta) for s in head.sensors]
    pose = _column(cycles, "pose", (3,), path)
    if pose is None:
        pose = np.full((len(cycles), 3), np.nan)
    t = _column(cycles, "t", (), path)
    if t is None:
        t = np.arange(len(cycles)) * head.period
    ranges = _column(cycles, "ranges", (len(sensors),), path) if sensors else None
    return Trace(
        path=path,
        header=header,
        box=Box.from_footprint(fp.length, fp.width, fp.axle_to_back),
        footprint={"length": fp.length, "width": fp.width, "axle_to_back": fp.axle_to_back},
        sensors=sensors,
        period_s=head.period,
        t=t,
        modes=[str(c.get("mode", "")) for c in cycles],
        pose=pose,
        cov=_column(cycles, "cov", (3, 3), path),
        odom=_column(cycles, "odom", (3,), path),
        truth=_column(cycles, "truth", (3,), path),
        ranges=ranges,
        wheel=_column(cycles, "wheel", (2,), path),
        cmd=_column(cycles, "cmd", (2,), path),
        goal=_column(cycles, "goal", (2,), path),
        compute_ms=_column(cycles, "compute_ms", (), path),
        latency_ms=_column(cycles, "latency_ms", (), path),
        result=None if end is None else str(end.get("result")),
        end_t=None if end is None or end.get("t") is None else float(end["t"]),
        reason="" if end is None else str(end.get("reason", "")),
    )


def load_trace(path: str | os.PathLike[str]) -> Trace:
    """Read a telemetry file; errors name the file and the line or cycle."""
    run = read_telemetry(path)
    return trace_from_records(Path(path), run.header, run.cycles, run.end)
