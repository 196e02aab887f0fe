"""The escape of a parked chair: governor-checked slow motions, persistent, and only when refused."""

from __future__ import annotations

import math

import numpy as np

from wheelchaird.escape import ESCAPE_AFTER, TURN_BACKS, Escape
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


def _drive(esc: Escape, world: np.ndarray, cycles: int) -> list[tuple[float, float, float, float, float]]:
    """A parked chair for `cycles` periods: each, the controller's forward wish goes to the governor,
    the escape answers its refusal, and the chair moves as commanded for a period (exact arcs). The
    points are in the frame of the start pose. Per cycle: (left, right, x, y, theta) after it."""
    gov = esc.governor
    x = y = th = 0.0
    out = []
    for _ in range(cycles):
        c, s = math.cos(th), math.sin(th)
        dx, dy = world[:, 0] - x, world[:, 1] - y
        body = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)
        # the chair never stands on a point: what it was sent was safe
        inside = (body[:, 0] >= FOOTPRINT.back_x) & (body[:, 0] <= FOOTPRINT.front_x) & (np.abs(body[:, 1]) <= FOOTPRINT.width / 2)
        assert not inside.any()
        moving = gov.previous
        wish = gov.apply(0.2, 0.2, FAR, body)
        sent, _ = esc.apply(wish, FAR, body, -0.5, sure=True, moving=moving)
        left, right = sent.left_m_s, sent.right_m_s
        v, w = (left + right) / 2.0, (right - left) / 0.56
        if abs(w) < 1e-9:
            x, y = x + v * math.cos(th), y + v * math.sin(th)
        else:
            x, y = x + v / w * (math.sin(th + w) - math.sin(th)), y - v / w * (math.cos(th + w) - math.cos(th))
        th += w
        out.append((left, right, x, y, th))
    return out


def test_a_chair_boxed_between_its_two_turns_backs_out_instead_of_turning_to_and_fro() -> None:
    """The 24 h soak's stuck episode (seed 1 at 9b1f158, cycles 49,004-76,131, docs/reliability.md):
    parked with a table's corner 0.2 m ahead and two remembered echo points 6-9 cm ahead of the front
    edge (where no beam can clear them), each turn got a few degrees (slowed) before a front corner met
    a point, the other turn then got through, and the escape went back and forth between its two turns
    for seven and a half hours while the reversal, free all along, was never tried."""
    # the cluttered hall's table (x 4.76-5.96, y 6.41-7.61): its north and east faces, every 2 cm as
    # the daemon samples the map, in the body frame of the chair at (6.786, 8.182, -2.704)
    faces = np.concatenate([np.linspace((5.96, 7.61), (4.76, 7.61), 61), np.linspace((5.96, 7.61), (5.96, 6.41), 61)])
    c, s = math.cos(-2.704), math.sin(-2.704)
    dx, dy = faces[:, 0] - 6.786, faces[:, 1] - 8.182
    table = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)
    world = np.concatenate([table, [[0.86, 0.042], [0.891, 0.047]]])  # and the two remembered points
    moves = _drive(_escape(), world, 24)
    turn = [int(np.sign(r - l)) if l * r < 0 else 0 for l, r, *_ in moves]  # +1 left, -1 right, 0 no turn
    # the old order for TURN_BACKS turns back (a wiggle near a goal is what gets a chair there), then
    # no more turning to and fro: it backs out
    assert sum(a * b < 0 for a, b in zip(turn, turn[1:])) == TURN_BACKS, turn
    assert any(l < 0 and r < 0 for l, r, *_ in moves[:16])
    assert min(x for *_, x, _, _ in moves) < -0.05


def test_a_reset_starts_a_new_episode_so_a_resume_waits_its_three_refused_cycles() -> None:
    esc = _escape()
    none = np.zeros((0, 2))
    for _ in range(ESCAPE_AFTER):
        _, escaped = esc.apply(REFUSED, FAR, none, 0.5, sure=True)
    assert escaped
    esc.reset()  # the daemon does so on leaving driving, on a re-pose and after a cycle error
    assert esc.apply(REFUSED, FAR, none, 0.5, sure=True) == (REFUSED, False)
