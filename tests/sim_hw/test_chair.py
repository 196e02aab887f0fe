"""The true chair's physics against the paper's eq. 1, its drift under wheel errors, its encoders."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sim_hw.chair import Chair, Pose, arc_step, wrap_angle
from sim_hw.scenario import ChairSpec, load_chair

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def spec() -> ChairSpec:
    return load_chair(ROOT / "config" / "chair.toml")


def eq1(pose: Pose, total_s: float, period_s: float, v_left: float, v_right: float, track: float) -> Pose:
    """The paper's eq. 1 with period T, applied total/T times."""
    x, y, theta = pose
    for _ in range(round(total_s / period_s)):
        v = (v_right + v_left) / 2.0
        x, y, theta = (
            x + period_s * v * math.cos(theta),
            y + period_s * v * math.sin(theta),
            theta + period_s * (v_right - v_left) / track,
        )
    return Pose(x, y, theta)


def error(a: Pose, b: Pose) -> float:
    return math.hypot(a.x - b.x, a.y - b.y)


def test_straight_line(spec: ChairSpec) -> None:
    chair = Chair(spec, Pose(1.0, 2.0, math.pi / 2))
    chair.step(5.0, 0.2, 0.2)
    assert chair.pose.x == pytest.approx(1.0)
    assert chair.pose.y == pytest.approx(3.0)
    assert chair.pose.theta == pytest.approx(math.pi / 2)


def test_exact_arc_is_eq1_in_the_limit_of_small_periods(spec: ChairSpec) -> None:
    start = Pose(-1.0, 0.5, 0.3)
    v_left, v_right = 0.15, 0.25
    chair = Chair(spec, start)
    chair.step(10.0, v_left, v_right)  # one step: the exact arc
    errors = [error(eq1(start, 10.0, period, v_left, v_right, spec.drive.track_m), chair.pose) for period in (1.0, 0.1, 0.01, 0.001)]
    # Eq. 1 is Euler: its error shrinks tenfold with the period and vanishes.
    for coarse, fine in zip(errors, errors[1:]):
        assert fine < coarse / 8.0
    assert errors[-1] < 1e-3
    # Heading: exact in both (constant turn rate).
    assert chair.pose.theta == pytest.approx(wrap_angle(0.3 + 10.0 * 0.1 / spec.drive.track_m))


