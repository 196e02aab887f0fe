"""The emulator's readers of the chair config and of scenario files: validated, immutable models.

Formats: config/chair.toml, and ../shared/spec/scenario-and-telemetry.md
("Scenario"). Fields these readers do not know are ignored. A bad file
raises `ScenarioError` (a ValueError) whose message names the file, the
field as a dotted path (``events[2].duration``) and what was wrong; the
scenario's map is read relative to the scenario file and checked too, and
nothing is returned until everything is valid.

Extension (not in the spec, so other readers ignore it): an optional
``[sonar]`` table with the emulated rangers' physics, see `SonarSpec`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field

from sim_hw.mapfile import (
    FileModel,
    MapSpec,
    ScenarioError,
    Xy,
    load_map,
    polygon_problem,
    read_toml,
    validate_file,
)

__all__ = [
    "ChairSpec",
    "Scenario",
    "ScenarioError",
    "ScenarioSpec",
    "load_chair",
    "load_scenario",
]

# Events and noise ------------------------------------------------------------

Board = Literal["cb405", "pic"]
Duration = Annotated[float | None, Field(default=None, ge=0.0)]
At = Annotated[float, Field(ge=0.0)]


class JoystickEvent(FileModel):
    """The user pushes the joystick to (x right, y forward), each -1..1."""

    kind: Literal["joystick"]
    at: At
    x: float = Field(ge=-1.0, le=1.0)
    y: float = Field(ge=-1.0, le=1.0)
    duration: Duration = None


class EstopEvent(FileModel):
    """The emergency-stop button is held down."""

    kind: Literal["estop"]
    at: At
    duration: Duration = None


class BoardSilentEvent(FileModel):
    """A board stops answering (its firmware hangs) for a while."""

    kind: Literal["board_silent"]
    at: At
    board: Board
    duration: Duration = None


class BoardResetEvent(FileModel):
    """A board resets (brown-out, watchdog): registers back to their reset values."""

    kind: Literal["board_reset"]
    at: At
    board: Board


class LineNoiseEvent(FileModel):
    """Bytes on a board's line are corrupted at this rate."""

    kind: Literal["line_noise"]
    at: At
    board: Board
    byte_error_rate: float = Field(ge=0.0, le=1.0)
    duration: Duration = None


class UnplugEvent(FileModel):
    """A board's serial cable is pulled out."""

    kind: Literal["unplug"]
    at: At
    board: Board
    duration: Duration = None


class SensorStuckEvent(FileModel):
    """A sonar keeps reporting its last range (index in the chair's sensor list)."""

    kind: Literal["sensor_stuck"]
    at: At
    sensor: int = Field(ge=0)
    duration: Duration = None


class SensorDeadEvent(FileModel):
    """A sonar is dead: the PIC reports it faulted (0xFFFF)."""

    kind: Literal["sensor_dead"]
    at: At
    sensor: int = Field(ge=0)
    duration: Duration = None


Event = Annotated[
    JoystickEvent
    | EstopEvent
    | BoardSilentEvent
    | BoardResetEvent
    | LineNoiseEvent
    | UnplugEvent
    | SensorStuckEvent
    | SensorDeadEvent,
    Field(discriminator="kind"),
]


EVENT_KINDS = frozenset(
    {"joystick", "estop", "board_silent", "board_reset", "line_noise", "unplug", "sensor_stuck", "sensor_dead"}
)


class WheelRadiusError(FileModel):
    """True wheel radius vs configured, as a fraction (0.01 = 1 % larger)."""

    left: float = Field(default=0.0, gt=-0.5, lt=0.5)
    right: float = Field(default=0.0, gt=-0.5, lt=0.5)


class PoseError(FileModel):
    """The daemon's belief minus the truth at the start (read by the wiring, not the world)."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0


class NoiseSpec(FileModel):
    """[noise]: the world's imperfections. Defaults: a 1 cm sonar, otherwise perfect."""

    sonar_sigma: float = Field(default=0.01, ge=0.0)
    sonar_bias: float = 0.0
    sonar_dropout: float = Field(default=0.0, ge=0.0, le=1.0)
    wheel_radius_error: WheelRadiusError = WheelRadiusError()
    track_error: float = Field(default=0.0, gt=-0.5, lt=0.5)
    initial_pose_error: PoseError = PoseError()
    # The emulated sonars' physics away from what the daemon is told (a filter not tuned to the
    # emulator, issue 11): every mount's beam half-angle, the [sonar] specular cut-off and
    # sonar_sigma are multiplied by these (1: as written); docs/chair-and-world.md.
    sonar_beam_scale: float = Field(default=1.0, gt=0.0, le=3.0)
    sonar_specular_scale: float = Field(default=1.0, gt=0.0, le=3.0)
    sonar_sigma_scale: float = Field(default=1.0, ge=0.0, le=10.0)


class SonarSpec(FileModel):
    """[sonar] (extension): the emulated rangers' physics; docs/chair-and-world.md explains each."""

    # A flat surface is heard only if it is met within this angle of its normal
    # at the nearest point of it inside the beam (beyond: specular, no echo).
    specular_angle: float = Field(default=0.5, ge=0.0, le=math.pi / 2)
    # Corners and free wall ends scatter sound back from any angle.
    edge_echoes: bool = True
    # Closer than this the transducer is still ringing: it reads this distance.
    min_range: float = Field(default=0.03, ge=0.0, le=0.5)


class CircleSpec(FileModel):
    """A round obstacle (a person, a bin, a pillar)."""

    x: float
    y: float
    r: float = Field(gt=0.0)


class UnmappedSpec(FileModel):
    """An obstacle in the world but not on the daemon's map: exactly one of circle / polygon."""

    name: str
    circle: CircleSpec | None = None
    polygon: tuple[Xy, ...] | None = None


