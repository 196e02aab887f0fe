"""Old sonar readings brought to the present, and drawn from where their sensor fired."""

from __future__ import annotations

import math

import pytest

from wheelchaird.governor import SonarMount
from wheelchaird.sonar_age import MIN_RANGE_M, fired_from, to_present

FRONT = SonarMount(0.8, 0.0, 0.0, 0.26)
LEFT = SonarMount(0.75, 0.3, 1.05, 0.26)
REAR = SonarMount(-0.3, 0.0, math.pi, 0.26)


def test_a_chair_closing_in_reads_nearer_now_and_one_backing_away_farther() -> None:
    # 0.4 s old at 0.25 m/s straight on: the wall ahead is 0.1 m nearer than read
    assert to_present([1.0], [0.4], [FRONT], 0.25, 0.0)[0] == pytest.approx(0.9)
    assert to_present([1.0], [0.4], [REAR], 0.25, 0.0)[0] == pytest.approx(1.1)
    # a side sensor at 60 degrees closes at v cos 60
    assert to_present([1.0], [0.4], [LEFT], 0.25, 0.0)[0] == pytest.approx(1.0 - 0.4 * 0.25 * math.cos(1.05))
    # no echo stays no echo; a fresh reading is unchanged; never below the ring-down floor
    assert to_present([None, 1.0], [0.4, 0.0], [FRONT, FRONT], 0.25, 0.0) == [None, 1.0]
    assert to_present([0.05], [0.4], [FRONT], 0.25, 0.0) == [MIN_RANGE_M]


def test_turning_on_the_spot_moves_a_corner_sensor_along_its_beam() -> None:
    corner = SonarMount(0.8, 0.3, 0.0, 0.26)  # looks ahead from the front-left corner
    # turning right on the spot the left corner moves forward (its velocity is -omega * y ahead)
    assert to_present([1.0], [0.5], [corner], 0.0, -0.4)[0] == pytest.approx(1.0 - 0.5 * 0.4 * 0.3)


def test_fired_from_places_the_sensor_where_it_was_and_the_echo_where_it_is() -> None:
    # 0.4 s ago at 0.25 m/s straight: the front sensor was 0.1 m behind where it is now
    (then,) = fired_from([FRONT], [0.4], 0.25, 0.0)
    assert (then.x, then.y, then.theta) == pytest.approx((0.7, 0.0, 0.0))
    # an echo read then at r lies now at (then.x + r, 0): the same point as to_present's r - 0.1
    assert then.x + 1.0 == pytest.approx(FRONT.x + to_present([1.0], [0.4], [FRONT], 0.25, 0.0)[0])
    # turning on the spot by d: the sensor's pose then is rotated back by d about the axle
    (turned,) = fired_from([FRONT], [0.5], 0.0, 0.4)
    d = 0.2
    assert (turned.x, turned.y, turned.theta) == pytest.approx((0.8 * math.cos(d), -0.8 * math.sin(d), -d))
    # an arc from there, seen now: a point straight ahead of the sensor then
    px = turned.x + 1.0 * math.cos(turned.theta)
    py = turned.y + 1.0 * math.sin(turned.theta)
    # was straight ahead of the sensor then; the chair turned left since, so it is now to the right
    assert py < 0.0 and math.hypot(px - turned.x, py - turned.y) == pytest.approx(1.0)
    # age zero or unknown speeds: the mount as mounted
    assert fired_from([FRONT], [0.0], 0.25, 0.1) == [FRONT]
    assert fired_from([FRONT], [0.4], math.nan, 0.0) == [FRONT]