def test_one_long_step_equals_many_short_ones(spec: ChairSpec) -> None:
    one = Chair(spec, Pose(0.0, 0.0, 0.0))
    many = Chair(spec, Pose(0.0, 0.0, 0.0))
    one.step(4.0, -0.1, 0.22)
    for _ in range(400):
        many.step(0.01, -0.1, 0.22)
    assert error(one.pose, many.pose) < 1e-9
    assert math.remainder(one.pose.theta - many.pose.theta, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_arc_step_is_the_circle_and_tends_to_the_line() -> None:
    # A quarter circle of radius 2 from the origin heading +x ends at (2, 2) heading +y.
    pose = arc_step(Pose(0.0, 0.0, 0.0), math.pi, 1.0, 0.5)
    assert pose.x == pytest.approx(2.0, abs=1e-12)
    assert pose.y == pytest.approx(2.0, abs=1e-12)
    assert pose.theta == pytest.approx(math.pi / 2)
    # Against the centre-of-rotation form R (sin θ1 - sin θ0), -R (cos θ1 - cos θ0).
    start = Pose(0.3, -0.2, 1.0)
    pose = arc_step(start, 0.7, 0.25, -0.4)
    radius = 0.25 / -0.4
    end = 1.0 - 0.4 * 0.7
    assert pose.x == pytest.approx(0.3 + radius * (math.sin(end) - math.sin(1.0)), abs=1e-12)
    assert pose.y == pytest.approx(-0.2 - radius * (math.cos(end) - math.cos(1.0)), abs=1e-12)
    # Vanishing turn rates give the straight line, continuously.
    straight = arc_step(Pose(0.0, 0.0, 1.0), 0.02, 0.25, 0.0)
    assert straight.x == pytest.approx(0.005 * math.cos(1.0), abs=1e-15)
    for omega in (1e-6, 1e-9, 1e-12):
        nearly = arc_step(Pose(0.0, 0.0, 1.0), 0.02, 0.25, omega)
        assert abs(nearly.x - straight.x) + abs(nearly.y - straight.y) < 0.005 * omega * 0.02


def ramp(chair: Chair, step_s: float, start: tuple[float, float], end: tuple[float, float], total_s: float) -> None:
    """Drive a linear ramp of the wheel speeds, each step at its mean speed (as the emulator does)."""
    n = round(total_s / step_s)
    for k in range(n):
        a, b = k / n, (k + 1) / n
        mean = [s + (e - s) * (a + b) / 2.0 for s, e in zip(start, end)]
        chair.step(step_s, mean[0], mean[1])


@pytest.mark.parametrize("start,end", [((0.1, 0.2), (0.25, 0.0)), ((0.25, 0.0), (0.0, 0.25))])
def test_ramps_in_mean_speed_steps_converge_quadratically(
    spec: ChairSpec, start: tuple[float, float], end: tuple[float, float]
) -> None:
    # A full-rate ramp (0.25 m/s^2) that changes the curvature for 1 s, the
    # hardest case for constant-speed steps; reference: 0.1 ms steps.
    reference = Chair(spec, Pose(0.0, 0.0, 0.0))
    ramp(reference, 0.0001, start, end, 1.0)
    errors = {}
    for step_s in (0.1, 0.02):
        chair = Chair(spec, Pose(0.0, 0.0, 0.0))
        ramp(chair, step_s, start, end, 1.0)
        errors[step_s] = error(chair.pose, reference.pose)
        # Mean speeds make the wheel angles, hence heading and encoders, exact.
        assert chair.pose.theta == pytest.approx(reference.pose.theta, abs=1e-12)
        assert all(abs(a - b) <= 1 for a, b in zip(chair.encoder_counts(), reference.encoder_counts()))
    # Second order in the step: 5x shorter steps, ~25x smaller error.
    assert errors[0.02] < errors[0.1] / 15.0
    # At the emulator's 20 ms: a few micrometres per second of ramping.
    assert errors[0.02] < 1e-5


def test_wheel_radius_error_makes_a_straight_command_curve(spec: ChairSpec) -> None:
    # Left tyre 1 % larger: the left side covers 1 % more ground; the chair turns right.
    chair = Chair(spec, Pose(0.0, 0.0, 0.0), wheel_radius_error=(0.01, 0.0))
    chair.step(20.0, 0.2, 0.2)
    v_left, v_right = 0.2 * 1.01, 0.2
    expected_theta = 20.0 * (v_right - v_left) / spec.drive.track_m
    assert chair.pose.theta == pytest.approx(expected_theta)
    assert chair.pose.theta < 0.0
    radius = (v_left + v_right) / 2.0 / ((v_right - v_left) / spec.drive.track_m)
    assert chair.pose.y == pytest.approx(-radius * (math.cos(expected_theta) - 1.0))
    # ... while the encoders (which count wheel turns) say both wheels went the same way.
    left, right = chair.encoder_counts()
    assert left == right


def test_odometry_from_the_encoders_drifts_by_the_tyre_error(spec: ChairSpec) -> None:
    chair = Chair(spec, Pose(0.0, 0.0, 0.0), wheel_radius_error=(0.02, 0.02))
    chair.step(10.0, 0.25, 0.25)
    counts = chair.encoder_counts()[0]
    odometry_m = counts / spec.drive.encoder_counts_per_rev * 2 * math.pi * spec.drive.wheel_radius_m
    assert odometry_m == pytest.approx(2.5, abs=1e-3)
    assert chair.pose.x == pytest.approx(2.5 * 1.02)


def test_track_error_changes_the_turn_rate(spec: ChairSpec) -> None:
    chair = Chair(spec, Pose(0.0, 0.0, 0.0), track_error=0.05)
    chair.step(1.0, -0.1, 0.1)
    assert chair.pose.theta == pytest.approx(0.2 / (spec.drive.track_m * 1.05))
    assert chair.pose.x == pytest.approx(0.0) and chair.pose.y == pytest.approx(0.0)


def test_encoders_count_wheel_revolutions_floored_without_loss(spec: ChairSpec) -> None:
    circumference = 2 * math.pi * spec.drive.wheel_radius_m
    chair = Chair(spec, Pose(0.0, 0.0, 0.0))
    chair.step(1.0, circumference, -circumference / 2.0)
    assert chair.encoder_counts() == (4096, -2048)
    # Many tiny steps, each far below one count, add up: nothing is lost to rounding.
    slow = Chair(spec, Pose(0.0, 0.0, 0.0))
    per_step_counts = 0.3
    speed = per_step_counts / 4096 * circumference / 0.001
    for _ in range(10_000):
        slow.step(0.001, speed, -speed)
    assert slow.encoder_counts() in {(3000, -3000), (2999, -3000), (3000, -3001)}
    # Quantised: a third of a count reads 0; backwards a third reads -1 (floor).
    tiny = Chair(spec, Pose(0.0, 0.0, 0.0))
    tiny.step(0.001, speed, -speed)
    assert tiny.encoder_counts() == (0, -1)


def test_bad_steps_are_refused(spec: ChairSpec) -> None:
    chair = Chair(spec, Pose(0.0, 0.0, 0.0))
    with pytest.raises(ValueError):
        chair.step(-0.1, 0.0, 0.0)
    with pytest.raises(ValueError):
        chair.step(0.1, math.nan, 0.0)
    assert chair.pose == Pose(0.0, 0.0, 0.0)


def test_wrap_angle() -> None:
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(-7.0) == pytest.approx(-7.0 + 2 * math.pi)
