"""The escape of a parked chair: governor-checked slow motions after the governor refused the controller.

Where the governor refuses every command the controllers give (an unmapped
obstacle close in front, a corner), the chair parks. After `ESCAPE_AFTER`
cycles in a row in which it refused the controller's command for an
obstacle, `Escape.apply` tries, in order: a slow turn on the spot towards
the route's bearing (the side is chosen once per parked episode), a slow
straight creep forward (the motion the beams cover best), the other turn,
a slow reversal and two reversing curves. The motion that got through last
time is tried first; once the chair has turned back the other way
`TURN_BACKS` times in one parked episode, the turn back comes last, after
the reversals: so the chair does not dither for good between two turns that
each get a little way (boxed between two points ahead, each turn got a few
degrees, slowed, before a corner met one, and the turn back undid it: the
24 h soak's seed 1 stood seven hours so, a reversal free all along). A
wiggle or two still comes first: near a goal by a wall it is what gets the
chair there (backing out at the first turn back lost five held-out door runs,
at the third one of them).
Each goes through the same `Governor.apply` as a
forward command; the first it lets through (possibly slowed) is sent, and
if it refuses them all the chair stays stopped. Only while the estimate is
sure: the walls the governor checks the chair's blind sides against are
placed by the EKF pose. docs/safety.md has the reasoning and the figures.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import structlog

from wheelchaird.governor import Governor, GovernorResult, SonarMount

log = structlog.get_logger(__name__)

# Refused cycles in a row before the escape, and its wheel speed (m/s).
ESCAPE_AFTER = 3
ESCAPE_SPEED_M_S = 0.1
# How many times in one parked episode the escape may turn back the other way (`_turn_back`)
# before that turn comes last.
TURN_BACKS = 10


class Escape:
    """The escape's state across cycles: how long the chair has been refused, its side, its last move."""

    def __init__(self, governor: Governor, enabled: bool = True, after: int = ESCAPE_AFTER,
                 speed_m_s: float = ESCAPE_SPEED_M_S) -> None:
        self.governor = governor
        self.enabled = enabled
        self.after = after
        self.speed_m_s = speed_m_s
        self.refused_cycles = 0
        self._side = 0.0
        self._pick: int | None = None
        self._turn_backs = 0  # this episode's turns sent right after the opposite turn

    def reset(self) -> None:
        """A new episode: the wish got through, a person re-posed the chair, or it left driving."""
        self.refused_cycles = 0
        self._side = 0.0
        self._pick = None
        self._turn_backs = 0

    def _moves(self) -> list[tuple[float, float]]:
        v, side = self.speed_m_s, self._side
        return [(-side * v, side * v), (0.5 * v, 0.5 * v), (side * v, -side * v), (-v, -v),
                (-v, -0.5 * v), (-0.5 * v, -v)]

    def apply(self, result: GovernorResult, ranges: Sequence[float | None], points: np.ndarray,
              phi: float, sure: bool, explained: Sequence[bool] | None = None,
              fired: Sequence[SonarMount] | None = None,
              moving: tuple[float, float] = (0.0, 0.0)) -> tuple[GovernorResult, bool]:
        """The command to send instead of the governor's `result` (and whether it is an escape).

        `moving`: the command the wheels are ramping to (the last one the governor passed). The
        refusal of this cycle's wish reset the governor's ramp to rest; each move is judged from
        the real motion instead (two door runs collided reversing an escape turn judged from rest)."""
        refused = result.stopped and result.reason is not None and result.reason.startswith("obstacle")
        if not refused:
            self.reset()
            return result, False
        self.refused_cycles += 1
        if self.refused_cycles < self.after or not self.enabled or not sure:
            return result, False
        if self._side == 0.0:  # one way round for the whole episode: towards the route at its start
            self._side = 1.0 if phi >= 0.0 else -1.0
        moves = self._moves()
        order = list(range(len(moves)))
        undo = _turn_back(moves, self._pick)
        if self._pick is not None:
            order.remove(self._pick)
            order.insert(0, self._pick)
            if undo is not None and self._turn_backs >= TURN_BACKS:
                order.remove(undo)  # turned to and fro enough: the turn back only when nothing else gets through
                order.append(undo)
        for pick in order:
            left, right = moves[pick]
            tried = self.governor.apply(left, right, ranges, points, explained, fired, moving=moving)
            if not tried.stopped:
                self._turn_backs += int(pick == undo)
                self._pick = pick
                log.info("escape", left_m_s=tried.left_m_s, right_m_s=tried.right_m_s,
                         after_cycles=self.refused_cycles)
                return dataclasses.replace(tried, reason=f"escape after {self.refused_cycles} refused cycles"), True
        self.governor.reset()  # nothing sent but the refusal's zero
        return result, False


def _turn_back(moves: Sequence[tuple[float, float]], pick: int | None) -> int | None:
    """The move that undoes `moves[pick]` when that is a turn on the spot: the same turn the other
    way (its wheels' speeds swapped); None for any other move, or no move."""
    if pick is None:
        return None
    left, right = moves[pick]
    back = (right, left)
    if left == right or left != -right or back not in moves:
        return None
    return moves.index(back)