class PoseSpec(FileModel):
    """A pose in the world frame: metres, radians counter-clockwise from +x."""

    x: float
    y: float
    theta: float


class PointSpec(FileModel):
    """A point in the world frame, metres."""

    x: float
    y: float


class ScenarioSpec(FileModel):
    """One scenario file as written (the map still a path relative to the file)."""

    name: str
    description: str = ""
    map: str
    start: PoseSpec
    goal: PointSpec
    goal_tolerance: float = Field(default=0.25, gt=0.0)
    time_limit: float = Field(gt=0.0)
    seed: int = Field(ge=0)
    unmapped: tuple[UnmappedSpec, ...] = ()
    noise: NoiseSpec = NoiseSpec()
    sonar: SonarSpec = SonarSpec()
    events: tuple[Event, ...] = ()


# The chair -----------------------------------------------------------------


class DriveSpec(FileModel):
    """[drive]: the configured drive geometry (the truth differs by the scenario's errors)."""

    track_m: float = Field(gt=0.0)
    wheel_radius_m: float = Field(gt=0.0)
    encoder_counts_per_rev: int = Field(gt=0)


class LimitsSpec(FileModel):
    """[limits]: the fastest wheel speed and the CB405's ramp."""

    max_wheel_speed_m_s: float = Field(gt=0.0)
    accel_limit_m_s2: float = Field(gt=0.0)


class FootprintSpec(FileModel):
    """[footprint]: the chair's rectangle, x forward, y left, origin mid drive axle."""

    length: float = Field(gt=0.0)
    width: float = Field(gt=0.0)
    axle_to_back: float = Field(ge=0.0)


class SensorMount(FileModel):
    """One ultrasonic ranger: mount pose in the body frame, beam half-angle, range."""

    name: str
    x: float
    y: float
    theta: float
    half_angle: float = Field(gt=0.0, lt=math.pi / 2)
    max_range: float = Field(gt=0.0)


class ChairSpec(FileModel):
    """config/chair.toml as the emulator reads it."""

    name: str
    drive: DriveSpec
    limits: LimitsSpec
    footprint: FootprintSpec
    sensors: tuple[SensorMount, ...] = Field(min_length=1, max_length=8)


def load_chair(path: Path | str) -> ChairSpec:
    """The validated chair config at `path`; ScenarioError on any problem."""
    path = Path(path)
    spec = validate_file(ChairSpec, read_toml(path), path)
    if spec.footprint.axle_to_back >= spec.footprint.length:
        raise ScenarioError(path, "footprint.axle_to_back", "must be less than footprint.length")
    return spec


# The scenario ----------------------------------------------------------------


class Scenario:
    """A loaded scenario: the file's spec, where it came from, and its (validated) map."""

    __slots__ = ("spec", "path", "map_path", "map")

    def __init__(self, spec: ScenarioSpec, path: Path, map_path: Path, world_map: MapSpec) -> None:
        self.spec = spec
        self.path = path
        self.map_path = map_path
        self.map = world_map

    def __repr__(self) -> str:
        return f"Scenario({self.spec.name!r}, path={str(self.path)!r})"


def _check_scenario(spec: ScenarioSpec, chair: ChairSpec, path: Path) -> None:
    """The sense checks a schema cannot express."""
    for i, obstacle in enumerate(spec.unmapped):
        field = f"unmapped[{i}]"
        if (obstacle.circle is None) == (obstacle.polygon is None):
            raise ScenarioError(path, field, "give exactly one of 'circle' or 'polygon'")
        if obstacle.polygon is not None:
            problem = polygon_problem(obstacle.polygon)
            if problem:
                raise ScenarioError(path, f"{field}.polygon", problem)
    beam = spec.noise.sonar_beam_scale
    widest = max(mount.half_angle for mount in chair.sensors)
    if widest * beam >= math.pi / 2:
        raise ScenarioError(
            path, "noise.sonar_beam_scale", f"{beam} makes a beam of half-angle {widest:.3f} rad reach 90 degrees or more"
        )
    specular = spec.sonar.specular_angle * spec.noise.sonar_specular_scale
    if specular > math.pi / 2:
        raise ScenarioError(
            path, "noise.sonar_specular_scale", f"makes the specular cut-off {specular:.3f} rad, beyond 90 degrees"
        )
    previous = 0.0
    for i, event in enumerate(spec.events):
        if event.at < previous:
            raise ScenarioError(
                path, f"events[{i}].at", f"events must be in time order: {event.at} comes after {previous}"
            )
        previous = event.at
        sensor = getattr(event, "sensor", None)
        if sensor is not None and sensor >= len(chair.sensors):
            raise ScenarioError(
                path,
                f"events[{i}].sensor",
                f"sensor {sensor} does not exist: the chair has {len(chair.sensors)} sensors (0-based)",
            )


def load_scenario(path: Path | str, chair: ChairSpec) -> Scenario:
    """The validated scenario at `path` with its map (relative to the file); ScenarioError on any problem.

    `chair` is needed to check the events' sensor indices.
    """
    path = Path(path)
    spec = validate_file(ScenarioSpec, read_toml(path), path, EVENT_KINDS)
    _check_scenario(spec, chair, path)
    try:
        map_path = (path.parent / spec.map).resolve()
        found = map_path.is_file()
    except (OSError, ValueError) as err:  # a name too long, a NUL byte
        raise ScenarioError(path, "map", f"not a usable path ({err})") from None
    if not found:
        raise ScenarioError(path, "map", f"no map file at {map_path}")
    return Scenario(spec, path.resolve(), map_path, load_map(map_path))
