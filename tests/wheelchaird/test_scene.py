"""The screen's picture of the map, the echoes as world points, the mode in words."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from wheelchaird.chairconfig import load_chair
from wheelchaird.mapfile import load_map
from wheelchaird.scene import describe, echo_points, map_picture

ROOT = Path(__file__).resolve().parents[2]
CHAIR = load_chair(ROOT / "config" / "chair.toml")


def test_map_picture_has_every_wall_polygon_and_the_chair() -> None:
    building = load_map(ROOT / "config" / "maps" / "cluttered-hall.toml")
    picture = map_picture(building, CHAIR)
    assert len(picture["walls"]) == len(building.walls)
    assert len(picture["polygons"]) == len(building.polygons)
    xs = [p[0] for w in picture["walls"] for p in w]
    assert picture["bounds"][0] == min(xs) and picture["bounds"][2] == max(xs)
    assert picture["footprint"]["length"] == CHAIR.footprint.length
    assert [s["name"] for s in picture["sensors"]] == [s.name for s in CHAIR.sensors]


def test_echo_points_lie_on_each_sensor_axis_at_the_pose() -> None:
    ranges = [1.0] + [None] * (len(CHAIR.sensors) - 1)
    mount = CHAIR.sensors[0]
    (point,) = echo_points((2.0, 3.0, math.pi / 2), CHAIR, ranges)
    # body (mx + cos t, my + sin t) turned by 90 degrees, then moved to (2, 3)
    bx, by = mount.x + math.cos(mount.theta), mount.y + math.sin(mount.theta)
    assert point == pytest.approx([2.0 - by, 3.0 + bx])
    assert echo_points(None, CHAIR, ranges) == []
    assert echo_points((0.0, 0.0, math.nan), CHAIR, ranges) == []


@pytest.mark.parametrize(
    ("mode", "reason", "words"),
    [
        ("seek", None, "Going to the goal (2.0, 0.5)"),
        ("manual", "joystick", "Manual: joystick"),
        ("fault", "pic not answering (2 transactions in a row)", "Stopped: the PIC board is not answering"),
        ("fault", "cb405 not answering (3 transactions in a row)", "Stopped: the CB405 board is not answering"),
        ("stopped", "user stop", "Stopped: stop was pressed"),
        ("stopped", "estop", "Stopped: the emergency stop is pressed"),
        ("fault", "sonar 2 stale (age 1500 ms)", "Stopped: sonar 2 stale (age 1500 ms)"),
    ],
)
def test_describe_says_the_mode_in_words(mode: str, reason: str | None, words: str) -> None:
    assert describe(mode, reason, (2.0, 0.5)) == words
