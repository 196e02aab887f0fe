"""The emulated sonars against the paper's eq. 5 and eq. 6, and their noise, dropout, stuck and dead states."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sim_hw.chair import Pose
from sim_hw.mapfile import MapSpec
from sim_hw.scenario import ChairSpec, NoiseSpec, SonarSpec, UnmappedSpec, load_chair
from sim_hw.world import World

# The queries never divide by zero: numpy would warn, and a warning here is a bug.
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

ROOT = Path(__file__).resolve().parents[2]
QUIET = NoiseSpec(sonar_sigma=0.0)


@pytest.fixture(scope="module")
def chair() -> ChairSpec:
    return load_chair(ROOT / "config" / "chair.toml")


def eq5(pose: Pose, xci: float, yci: float, thetaci: float) -> tuple[float, float, float]:
    """The paper's eq. 5: xci to the RIGHT of the chair, yci forward."""
    x, y, theta = pose
    return (
        x + xci * math.sin(theta) + yci * math.cos(theta),
        y - xci * math.cos(theta) + yci * math.sin(theta),
        theta + thetaci,
    )


def eq6(xi: float, yi: float, pn: float, pr: float, pv: float) -> float:
    """The paper's eq. 6: distance from the sensor to the wall plane (Pn, Pr, Pv)."""
    return pv * (pr - xi * math.cos(pn) - yi * math.sin(pn))


def wall_map(pn: float, pr: float, half_length: float = 20.0) -> MapSpec:
    """One long wall: the line p . (cos Pn, sin Pn) = Pr."""
    nx, ny = math.cos(pn), math.sin(pn)
    foot = (pr * nx, pr * ny)
    a = (foot[0] - half_length * ny, foot[1] + half_length * nx)
    b = (foot[0] + half_length * ny, foot[1] - half_length * nx)
    return MapSpec(name="wall", walls=((a, b),))


CASES = [
    # pose, sensor channel, wall (Pn, Pr)
    (Pose(0.0, 0.0, 0.0), 1, (0.0, 2.0)),  # front sensor facing a wall 2 m ahead
    (Pose(0.5, -0.3, 0.1), 1, (0.0, 2.4)),  # slightly turned: normal 0.1 rad off the axis
    (Pose(1.0, 1.0, math.pi / 2 - 1.05), 0, (math.pi / 2, 3.2)),  # left sensor square to a wall
    (Pose(-1.0, 0.5, math.pi / 2 + 1.05 + 0.2), 2, (math.pi / 2, 2.5)),  # right sensor, 0.2 rad off the normal
    (Pose(2.0, 0.0, math.pi - 0.15), 3, (0.0, 4.5)),  # rear sensor, wall behind
    (Pose(0.0, 0.0, 2.0), 1, (2.0 - 0.25, 1.6)),  # arbitrary wall direction, 0.25 rad off
]


@pytest.mark.parametrize("pose,channel,plane", CASES)
def test_a_wall_in_the_beam_reads_the_eq6_distance(
    chair: ChairSpec, pose: Pose, channel: int, plane: tuple[float, float]
) -> None:
    pn, pr = plane
    mount = chair.sensors[channel]
    # The paper's mount convention: xci to the right, yci forward.
    xi, yi, thetai = eq5(pose, -mount.y, mount.x, mount.theta)
    # The normal must be inside the beam for eq. 6 to be what a sonar hears.
    toward_wall = pn if eq6(xi, yi, pn, pr, 1.0) > 0 else pn + math.pi
    assert abs(math.remainder(thetai - toward_wall, 2 * math.pi)) <= mount.half_angle
    pv = 1.0 if eq6(xi, yi, pn, pr, 1.0) > 0 else -1.0
    expected = eq6(xi, yi, pn, pr, pv)
    world = World(wall_map(pn, pr), chair, QUIET, start_pose=pose)
    # Our body-frame rotation puts the sensor where eq. 5 does.
    sx, sy, sheading = world.sonars.sensor_pose(channel, pose)
    assert (sx, sy) == pytest.approx((xi, yi), abs=1e-12)
    assert sheading == pytest.approx(thetai)
    assert world.sonar_range(channel, 3.0) == pytest.approx(expected, abs=1e-9)


def test_a_wall_seen_beyond_the_specular_angle_is_silent(chair: ChairSpec) -> None:
    # The front sensor's axis 0.9 rad off the wall normal: incidence at the
    # beam edge 0.64 > 0.5.
    world = World(wall_map(0.0, 2.0), chair, QUIET, start_pose=Pose(0.0, 0.0, 0.9))
    assert world.sonar_range(1, 3.0) is None
    lenient = World(wall_map(0.0, 2.0), chair, QUIET, start_pose=Pose(0.0, 0.0, 0.9), sonar=SonarSpec(specular_angle=0.7))
    sx, sy, _ = lenient.sonars.sensor_pose(1, lenient.pose)
    assert lenient.sonar_range(1, 3.0) == pytest.approx((2.0 - sx) / math.cos(0.9 - 0.26))


