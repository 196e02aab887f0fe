"""The map as points for the safety checks: walls near a pose, and which echoes the map explains."""

from __future__ import annotations

import math

import numpy as np

from wheelchaird.governor import SonarMount
from wheelchaird.mapwalls import MapWalls

FRONT = SonarMount(0.8, 0.0, 0.0, 0.26)


def test_walls_near_a_pose_come_in_its_body_frame() -> None:
    walls = MapWalls(np.array([[2.0, -1.0, 2.0, 1.0]]), step_m=0.02)
    assert len(walls.points) == 101
    body = walls.near((0.0, 0.0, math.pi / 2), radius_m=5.0)  # facing +y: the wall is to the right
    assert np.allclose(body[:, 1], -2.0)
    assert len(walls.near((10.0, 0.0, 0.0), radius_m=2.0)) == 0


def test_an_echo_off_a_mapped_wall_is_explained_and_a_nearer_obstacle_is_not() -> None:
    walls = MapWalls(np.array([[2.0, -1.0, 2.0, 1.0]]))  # 1.2 m ahead of the front sensor
    body = walls.near((0.0, 0.0, 0.0), radius_m=5.0)
    assert walls.explains(body, [FRONT], [1.21], 0.1) == [True]
    assert walls.explains(body, [FRONT], [0.7], 0.1) == [False]  # a person in front of the wall
    assert walls.explains(body, [FRONT], [None], 0.1) == [False]
    assert walls.explains(np.zeros((0, 2)), [FRONT], [1.2], 0.1) == [False]


def test_a_jamb_just_outside_the_beam_at_the_estimated_pose_still_explains_its_echo() -> None:
    # a wall end 1 m ahead, 0.3 rad off the axis (the beam is +/- 0.26 rad): the chair's
    # estimate may be a few centimetres off, so the widened beam (0.36 rad) takes it
    jamb = (0.8 + math.cos(0.3), math.sin(0.3))
    walls = MapWalls(np.array([[jamb[0], jamb[1], jamb[0], jamb[1] + 1.0]]))
    body = walls.near((0.0, 0.0, 0.0), radius_m=5.0)
    assert walls.explains(body, [FRONT], [1.0], 0.1) == [True]
    assert walls.explains(body, [FRONT], [1.0], 0.1, widen_rad=0.0) == [False]
