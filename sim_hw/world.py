"""The emulated world the boards sense: the true chair among walls, furniture and unmapped obstacles.

`World` is what the emulator loop advances (`step`) and what the boards read:
it implements the CB405's plant (encoders, joystick, e-stop, battery, motor
fault) and the PIC's plant (sonar ranges, sensor health) structurally. The
joystick, e-stop, motor fault, battery and the sensors' stuck/dead state are
plain settable state that the scenario's events toggle. Collisions are
checked after every step, cheaply: the exact footprint clearance is
recomputed only when the chair may have moved far enough to use it up, and
the first surface touched is latched in `collided`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from sim_hw.chair import Chair, Pose
from sim_hw.geometry import Footprint, Surfaces, build_surfaces, footprint_clearance
from sim_hw.mapfile import MapSpec
from sim_hw.scenario import ChairSpec, NoiseSpec, Scenario, ScenarioError, SonarSpec, UnmappedSpec
from sim_hw.sonar import Ranging, SonarArray

# A 24 V system of two 12 V AGM batteries, charged, at rest (about 2.12 V a cell).
DEFAULT_BATTERY_MV = 25_400
_TAU = 2.0 * math.pi


def _closed(points: Sequence[tuple[float, float]], name: str) -> list[tuple[tuple[float, float], tuple[float, float], str]]:
    return [(points[i], points[(i + 1) % len(points)], name) for i in range(len(points))]


def world_surfaces(world_map: MapSpec, unmapped: Sequence[UnmappedSpec] = ()) -> Surfaces:
    """All surfaces of a map plus unmapped obstacles; walls are named like the map field, ``walls[3]``."""
    segments: list[tuple[tuple[float, float], tuple[float, float], str]] = [
        (a, b, f"walls[{i}]") for i, (a, b) in enumerate(world_map.walls)
    ]
    for polygon in world_map.polygons:
        segments += _closed(polygon.points, polygon.name)
    circles: list[tuple[float, float, float, str]] = []
    for obstacle in unmapped:
        if obstacle.circle is not None:
            circles.append((obstacle.circle.x, obstacle.circle.y, obstacle.circle.r, obstacle.name))
        elif obstacle.polygon is not None:
            segments += _closed(obstacle.polygon, obstacle.name)
    return build_surfaces(segments, circles)


class World:
    """The true chair in its world; the boards' plant. All state changes go through the methods below."""

    def __init__(
        self,
        world_map: MapSpec,
        chair_spec: ChairSpec,
        noise: NoiseSpec = NoiseSpec(),
        unmapped: Sequence[UnmappedSpec] = (),
        start_pose: Pose | tuple[float, float, float] = Pose(0.0, 0.0, 0.0),
        seed: int = 0,
        sonar: SonarSpec = SonarSpec(),
    ) -> None:
        self.map = world_map
        self.chair_spec = chair_spec
        self.noise = noise
        self.surfaces = world_surfaces(world_map, unmapped)
        fp = chair_spec.footprint
        self.footprint = Footprint(fp.length - fp.axle_to_back, fp.axle_to_back, fp.width / 2.0)
        # Any footprint point moves at most |translation| + reach * |rotation|.
        self._reach_m = self.footprint.reach
        self.chair = Chair(
            chair_spec,
            Pose(*start_pose),
            (noise.wheel_radius_error.left, noise.wheel_radius_error.right),
            noise.track_error,
        )
        self.sonars = SonarArray(chair_spec.sensors, self.surfaces, noise, sonar, seed)
        self._joystick = (0.0, 0.0)
        self._estop = False
        self._motor_fault = False
        # +1 at every change of the joystick, the e-stop or the motor fault (the CB405's inputs): a board
        # that sampled them at this count need not read them again
        self.inputs_version = 0
        self._battery_mv = DEFAULT_BATTERY_MV
        self._bus_fault = False
        self.collided: str | None = None
        self._budget_m = -1.0  # clearance left before an exact check is due
        # The last step that moved the chair: (pose before, pose after, the most any footprint point moved).
        self._check_collision()

    @classmethod
    def from_scenario(cls, scenario: Scenario, chair_spec: ChairSpec) -> World:
        """The world of a loaded scenario; ScenarioError if the chair starts touching something."""
        spec = scenario.spec
        world = cls(
            scenario.map,
            chair_spec,
            spec.noise,
            spec.unmapped,
            Pose(spec.start.x, spec.start.y, spec.start.theta),
            spec.seed,
            spec.sonar,
        )
        if world.collided is not None:
            raise ScenarioError(scenario.path, "start", f"the chair's footprint there touches {world.collided!r}")
        return world

    # Motion -----------------------------------------------------------------------

    @property
    def pose(self) -> Pose:
        """The chair's true pose."""
        return self.chair.pose

    def place(self, pose: Pose | tuple[float, float, float]) -> None:
        """Put the chair at `pose` (tests, benchmarks); the encoders keep their counts; collision re-checked."""
        self.chair.place(Pose(*pose))
        self._check_collision()

    def step(self, dt: float, wheels: tuple[float, float]) -> tuple[Pose, Pose, float] | None:
        """Advance `dt` s with the wheels at (left, right) m/s as the CB405 drives them (configured terms).

        Pass the mean wheel speed over the step when the board is ramping.
        Then checks for a collision (latched in `collided`). Returns the step's
        motion (pose before, pose after, the most any footprint point
        moved), or None when the chair stood still.
        """
        chair = self.chair
        before = chair._pose  # chair.pose (the property, skipped: this runs every physics step)
        after = chair.step(dt, wheels[0], wheels[1])
        if after is before:  # standing still (or dt = 0)
            return None
        x0, y0, theta0 = before
        x1, y1, theta1 = after
        dtheta = abs(math.remainder(theta1 - theta0, _TAU))
        moved = math.hypot(x1 - x0, y1 - y0) + self._reach_m * dtheta
        motion = (before, after, moved)
        self._budget_m -= moved
        if self._budget_m <= 0.0:
            self._check_collision()
        return motion

    def _check_collision(self) -> None:
        clearance, name = footprint_clearance(self.surfaces, self.footprint, self.chair.pose)
        self._budget_m = clearance
        if clearance <= 0.0 and self.collided is None:
            self.collided = name

    def collision(self) -> str | None:
        """Name of the surface the footprint touches now, or None."""
        clearance, name = footprint_clearance(self.surfaces, self.footprint, self.chair.pose)
        return name if clearance <= 0.0 else None

    def min_clearance(self) -> float:
        """Distance (m) from the footprint to the nearest surface now; 0 when touching."""
        return footprint_clearance(self.surfaces, self.footprint, self.chair.pose)[0]

    def nearest_surface(self) -> tuple[float, str]:
        """(clearance m, name) of the surface nearest the footprint now."""
        return footprint_clearance(self.surfaces, self.footprint, self.chair.pose)

    # CB405 plant --------------------------------------------------------------------

    def encoder_counts(self) -> tuple[int, int]:
        """Cumulative (left, right) encoder counts, unbounded ints."""
        return self.chair.encoder_counts()

    def joystick(self) -> tuple[float, float]:
        """Joystick deflection (x right, y forward), each -1..1."""
        return self._joystick

    def estop_pressed(self) -> bool:
        """Whether the emergency-stop button is pressed."""
        return self._estop

    def battery_mv(self) -> int:
        """Battery voltage, mV."""
        return self._battery_mv

    def motor_fault(self) -> bool:
        """Whether the power module reports a motor fault."""
        return self._motor_fault

    def set_joystick(self, x: float, y: float) -> None:
        """Deflect the joystick (clamped to -1..1; NaN is refused)."""
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"joystick deflection must be finite, got ({x}, {y})")
        self._joystick = (min(1.0, max(-1.0, x)), min(1.0, max(-1.0, y)))
        self.inputs_version += 1

    def set_estop(self, pressed: bool) -> None:
        """Press or release the emergency stop."""
        self._estop = bool(pressed)
        self.inputs_version += 1

    def set_motor_fault(self, fault: bool) -> None:
        """Raise or clear the power module's fault."""
        self._motor_fault = bool(fault)
        self.inputs_version += 1

    def set_battery_mv(self, mv: int) -> None:
        """Set the battery voltage, mV (0..65535)."""
        if not 0 <= mv <= 0xFFFF:
            raise ValueError(f"battery voltage must be 0..65535 mV, got {mv}")
        self._battery_mv = int(mv)

    # PIC plant ------------------------------------------------------------------------

    @property
    def sensor_count(self) -> int:
        """Number of sonars fitted (the chair's sensor list)."""
        return len(self.chair_spec.sensors)

    def sonar_range(self, channel: int, max_range_m: float) -> float | None:
        """One ranging of sonar `channel` now: metres, None = no echo within max_range_m."""
        return self.sonars.range(channel, self.chair.pose, max_range_m)

    def sonar_ranging(self, channel: int, max_range_m: float) -> Ranging:
        """One ranging of sonar `channel` fired now, its geometry left until `.value()` is asked for."""
        return self.sonars.ranging(channel, self.chair._pose, max_range_m)  # chair.pose, without the property

    def resolve_rangings(self, rangings: Sequence[Ranging]) -> None:
        """Compute the pending rangings' values in one batch of cone queries (the PIC reading them all)."""
        Ranging.resolve(rangings)

    def sensor_ok(self, channel: int) -> bool:
        """False when sonar `channel` is dead (the PIC reports 0xFFFF) or not fitted."""
        dead = self.sonars.dead  # one per sonar fitted (the chair's sensor list): sensor_count, without the property
        return 0 <= channel < len(dead) and not dead[channel]

    def bus_fault(self) -> bool:
        """Whether the SRF08s' I2C bus is failing (the PIC raises STATUS.BUS_FAULT)."""
        return self._bus_fault

    def set_bus_fault(self, fault: bool) -> None:
        """Make the sonar bus fail or recover."""
        self._bus_fault = bool(fault)

    def _channel(self, channel: int) -> int:
        if not 0 <= channel < self.sensor_count:
            raise IndexError(f"no sonar {channel}: the chair has {self.sensor_count} (0-based)")
        return channel

    def set_sensor_stuck(self, channel: int, stuck: bool) -> None:
        """A stuck sonar repeats its last range (event `sensor_stuck`)."""
        self.sonars.stuck[self._channel(channel)] = bool(stuck)

    def set_sensor_dead(self, channel: int, dead: bool) -> None:
        """A dead sonar reports a fault (event `sensor_dead`)."""
        self.sonars.dead[self._channel(channel)] = bool(dead)

    def true_range(self, channel: int) -> float | None:
        """The noise-free range sonar `channel` would measure now, up to its mount's max range."""
        echo = self.sonars.true_echo(channel, self.chair.pose)
        return None if echo is None else echo.range_m
