"""The escape of a parked chair: governor-checked slow motions, persistent, and only when refused."""

from __future__ import annotations

import math

import numpy as np

from wheelchaird.escape import Escape
from tests.wheelchaird.governor_spy import ramp_starts
from wheelchaird.governor import Footprint, Governor, GovernorResult, GovernorSettings, SonarMount

FOOTPRINT = Footprint(length=1.1, width=0.65, axle_to_back=0.3)
SONARS = [SonarMount(0.75, 0.30, 1.05, 0.26), SonarMount(0.80, 0.0, 0.0, 0.26),
          SonarMount(0.75, -0.30, -1.05, 0.26), SonarMount(-0.30, 0.0, math.pi, 0.26)]
FAR = [None, None, None, None]
REFUSED = GovernorResult(0.0, 0.0, "obstacle within the stopping travel (sensor 1)", stopped=True)


def _escape() -> Escape:
    return Escape(Governor(GovernorSettings(), FOOTPRINT, 0.56, SONARS))


def test_nothing_happens_before_three_refused_cycles_or_for_other_stops() -> None:
    esc = _escape()
    none = np.zeros((0, 2))
    for _ in range(2):
        assert esc.apply(REFUSED, FAR, none, 0.5, sure=True) == (REFUSED, False)
    moved, escaped = esc.apply(REFUSED, FAR, none, 0.5, sure=True)
    assert escaped and moved.left_m_s < 0 < moved.right_m_s  # turning towards the route (left)
    nan = GovernorResult(0.0, 0.0, "non-finite command", stopped=True)
    assert esc.apply(nan, FAR, none, 0.5, sure=True) == (nan, False)  # and the count starts again
    assert esc.refused_cycles == 0


def test_no_escape_while_unsure_or_disabled() -> None:
    none = np.zeros((0, 2))
    for esc, sure in ((_escape(), False), (Escape(Governor(GovernorSettings(), FOOTPRINT, 0.56, SONARS),
                                                  enabled=False), True)):
        for _ in range(5):
            assert esc.apply(REFUSED, FAR, none, 0.5, sure=sure) == (REFUSED, False)


def test_the_move_that_got_through_is_tried_first_next_time() -> None:
    # something just outside the front-left corner: the left turn (towards the route)
    # is refused, the straight creep forward is not; next cycle the creep comes first
    esc = _escape()
    corner = np.array([FOOTPRINT.front_x, FOOTPRINT.width / 2])
    angle = math.atan2(corner[1], corner[0]) + 0.15
    point = np.hypot(*corner) * np.array([[math.cos(angle), math.sin(angle)]])
    for _ in range(2):
        esc.apply(REFUSED, FAR, point, 0.5, sure=True)
    first, escaped = esc.apply(REFUSED, FAR, point, 0.5, sure=True)
    assert escaped and first.left_m_s == first.right_m_s > 0  # the creep forward
    esc.governor.reset()
    again, _ = esc.apply(REFUSED, FAR, np.zeros((0, 2)), 0.5, sure=True)
    assert again.left_m_s == again.right_m_s > 0  # still the creep, though the turn is free now


def test_each_move_is_judged_from_the_motion_the_wheels_are_in_not_from_rest() -> None:
    """The refusal of this cycle's wish resets the governor's ramp to rest; an escape tried while
    the last escape turn still drives the wheels must be judged from that turn (two door runs,
    door090-along-partition-n 5003 and -s 5012, collided reversing a 0.1 m/s turn judged from rest)."""
    governor = Governor(GovernorSettings(), FOOTPRINT, 0.56, SONARS)
    esc = Escape(governor)
    none = np.zeros((0, 2))
    for _ in range(2):
        esc.apply(REFUSED, FAR, none, 0.5, sure=True)
    turning = (-0.1, 0.1)  # the last escape turn, still what the board ramps to
    real_apply = governor.apply
    seen = ramp_starts(governor)  # and the ramp at rest, as the refusal of this cycle's wish left it
    moved, escaped = esc.apply(REFUSED, FAR, none, 0.5, sure=True, moving=turning)
    assert escaped and seen and all(p == turning for p in seen)
    # and a move that cannot be judged safe from that motion is refused: an obstacle just beyond
    # the front-right corner meets the corner while a left turn reverses into a right one
    corner = np.array([FOOTPRINT.front_x, -FOOTPRINT.width / 2])
    angle = math.atan2(corner[1], corner[0]) - 0.12
    point = np.hypot(*corner) * np.array([[math.cos(angle), math.sin(angle)]])
    governor.apply = real_apply  # type: ignore[method-assign]
    boxed = Escape(Governor(GovernorSettings(), FOOTPRINT, 0.56, SONARS))
    for _ in range(3):
        out, _ = boxed.apply(REFUSED, FAR, point, -0.5, sure=True, moving=turning)
        assert not (out.left_m_s > 0 > out.right_m_s)  # never the right turn into the point
    assert boxed.governor.previous in ((0.0, 0.0), (out.left_m_s, out.right_m_s))
