"""The map as points for the safety checks: walls near a pose, and which echoes the map explains."""

from __future__ import annotations

import math

import numpy as np
import pytest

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


def test_an_explained_echo_is_placed_where_it_was_heard_on_the_mapped_bearing() -> None:
    jamb = (0.8 + math.cos(0.2), math.sin(0.2))  # a wall end 1 m out, 0.2 rad left of the front beam
    walls = MapWalls(np.array([[jamb[0], jamb[1], jamb[0], jamb[1] + 1.0]]))
    body = walls.near((0.0, 0.0, 0.0), radius_m=5.0)
    explained, at = walls.explains_at(body, [FRONT, FRONT], [0.93, 0.5], 0.1)
    assert explained == [True, False] and at.shape == (1, 2)  # one row per explained echo
    assert math.hypot(at[0, 0] - 0.8, at[0, 1]) == pytest.approx(0.93)  # at the range read ...
    assert math.atan2(at[0, 1], at[0, 0] - 0.8) == pytest.approx(0.2, abs=0.02)  # ... on the jamb's bearing


def test_the_governor_never_trusts_an_explained_wall_farther_than_it_was_heard() -> None:
    """A door run collided (door090-along-partition-n seed 3005): the estimate a few cm and
    hundredths of a radian off placed the mapped jamb farther than the sonar heard it, and the
    governor, checking only the mapped surface for an explained echo, let the chair creep on."""
    from wheelchaird.governor import Footprint, Governor, GovernorSettings

    walls = MapWalls(np.array([[0.8 + 0.30, -1.0, 0.8 + 0.30, 1.0]]))  # mapped 0.30 m ahead of the front
    body = walls.near((0.0, 0.0, 0.0), radius_m=3.0)
    heard = [0.21]  # the wall really stands 0.21 m ahead: inside the 0.25 m stopping distance
    explained, at = walls.explains_at(body, [FRONT], heard, 0.1)
    assert explained == [True]

    def governed(points: np.ndarray) -> bool:
        g = Governor(GovernorSettings(), Footprint(1.1, 0.65, 0.3), 0.56, [FRONT])
        g.reset(0.06, 0.06)
        return g.apply(0.06, 0.06, heard, points, explained).stopped

    assert not governed(body)  # the mapped surface alone lets the chair on (what the cycle did before)
    assert governed(np.concatenate([body, at]))  # with where the echo was heard, it stops