def test_a_wider_emulated_beam_reads_the_wall_normal_a_narrower_one_misses(chair: ChairSpec) -> None:
    # The front axis 0.3 rad off the wall normal: the configured 0.26 rad beam meets the wall nearest
    # along its edge, 0.04 rad off the normal; 30 % wider (0.338 rad) the normal is inside the beam.
    pose = Pose(0.0, 0.0, 0.3)
    configured = World(wall_map(0.0, 2.5), chair, QUIET, start_pose=pose)
    wider = World(wall_map(0.0, 2.5), chair, NoiseSpec(sonar_sigma=0.0, sonar_beam_scale=1.3), start_pose=pose)
    sx, _, _ = configured.sonars.sensor_pose(1, pose)
    assert configured.sonar_range(1, 3.0) == pytest.approx((2.5 - sx) / math.cos(0.3 - 0.26))
    assert wider.sonar_range(1, 3.0) == pytest.approx(2.5 - sx)
    # 30 % narrower (0.182 rad): the edge is 0.118 rad off the normal, farther.
    narrower = World(wall_map(0.0, 2.5), chair, NoiseSpec(sonar_sigma=0.0, sonar_beam_scale=0.7), start_pose=pose)
    assert narrower.sonar_range(1, 3.0) == pytest.approx((2.5 - sx) / math.cos(0.3 - 0.7 * 0.26))


def test_the_specular_scale_moves_the_cut_off(chair: ChairSpec) -> None:
    # As in the specular test above: 0.9 rad off the normal, incidence 0.64 at the beam edge.
    pose = Pose(0.0, 0.0, 0.9)
    assert World(wall_map(0.0, 2.0), chair, QUIET, start_pose=pose).sonar_range(1, 3.0) is None
    lenient = World(wall_map(0.0, 2.0), chair, NoiseSpec(sonar_sigma=0.0, sonar_specular_scale=1.3), start_pose=pose)
    sx, _, _ = lenient.sonars.sensor_pose(1, pose)
    assert lenient.sonar_range(1, 3.0) == pytest.approx((2.0 - sx) / math.cos(0.9 - 0.26))  # 0.65 rad cut-off
    # 0.65 rad off (incidence 0.39 at the beam edge): heard with the configured 0.5 rad cut-off,
    # silent with one 30 % stricter (0.35 rad).
    pose = Pose(0.0, 0.0, 0.65)
    assert World(wall_map(0.0, 2.0), chair, QUIET, start_pose=pose).sonar_range(1, 3.0) is not None
    strict = World(wall_map(0.0, 2.0), chair, NoiseSpec(sonar_sigma=0.0, sonar_specular_scale=0.7), start_pose=pose)
    assert strict.sonar_range(1, 3.0) is None


def test_the_board_range_limit_cuts_far_echoes(chair: ChairSpec) -> None:
    world = World(wall_map(0.0, 2.8), chair, QUIET)
    assert world.sonar_range(1, 3.0) == pytest.approx(2.0)
    assert world.sonar_range(1, 1.5) is None
    # The mount's own range (3 m) caps a generous board setting.
    far = World(wall_map(0.0, 4.0), chair, QUIET)
    assert far.sonar_range(1, 11.0) is None


def test_closer_than_the_ringdown_reads_the_minimum(chair: ChairSpec) -> None:
    world = World(wall_map(0.0, 0.81), chair, QUIET)
    assert world.sonar_range(1, 3.0) == pytest.approx(SonarSpec().min_range)


def test_an_unmapped_person_is_heard_and_the_nearest_surface_wins(chair: ChairSpec) -> None:
    person = UnmappedSpec(name="person", circle={"x": 2.0, "y": 0.0, "r": 0.25})
    world = World(wall_map(0.0, 3.5), chair, QUIET, unmapped=[person])
    assert world.sonar_range(1, 3.0) == pytest.approx(2.0 - 0.25 - 0.8)
    echo = world.sonars.true_echo(1, world.pose)
    assert echo is not None and echo.name == "person"


def test_noise_has_the_scenario_bias_and_sigma(chair: ChairSpec) -> None:
    world = World(wall_map(0.0, 2.8), chair, NoiseSpec(sonar_sigma=0.05, sonar_bias=0.1), seed=7)
    readings = np.array([world.sonar_range(1, 3.0) for _ in range(4000)])
    assert readings.mean() == pytest.approx(2.1, abs=0.005)
    assert readings.std() == pytest.approx(0.05, rel=0.1)


def test_the_sigma_scale_multiplies_the_noise(chair: ChairSpec) -> None:
    world = World(wall_map(0.0, 2.8), chair, NoiseSpec(sonar_sigma=0.05, sonar_sigma_scale=1.3), seed=7)
    errors = np.array([world.sonar_range(1, 3.0) for _ in range(4000)]) - 2.0
    assert abs(errors.mean()) < 0.004
    assert errors.std() == pytest.approx(0.065, rel=0.05)


