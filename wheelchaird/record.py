"""What one control cycle did: the daemon's record of it, which is also its telemetry line."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass
class CycleRecord:
    """What one cycle did (also the telemetry record, see `telemetry()`)."""

    k: int
    t: float
    mode: str
    reason: str | None
    pose: list[float] | None
    cov: list[list[float]] | None
    odom: list[float] | None
    truth: list[float] | None
    ranges: list[float | None]
    wheel: list[float]
    cmd: list[float] | None
    goal: list[float] | None
    compute_ms: float
    latency_ms: float | None
    governor: str | None = None
    stage_ms: dict[str, float] | None = None  # each stage's compute time (wheelchaird/stages.py)
    calib: dict[str, float] | None = None  # the estimated odometry calibration, if the estimator has one

    def telemetry(self) -> dict[str, Any]:
        record: dict[str, Any] = {
            "k": self.k, "t": self.t, "mode": self.mode, "pose": self.pose, "cov": self.cov,
            "odom": self.odom, "ranges": self.ranges, "wheel": self.wheel,
            "cmd": self.cmd, "goal": self.goal,
            "compute_ms": self.compute_ms, "latency_ms": self.latency_ms,
        }
        if self.truth is not None:
            record["truth"] = self.truth
        if self.reason:
            record["reason"] = self.reason
        if self.governor:
            record["governor"] = self.governor
        if self.stage_ms is not None:
            record["stage_ms"] = self.stage_ms
        if self.calib is not None:
            record["calib"] = self.calib
        return record
