"""The control cycle's stages and what each hands the next: poll, sense, localise, perceive, plan,
decide, control, govern, actuate, record.

`Daemon._cycle` calls them in that order through a `StageTimer`, which
times each on the compute stopwatch (`stage_ms` in the telemetry). Each
stage's output is a plain dataclass here, so a stage can be read, tested and
timed on its own, and a new stage (or a different estimator or planner) plugs
in between two others without reaching into the rest.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np

from firmware_protocol.registers import Cb405Inputs, PicInputs
from wheelchaird.governor import SonarMount
from wheelchaird.localisation.odometry import OdometryStep
from wheelchaird.modes import Decision

STAGES = ("poll", "sense", "localise", "perceive", "plan", "decide", "control", "govern", "actuate", "record")
# The stages compute_ms covers (controller + estimator + state machine): not the board I/O.
COMPUTE_STAGES = ("sense", "localise", "perceive", "plan", "decide", "control", "govern")

Pose = tuple[float, float, float]
T = TypeVar("T")


@dataclass
class Polled:
    """poll: the two boards' input blocks (None: that board did not answer this cycle)."""

    cb405: Cb405Inputs | None
    pic: PicInputs | None


@dataclass
class Sensed:
    """sense: the boards judged, the wheel step, and the ranges as read and as of now."""

    faults: list[str]
    degraded: bool
    step: OdometryStep | None  # None: the CB405 was not read
    ranges: list[float | None]  # as the PIC holds them (the last sweep read, if it was silent)
    present: list[float | None]  # each carried to the instant of the poll (sonar_age.to_present)
    fired: list[SonarMount] | None  # each sensor's mount where it fired (None: as mounted)
    ages_s: list[float] | None  # each range's age (None: the PIC was not read)


@dataclass
class Localised:
    """localise: the estimate (None until a pose is known), how sure it is, and its faults."""

    pose: np.ndarray | None
    cov: np.ndarray | None
    sure: bool
    faults: list[str] = field(default_factory=list)


@dataclass
class Perceived:
    """perceive: the map's walls near the chair, the echoes it explains, what the avoidance sees."""

    walls: np.ndarray | None  # body frame, near the estimate
    explained: list[bool] | None
    explained_at: np.ndarray  # where each explained echo was heard (range read, mapped bearing), body frame
    odom: Pose  # the odometry pose the echo memory is kept in
    heard: np.ndarray  # remembered echo points, body frame
    avoid_ranges: list[float | None]  # dl, df, dr for the switch and the avoidance


@dataclass
class Planned:
    """plan: the goal in polar form, and the point the seeker steers at (a route's carrot)."""

    distance_m: float
    phi_rad: float
    seek_d_m: float
    seek_phi_rad: float
    no_route: str | None = None  # the route stayed blocked past its retry time: stop with this reason
    turn: bool = False  # at a door's gate: turn on the spot towards seek_phi_rad (onto the axis)


@dataclass
class Decided:
    """decide: the mode before and after this cycle's observation."""

    before: str
    decision: Decision


@dataclass
class Governed:
    """govern: the wheel speeds to send and why the governor changed the wish (if it did)."""

    command: tuple[float, float]
    reason: str | None
    decision: Decision


class StageTimer:
    """Runs the stages in turn and keeps each one's time on the compute stopwatch (ms)."""

    def __init__(self, stopwatch: Callable[[], float]) -> None:
        self._now = stopwatch
        self.ms: dict[str, float] = {}

    def run(self, name: str, stage: Callable[..., T], *args: object) -> T:
        t0 = self._now()
        try:
            return stage(*args)
        finally:
            self.ms[name] = self.ms.get(name, 0.0) + (self._now() - t0) * 1000.0

    @property
    def compute_ms(self) -> float:
        return sum(self.ms.get(name, 0.0) for name in COMPUTE_STAGES)
