"""The gather turn: only for an unsure chair the governor keeps still, through the same governor, bounded."""

from __future__ import annotations

import math

import numpy as np

from wheelchaird.gather import GATHER_AFTER, GATHER_SPEED_M_S, GatherTurn
from tests.wheelchaird.governor_spy import ramp_starts
from wheelchaird.governor import Footprint, Governor, GovernorResult, GovernorSettings, SonarMount

FOOTPRINT = Footprint(length=1.1, width=0.65, axle_to_back=0.3)
SONARS = [SonarMount(0.75, 0.30, 1.05, 0.26), SonarMount(0.80, 0.0, 0.0, 0.26),
          SonarMount(0.75, -0.30, -1.05, 0.26), SonarMount(-0.30, 0.0, math.pi, 0.26)]
FAR = [None, None, None, None]
STOPPED = GovernorResult(0.0, 0.0, "obstacle within the stopping travel (sensor 1)", stopped=True)
NONE = np.zeros((0, 2))
STILL = (0.0, 0.0)


def _gather(**kw: object) -> GatherTurn:
    return GatherTurn(Governor(GovernorSettings(), FOOTPRINT, 0.56, SONARS), 0.56, **kw)  # type: ignore[arg-type]


def test_an_unsure_still_chair_turns_slowly_towards_the_goal_after_a_few_cycles() -> None:
    g = _gather()
    for _ in range(GATHER_AFTER - 1):
        assert g.apply(STOPPED, True, STILL, 1.0, FAR, NONE, -0.4) == (STOPPED, False)
    turn, gathered = g.apply(STOPPED, True, STILL, 1.0, FAR, NONE, -0.4)
    assert gathered and turn.reason is not None and turn.reason.startswith("gather turn")
    assert turn.left_m_s > 0 > turn.right_m_s and turn.left_m_s == -turn.right_m_s  # right, towards phi < 0
    assert turn.left_m_s <= GATHER_SPEED_M_S


def test_nothing_when_sure_or_driving_or_disabled() -> None:
    moving = GovernorResult(0.2, 0.2)
    for g, unsure, result in ((_gather(), False, STOPPED), (_gather(), True, moving),
                              (_gather(enabled=False), True, STOPPED)):
        for _ in range(GATHER_AFTER + 3):
            assert g.apply(result, unsure, STILL, 1.0, FAR, NONE, 0.3) == (result, False)


def test_a_turn_the_governor_refuses_is_not_sent_and_the_other_way_is_tried() -> None:
    g = _gather()
    # something just beyond the front-right corner: a right turn would sweep into it
    corner = np.array([FOOTPRINT.front_x, -FOOTPRINT.width / 2])
    angle = math.atan2(corner[1], corner[0]) - 0.15
    point = np.hypot(*corner) * np.array([[math.cos(angle), math.sin(angle)]])
    for _ in range(GATHER_AFTER - 1):
        g.apply(STOPPED, True, STILL, 1.0, FAR, point, -0.4)
    turn, gathered = g.apply(STOPPED, True, STILL, 1.0, FAR, point, -0.4)
    assert gathered and turn.left_m_s < 0 < turn.right_m_s  # the left turn, though the goal is right
    boxed = np.vstack([point, point * np.array([[1.0, -1.0]])])  # and both corners: nothing moves
    g2 = _gather()
    for _ in range(GATHER_AFTER + 2):
        assert g2.apply(STOPPED, True, STILL, 1.0, FAR, boxed, -0.4) == (STOPPED, False)


