"""Scenario events as timed actions on the emulator: each kind of the spec, started at `at`, ended after `duration`.

An event with a duration becomes two actions (start, end); without one it
lasts until the end of the run. Line faults (board_silent, line_noise,
unplug) are windows on the board's line, so they end by themselves. Actions
at the same time run in file order; an event's end restores the neutral state
(joystick centred, estop released, sensor working) even if another event of
the same kind is still running: the later start wins, the first end clears.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

from sim_hw.line import Corrupt, Line, Silence, Unplug

BOARDS = ("cb405", "pic")


class EventTarget(Protocol):
    """What events act on (the Emulator)."""

    def line(self, board: str) -> Line: ...

    def reset_board(self, board: str, t: float) -> None: ...

    def set_joystick(self, x: float, y: float) -> None: ...

    def set_estop(self, pressed: bool) -> None: ...

    def set_sensor_stuck(self, sensor: int, stuck: bool) -> None: ...

    def set_sensor_dead(self, sensor: int, dead: bool) -> None: ...


@dataclass(order=True)
class TimedAction:
    t: float
    order: int
    label: str = field(compare=False)
    run: Callable[[float], None] = field(compare=False)


@dataclass(frozen=True)
class EventRecord:
    """What happened when: for tests and the run's log."""

    t: float
    label: str


class EventSchedule:
    """The actions still to come, earliest first."""

    def __init__(self, actions: Iterable[TimedAction] = ()) -> None:
        self._heap = list(actions)
        heapq.heapify(self._heap)
        self._order = len(self._heap)
        self.history: list[EventRecord] = []

    def add(self, t: float, label: str, run: Callable[[float], None]) -> None:
        heapq.heappush(self._heap, TimedAction(float(t), self._order, label, run))
        self._order += 1

    def next_time(self) -> float:
        return self._heap[0].t if self._heap else math.inf

    def run_due(self, t: float) -> int:
        """Run every action due at or before `t`, in time then file order; returns how many ran."""
        ran = 0
        while self._heap and self._heap[0].t <= t:
            action = heapq.heappop(self._heap)
            action.run(action.t)
            self.history.append(EventRecord(action.t, action.label))
            ran += 1
        return ran


def _end(event: Any) -> float:
    duration = getattr(event, "duration", None)
    return math.inf if duration is None else float(event.at) + float(duration)


def schedule_events(events: Iterable[Any], target: EventTarget, seed: int, schedule: EventSchedule) -> None:
    """Add every scenario event to `schedule` as actions on `target` (events: the scenario's models)."""
    for index, event in enumerate(events):
        kind = event.kind
        at = float(event.at)
        end = _end(event)
        tag = f"events[{index}] {kind}"
        if kind == "joystick":
            x, y = float(event.x), float(event.y)
            schedule.add(at, f"{tag} start", lambda t, x=x, y=y: target.set_joystick(x, y))
            if end < math.inf:
                schedule.add(end, f"{tag} end", lambda t: target.set_joystick(0.0, 0.0))
        elif kind == "estop":
            schedule.add(at, f"{tag} start", lambda t: target.set_estop(True))
            if end < math.inf:
                schedule.add(end, f"{tag} end", lambda t: target.set_estop(False))
        elif kind in ("board_silent", "line_noise", "unplug"):
            board = _board(event, tag)
            if kind == "board_silent":
                fault: Any = Silence(start_s=at, end_s=end)
            elif kind == "unplug":
                fault = Unplug(start_s=at, end_s=end)
            else:
                # One RNG per event, seeded from the scenario's seed: same seed, same corrupted bytes.
                fault = Corrupt(float(event.byte_error_rate), seed=seed * 1_000_003 + index, start_s=at, end_s=end)
            # The fault stays on the line after its window: a port can still tell it was unplugged.
            schedule.add(at, f"{tag} {board} start", lambda t, b=board, f=fault: target.line(b).add_fault(f))
            if end < math.inf:
                schedule.add(end, f"{tag} {board} end", lambda t: None)
        elif kind == "board_reset":
            board = _board(event, tag)
            schedule.add(at, f"{tag} {board}", lambda t, b=board: target.reset_board(b, t))
        elif kind in ("sensor_stuck", "sensor_dead"):
            sensor = int(event.sensor)
            setter = target.set_sensor_stuck if kind == "sensor_stuck" else target.set_sensor_dead
            schedule.add(at, f"{tag} {sensor} start", lambda t, s=sensor, f=setter: f(s, True))
            if end < math.inf:
                schedule.add(end, f"{tag} {sensor} end", lambda t, s=sensor, f=setter: f(s, False))
        else:
            raise ValueError(f"{tag}: unknown event kind {kind!r}")


def _board(event: Any, tag: str) -> str:
    board = str(event.board)
    if board not in BOARDS:
        raise ValueError(f"{tag}: board must be 'cb405' or 'pic', got {board!r}")
    return board
