"""The gather turn: an unsure chair standing still turns slowly on the spot, under the governor, to hear more walls.

A chair whose estimate is unsure (its position SD above the sure limit, but
not suspect: the sonars do not contradict the map) cannot tell which echoes
the map explains, so every wall near it is an obstacle to the governor and
it parks, often for good. Turning on the spot sweeps its six beams over the
room; each new echo narrows the estimate until it is sure again, and then
the ordinary seek, route and escape take over.

`GatherTurn.apply` acts only when the governor stopped the chair this cycle
for an obstacle (never for a non-finite command: that is a fault), the
estimate has been unsure for `after` cycles in a row while driving, and the
chair stands still (the encoders say so) or is turning at the gather turn's
own speed because the last cycle sent one. It asks the same `Governor.apply`
for a slow turn one way, then the other, from the motion the wheels are in
(the governor's ramp starts at the last gather command, or the measured wheel
speeds), not from the rest its own refusal just assumed; the first turn it
lets through (possibly slowed) is sent. It keeps turning the same way through an
episode, and stops trying after `max_turn_rad` of turning in one episode (a
chair that could not get sure in two full turns waits for a person). It
never acts on a suspect estimate or a fault: the mode machine has already
stopped the chair then, and nothing here runs outside a driving mode.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import structlog

from wheelchaird.governor import Governor, GovernorResult, SonarMount

log = structlog.get_logger(__name__)

# Unsure cycles in a row before turning, the wheel speed of the turn (m/s), the turning allowed per
# episode (rad), and the wheel speed below which the chair counts as standing still (m/s).
GATHER_AFTER = 2
GATHER_SPEED_M_S = 0.06
GATHER_MAX_TURN_RAD = 4.0 * math.pi
STILL_M_S = 0.02


class GatherTurn:
    """The gather turn's state across cycles: how long the chair has been unsure, its side, how far it turned."""

    def __init__(self, governor: Governor, track_m: float, enabled: bool = True, after: int = GATHER_AFTER,
                 speed_m_s: float = GATHER_SPEED_M_S, max_turn_rad: float = GATHER_MAX_TURN_RAD) -> None:
        self.governor = governor
        self.track_m = track_m
        self.enabled = enabled
        self.after = after
        self.speed_m_s = speed_m_s
        self.max_turn_rad = max_turn_rad
        self.unsure_cycles = 0
        self.turned_rad = 0.0
        self._side = 0.0
        self._last_sent: tuple[float, float] | None = None  # the turn sent last cycle, if it was one

    def reset(self) -> None:
        """A new episode: the estimate was sure again, a person re-posed the chair, or it left driving."""
        self.unsure_cycles = 0
        self.turned_rad = 0.0
        self._side = 0.0
        self._last_sent = None

    def apply(self, result: GovernorResult, unsure: bool, wheel_m_s: Sequence[float], dt_s: float,
              ranges: Sequence[float | None], points: np.ndarray, phi: float,
              explained: Sequence[bool] | None = None,
              fired: Sequence[SonarMount] | None = None,
              moving: tuple[float, float] = (0.0, 0.0)) -> tuple[GovernorResult, bool]:
        """The command to send instead of the governor's `result` (and whether it is a gather turn).

        `moving`: the command the wheels are ramping to (the last one the governor passed, zero
        after a refusal); a still chair's turn is judged from it when it is not zero, as the escape's."""
        last_sent, self._last_sent = self._last_sent, None
        if not unsure:
            self.reset()
            return result, False
        self.unsure_cycles += 1
        # what the last turn did: the encoders' measured rotation
        self.turned_rad += abs(wheel_m_s[1] - wheel_m_s[0]) * max(dt_s, 0.0) / self.track_m
        refused = result.stopped and result.reason is not None and result.reason.startswith("obstacle")
        if not self.enabled or self.unsure_cycles < self.after or not refused or self.turned_rad >= self.max_turn_rad:
            return result, False
        still = max(abs(wheel_m_s[0]), abs(wheel_m_s[1])) < STILL_M_S
        if not still and last_sent is None:
            return result, False  # rolling (to a stop, or after a resume), and not in a turn of ours
        if self._side == 0.0:
            self._side = 1.0 if phi >= 0.0 else -1.0  # towards the goal first: the way it will go
        v = self.speed_m_s
        # the ramp starts where the wheels are: the refusal above assumed rest (Governor._zero)
        if last_sent is not None:
            start = last_sent
        elif moving != (0.0, 0.0):
            start = moving  # the board still ramps to the command passed last cycle
        else:
            start = (float(wheel_m_s[0]), float(wheel_m_s[1]))
        for side in (self._side, -self._side):
            tried = self.governor.apply(-side * v, side * v, ranges, points, explained, fired, moving=start)
            if not tried.stopped:
                self._side = side
                self._last_sent = (tried.left_m_s, tried.right_m_s)
                log.info("gather_turn", left_m_s=tried.left_m_s, right_m_s=tried.right_m_s,
                         turned_rad=round(self.turned_rad, 2))
                return dataclasses.replace(tried, reason=f"gather turn ({self.turned_rad:.1f} rad so far)"), True
        self.governor.reset()  # nothing sent but the refusal's zero
        return result, False