def test_it_gives_up_after_two_full_turns_until_a_new_episode() -> None:
    g = _gather()
    per_cycle = 2 * GATHER_SPEED_M_S / 0.56  # rad a cycle at the gather speed, dt = 1 s
    cap = math.ceil(4 * math.pi / per_cycle)
    wheels = STILL
    sent = 0
    for _ in range(GATHER_AFTER + cap + 10):
        turn, gathered = g.apply(STOPPED, True, wheels, 1.0, FAR, NONE, 0.3)
        sent += gathered
        # the encoders next cycle measure what was sent (a board that tracks it)
        wheels = (turn.left_m_s, turn.right_m_s) if gathered else STILL
    assert g.turned_rad >= 4 * math.pi
    assert cap - 1 <= sent <= cap + 1  # it turned, continuously, and stopped at two full turns
    assert g.apply(STOPPED, True, STILL, 1.0, FAR, NONE, 0.3) == (STOPPED, False)
    g.reset()  # sure again, or re-posed: a new episode may turn again
    for _ in range(GATHER_AFTER):
        _, gathered = g.apply(STOPPED, True, STILL, 1.0, FAR, NONE, 0.3)
    assert gathered


def test_a_rolling_chair_gets_no_turn_unless_the_last_cycle_sent_one() -> None:
    g = _gather()
    rolling = (0.04, -0.01)  # above the still limit: coasting down, or after a resume
    for _ in range(GATHER_AFTER + 3):
        assert g.apply(STOPPED, True, rolling, 1.0, FAR, NONE, 0.3) == (STOPPED, False)
    # a turn of its own continues although the wheels are moving (at its own speed) ...
    g2 = _gather()
    for _ in range(GATHER_AFTER):
        turn, gathered = g2.apply(STOPPED, True, STILL, 1.0, FAR, NONE, 0.3)
    assert gathered
    turn2, gathered2 = g2.apply(STOPPED, True, (turn.left_m_s, turn.right_m_s), 1.0, FAR, NONE, 0.3)
    assert gathered2
    # ... and after a cycle that sent none, a moving chair is not turned again
    g2.apply(GovernorResult(0.1, 0.1), True, STILL, 1.0, FAR, NONE, 0.3)
    assert g2.apply(STOPPED, True, rolling, 1.0, FAR, NONE, 0.3) == (STOPPED, False)


def test_the_turn_is_checked_from_the_motion_the_wheels_are_in() -> None:
    """The governor's refusal sets its ramp to rest; the turn must be judged from the real motion."""
    governor = Governor(GovernorSettings(), FOOTPRINT, 0.56, SONARS)
    g = GatherTurn(governor, 0.56)
    for _ in range(GATHER_AFTER):
        turn, gathered = g.apply(STOPPED, True, STILL, 1.0, FAR, NONE, 0.3)
    assert gathered
    seen = ramp_starts(governor)  # and the ramp at rest, as the refusal of this cycle's wish left it
    g.apply(STOPPED, True, (turn.left_m_s, turn.right_m_s), 1.0, FAR, NONE, 0.3)
    assert seen and seen[0] == (turn.left_m_s, turn.right_m_s)


def test_a_non_finite_command_is_never_turned_into_a_gather_turn() -> None:
    g = _gather()
    nan = GovernorResult(0.0, 0.0, "non-finite command", stopped=True)
    for _ in range(GATHER_AFTER + 3):
        assert g.apply(nan, True, STILL, 1.0, FAR, NONE, 0.3) == (nan, False)


def test_a_still_reading_chair_whose_board_still_ramps_to_a_command_is_judged_from_that_command() -> None:
    """The encoders read still, but the command passed last cycle is what the board ramps to."""
    governor = Governor(GovernorSettings(), FOOTPRINT, 0.56, SONARS)
    g = GatherTurn(governor, 0.56)
    for _ in range(GATHER_AFTER - 1):
        g.apply(STOPPED, True, STILL, 1.0, FAR, NONE, 0.3)
    seen = ramp_starts(governor)
    g.apply(STOPPED, True, STILL, 1.0, FAR, NONE, 0.3, moving=(0.01, 0.01))
    assert seen and seen[0] == (0.01, 0.01)
    seen.clear()
    g.reset()
    for _ in range(GATHER_AFTER - 1):
        g.apply(STOPPED, True, STILL, 1.0, FAR, NONE, 0.3)
    g.apply(STOPPED, True, (0.004, 0.003), 1.0, FAR, NONE, 0.3)  # nothing passed last cycle: the wheels
    assert seen and seen[0] == (0.004, 0.003)
