"""The world as the boards and the emulator loop see it: plant interfaces, collisions, determinism."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sim_hw.chair import Pose
from sim_hw.mapfile import MapSpec
from sim_hw.scenario import ChairSpec, NoiseSpec, WheelRadiusError, load_chair, load_scenario
from sim_hw.world import World

ROOT = Path(__file__).resolve().parents[2]
ROOM = MapSpec(
    name="room",
    walls=(((-2.0, -2.0), (4.0, -2.0)), ((4.0, -2.0), (4.0, 2.0)), ((4.0, 2.0), (-2.0, 2.0)), ((-2.0, 2.0), (-2.0, -2.0))),
)


@pytest.fixture(scope="module")
def chair() -> ChairSpec:
    return load_chair(ROOT / "config" / "chair.toml")


def drive(world: World, seconds: float, wheels: tuple[float, float], step_s: float = 0.02) -> None:
    for _ in range(round(seconds / step_s)):
        world.step(step_s, wheels)


def test_the_world_offers_both_plants(chair: ChairSpec) -> None:
    world = World(ROOM, chair)
    assert world.encoder_counts() == (0, 0)
    assert world.joystick() == (0.0, 0.0)
    assert world.estop_pressed() is False
    assert world.motor_fault() is False
    assert isinstance(world.battery_mv(), int) and 24_000 <= world.battery_mv() <= 26_000
    assert world.sensor_count == 6
    assert all(world.sensor_ok(ch) for ch in range(6))
    assert world.sonar_range(3, 3.0) == pytest.approx(1.7, abs=0.05)  # the rear sonar, 1 cm noise
    assert world.sonar_range(1, 3.0) is None  # the end wall is 3.2 m ahead of the front sonar


def test_settable_state_is_what_the_boards_read(chair: ChairSpec) -> None:
    world = World(ROOM, chair)
    world.set_joystick(0.3, -1.5)
    assert world.joystick() == (0.3, -1.0)
    world.set_estop(True)
    world.set_motor_fault(True)
    world.set_battery_mv(21_500)
    assert world.estop_pressed() and world.motor_fault() and world.battery_mv() == 21_500
    with pytest.raises(ValueError):
        world.set_joystick(math.nan, 0.0)
    with pytest.raises(ValueError):
        world.set_battery_mv(70_000)
    assert world.joystick() == (0.3, -1.0)
    assert world.bus_fault() is False
    world.set_bus_fault(True)
    assert world.bus_fault() is True
    with pytest.raises(IndexError):
        world.set_sensor_dead(-1, True)  # not the last sensor by Python's negative index
    with pytest.raises(IndexError):
        world.set_sensor_stuck(6, True)


def test_driving_moves_the_chair_and_counts_the_encoders(chair: ChairSpec) -> None:
    world = World(ROOM, chair)
    drive(world, 4.0, (0.25, 0.25))
    assert world.pose.x == pytest.approx(1.0)
    revs = 1.0 / (2 * math.pi * chair.drive.wheel_radius_m)
    left, right = world.encoder_counts()
    assert left == right == math.floor(revs * chair.drive.encoder_counts_per_rev + 1e-9)


def test_driving_into_a_wall_is_a_latched_collision(chair: ChairSpec) -> None:
    world = World(ROOM, chair)
    assert world.collided is None and world.collision() is None
    touched_at = None
    for k in range(1000):
        world.step(0.02, (0.25, 0.25))
        if world.collided is not None:
            touched_at = world.pose.x
            break
        # The cheap check never misses what the exact one sees.
        assert world.collision() is None
    assert world.collided == "walls[1]"
    # Front at x = 4.0 means the axle at 3.2; detected within one 5 mm step.
    assert touched_at == pytest.approx(3.2, abs=0.006)
    drive(world, 2.0, (-0.25, -0.25))
    assert world.collision() is None
    assert world.collided == "walls[1]"


def test_placing_the_chair_rechecks_collisions(chair: ChairSpec) -> None:
    world = World(ROOM, chair)
    world.place((3.5, 0.0, 0.0))
    assert world.collided == "walls[1]"
    fresh = World(ROOM, chair)
    fresh.place((3.0, 0.0, 0.0))  # 0.2 m from the wall: the next small step must not miss it
    fresh.step(0.1, (2.5, 2.5))  # 0.25 m in one step
    assert fresh.collided == "walls[1]"


def test_clearance_tracks_the_nearest_surface(chair: ChairSpec) -> None:
    world = World(ROOM, chair)
    # The sides are 2 - 0.325 from the long walls (the back is 1.7 from its wall).
    assert world.min_clearance() == pytest.approx(2.0 - 0.325)
    assert world.nearest_surface()[1] in {"walls[0]", "walls[2]"}
    drive(world, 10.0, (0.25, 0.25))  # to x = 2.5: the front at 3.3, 0.7 from the end wall
    assert world.min_clearance() == pytest.approx(0.7)
    assert world.nearest_surface()[1] == "walls[1]"


def test_an_unmapped_obstacle_is_collided_with(chair: ChairSpec, tmp_path: Path) -> None:
    scenario = load_scenario(ROOT / "config" / "scenarios" / "paper-exp1.toml", chair)
    world = World.from_scenario(scenario, chair)
    # Straight up x = 1.5: the carton (x 1.7..2.3) is in the way of the right side.
    drive(world, 20.0, (0.25, 0.25))
    assert world.collided == "carton"


def test_wheel_errors_make_the_truth_leave_the_odometry(chair: ChairSpec) -> None:
    noise = NoiseSpec(sonar_sigma=0.0, wheel_radius_error=WheelRadiusError(left=0.01, right=-0.01))
    world = World(ROOM, chair, noise, start_pose=Pose(-1.0, 0.0, 0.0))
    drive(world, 8.0, (0.25, 0.25))
    left, right = world.encoder_counts()
    assert left == right  # the encoders say: straight ahead
    assert world.pose.theta < -0.05  # the chair curved right
    assert world.pose.y < -0.05


def test_same_scenario_and_seed_give_the_same_world(chair: ChairSpec) -> None:
    scenario = load_scenario(ROOT / "config" / "scenarios" / "paper-fig12.toml", chair)

    def run() -> list:
        world = World.from_scenario(scenario, chair)
        out = []
        for k in range(100):
            world.step(0.05, (0.1 + 0.001 * k, 0.15))
            out.append((world.pose, world.encoder_counts(), world.sonar_range(k % 4, 3.0)))
        return out

    assert run() == run()


@pytest.mark.parametrize("protocol_name", ["Cb405Plant", "PicPlant"])
def test_world_has_every_method_of_the_boards_plants_with_their_parameters(chair: ChairSpec, protocol_name: str) -> None:
    import inspect

    from sim_hw import plant

    protocol = getattr(plant, protocol_name)
    world = World(ROOM, chair)
    methods = [name for name, value in vars(protocol).items() if callable(value) and not name.startswith("_")]
    assert methods
    for name in methods:
        wanted = list(inspect.signature(getattr(protocol, name)).parameters)[1:]
        have = list(inspect.signature(getattr(world, name)).parameters)
        assert have == wanted, f"World.{name}{have} vs {protocol_name}.{name}{wanted}"