def test_dropout_loses_that_share_of_echoes(chair: ChairSpec) -> None:
    world = World(wall_map(0.0, 2.8), chair, NoiseSpec(sonar_sigma=0.0, sonar_dropout=0.3), seed=7)
    readings = [world.sonar_range(1, 3.0) for _ in range(4000)]
    lost = sum(r is None for r in readings) / len(readings)
    assert lost == pytest.approx(0.3, abs=0.03)
    assert all(r == pytest.approx(2.0) for r in readings if r is not None)


def test_same_seed_same_ranges_and_channels_do_not_disturb_each_other(chair: ChairSpec) -> None:
    room = MapSpec(name="box", walls=(((-2.0, -2.0), (2.5, -2.0)), ((2.5, -2.0), (2.5, 2.0)), ((2.5, 2.0), (-2.0, 2.0)), ((-2.0, 2.0), (-2.0, -2.0))))
    noise = NoiseSpec(sonar_sigma=0.02, sonar_dropout=0.1)
    a = World(room, chair, noise, seed=5)
    b = World(room, chair, noise, seed=5)
    c = World(room, chair, noise, seed=6)
    seq_a = [a.sonar_range(ch, 3.0) for _ in range(50) for ch in range(4)]
    seq_b = [b.sonar_range(ch, 3.0) for _ in range(50) for ch in range(4)]
    seq_c = [c.sonar_range(ch, 3.0) for _ in range(50) for ch in range(4)]
    assert seq_a == seq_b
    assert seq_a != seq_c
    # Firing only channel 1 gives channel 1 the same readings as in the full sweep.
    d = World(room, chair, noise, seed=5)
    assert [d.sonar_range(1, 3.0) for _ in range(50)] == seq_a[1::4]


def test_a_stuck_sensor_repeats_its_last_range_and_a_dead_one_reports_a_fault(chair: ChairSpec) -> None:
    world = World(wall_map(0.0, 2.8), chair, NoiseSpec(sonar_sigma=0.0))
    before = world.sonar_range(1, 3.0)
    world.set_sensor_stuck(1, True)
    world.step(2.0, (0.25, 0.25))  # 0.5 m closer
    assert world.sonar_range(1, 3.0) == before
    world.set_sensor_stuck(1, False)
    assert world.sonar_range(1, 3.0) == pytest.approx(before - 0.5)
    assert world.sensor_ok(1)
    world.set_sensor_dead(1, True)
    assert not world.sensor_ok(1)
    assert world.sonar_range(1, 3.0) is None
    world.set_sensor_dead(1, False)
    assert world.sensor_ok(1)
    assert not world.sensor_ok(7)  # not fitted


def test_a_chair_standing_still_keeps_drawing_fresh_noise(chair: ChairSpec) -> None:
    # The geometry of a pose is computed once; the noise is drawn every ranging.
    world = World(wall_map(0.0, 2.8), chair, NoiseSpec(sonar_sigma=0.05), seed=3)
    readings = [world.sonar_range(1, 3.0) for _ in range(20)]
    assert len(set(readings)) == 20
    assert sum(readings) / 20 == pytest.approx(2.0, abs=0.05)
    quiet = World(wall_map(0.0, 2.8), chair, QUIET)
    assert quiet.sonar_range(1, 3.0) == pytest.approx(2.0)
    quiet.step(1.0, (0.25, 0.25))  # moved: the cached echo is not reused
    assert quiet.sonar_range(1, 3.0) == pytest.approx(1.75)
    assert quiet.sonar_range(1, 1.7) is None  # a new limit is a new question
    assert quiet.sonar_range(1, 1.8) == pytest.approx(1.75)


def test_rangings_resolved_in_one_batch_read_as_each_one_alone(chair: ChairSpec) -> None:
    # The PIC hands the world every pending reading at once (one batch of cones); the values are those
    # each reading computes by itself, fired at its own pose.
    room = MapSpec(name="box", walls=(((-2.0, -2.0), (2.5, -2.0)), ((2.5, -2.0), (2.5, 2.0)), ((2.5, 2.0), (-2.0, 2.0)), ((-2.0, 2.0), (-2.0, -2.0))))
    noise = NoiseSpec(sonar_sigma=0.02, sonar_dropout=0.1)
    batched, alone = World(room, chair, noise, seed=5), World(room, chair, noise, seed=5)
    for world in (batched, alone):
        world.place(Pose(0.3, -0.2, 0.4))
    values_batched, values_alone = [], []
    for step in range(40):
        # fired at four poses, resolved together
        fired_b, fired_a = [], []
        for turn in range(4):
            fired_b += [batched.sonar_ranging(ch, 3.0) for ch in range(len(chair.sensors))]
            fired_a += [alone.sonar_ranging(ch, 3.0) for ch in range(len(chair.sensors))]
            for world in (batched, alone):
                world.step(0.05, (0.1, 0.12 if (step + turn) % 2 else -0.05))
        batched.resolve_rangings(fired_b)
        values_batched += [r.value() for r in fired_b]
        values_alone += [r.value() for r in fired_a]
    assert values_batched == values_alone
    assert sum(v is not None for v in values_alone) > len(values_alone) // 2
