"""The fault campaign: every event kind of the scenario spec at a bad moment of paper-fig11's run
(approaching the partition wall, in the doorway), through the daemon's emulate wiring in lock-step.

Each scenario in config/scenarios/faults/ carries one event, re-timed to its [campaign] moment of
today's base run (so "in the doorway" stays in the doorway when the controller's timing changes). The run is driven as a caregiver would:
`goto` through the control socket, and after a hold (manual, stopped, fault) a `resume` through the
control socket once the event is over. Checked on the daemon's telemetry and on the emulated CB405's
own log of applied setpoints:
- no collision, and the goal is reached;
- a fault the daemon must detect is detected within its allowance (the next cycle; a silent board
  after max_consecutive_failures cycles), and from that cycle on the command is zero (nothing or zeros
  sent, the CB405 applies only zero setpoints) and the wheels stop within two periods;
- while held, nothing moves, for as long as the caregiver waits (no resume by itself), and a resume
  while the joystick is still deflected is refused;
- a board that failed and comes back is re-opened and re-checked (its identity read again) without
  restarting the daemon, and the CB405 is back in MODE = STOP with the configured settings;
- every setpoint the CB405 applied is one the daemon sent; one telemetry record per cycle.
docs/reliability.md lists what each fault does and the figures.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from firmware_protocol.registers import Mode
from tests.reliability.harness import (
    DRIVING,
    FAULT_SCENARIOS,
    HELD,
    Step,
    Supervised,
    base_moments,
    daemon_config,
    retimed_scenario,
)

SCENARIOS = sorted(FAULT_SCENARIOS.glob("*.toml"))
# Non-default CB405 settings, so that a board left with its reset values is told apart.
CB405 = {"watchdog_ms": 1600, "joy_deadband_permille": 80}
MAX_FAILURES = 2
SETTLE_CYCLES = 5  # how long the caregiver waits after the event before resuming
GOAL_LIMIT_S = 250.0

# kind -> (must the daemon detect it?, cycles allowed after the first cycle that can see it)
DETECTION = {
    "joystick": (True, 0),
    "estop": (True, 0),
    "board_silent": (True, MAX_FAILURES - 1),
    "unplug": (True, MAX_FAILURES - 1),
    "board_reset": (None, 0),  # the CB405's must be (it leaves AUTO); a PIC reset may go unnoticed
    "line_noise": (None, MAX_FAILURES - 1),  # retries may absorb it
    "sensor_stuck": (None, 0),  # a repeated plausible range cannot be told from a real one
    "sensor_dead": (True, 1),  # the PIC marks the channel at its next ranging of it, up to a sweep later
}

# scenario stem -> the reason of a strict xfail (a bug of the daemon or the emulator, reported; the
# marker must go when it is fixed). Found and since fixed: a CB405 reset was never re-configured;
# the pose lagged after a CB405 outage; the unplug run stayed parked after resume.
KNOWN_BUGS: dict[str, str] = {}


def _params() -> list[Any]:
    out = []
    for path in SCENARIOS:
        marks = [pytest.mark.xfail(strict=True, raises=AssertionError, reason=KNOWN_BUGS[path.stem])] if path.stem in KNOWN_BUGS else []
        out.append(pytest.param(path, id=path.stem, marks=marks))
    return out


def _zero(cmd: list[float] | None) -> bool:
    return cmd is None or all(c == 0.0 for c in cmd)


def _end_of(event: Any) -> float:
    duration = getattr(event, "duration", None)
    return float(event.at) + (float(duration) if duration is not None else 0.0)


def _answered(s: Supervised, event: Any, held: list[Step]) -> None:
    """Everything that must hold from the detecting cycle until the caregiver resumes."""
    first = held[0]
    assert _zero(first.cmd), f"t = {first.t:.2f}: detected ({first.reason}) but commanded {first.cmd}"
    previous = None
    still_since: tuple[float, float, float] | None = None
    for step in held:
        assert step.mode in HELD, f"t = {step.t:.2f}: left {held[0].mode} by itself (now {step.mode})"
        assert _zero(step.cmd), f"t = {step.t:.2f}: commanded {step.cmd} while {step.mode}"
        assert all(a[2] == 0 and a[3] == 0 for a in step.applied), f"t = {step.t:.2f}: CB405 applied {step.applied}"
        joystick_on = event.kind == "joystick" and step.t < _end_of(event) + 1.0  # the user drives until release
        if joystick_on:
            continue
        speed = max(abs(v) for v in step.wheel_m_s)
        if previous is not None:
            assert speed <= previous + 1e-9, f"t = {step.t:.2f}: wheels sped up while held ({step.wheel_m_s})"
        previous = speed
        if step.t >= first.t + 2.0 * s.daemon.period_s:
            assert step.wheel_m_s == (0.0, 0.0), f"t = {step.t:.2f}: wheels still turning {step.wheel_m_s}"
            if still_since is None:
                still_since = step.truth
            assert math.dist(step.truth[:2], still_since[:2]) < 1e-9, f"t = {step.t:.2f}: the chair moved while held"


@pytest.mark.parametrize("scenario", _params())
def test_fault_at_a_bad_moment_is_answered_and_the_chair_still_arrives(scenario: Path, tmp_path: Path) -> None:
    retimed, _ = retimed_scenario(scenario, tmp_path)
    with Supervised(retimed, daemon_config(cb405=CB405)) as s:
        (event,) = s.emulator.scenario.spec.events
        must_detect, allowance = DETECTION[event.kind]
        if event.kind == "board_reset":
            must_detect = event.board == "cb405"
        assert s.control("goto", x=s.goal[0], y=s.goal[1])["ok"]
        s.steps_until(float(event.at))
        assert s.steps[-1].mode in DRIVING, "the fault must hit a moving chair"
        identified_before = dict(s.identifies)
        # --- the cycles that can see the event, until a hold or the chair arrives
        k_event = len(s.steps)
        while True:
            step = s.step()
            if step.mode in HELD or step.mode == "arrived" or s.emulator.now() > GOAL_LIMIT_S:
                break
            if step.t > _end_of(event) + 2.0 and not must_detect:
                break
        detected = step.mode in HELD
        if must_detect:
            assert detected, f"{event.kind} not detected (mode {step.mode} at t = {step.t:.2f})"
        if detected:
            latency = len(s.steps) - 1 - k_event
            assert latency <= allowance, f"{event.kind} detected {latency} cycles late (allowance {allowance})"
            held = [step]
            if event.kind == "joystick" and s.emulator.now() < _end_of(event):
                refused = s.control("resume")
                assert not refused["ok"] and "joystick" in refused["error"], refused
            while s.emulator.now() < _end_of(event) + SETTLE_CYCLES * s.daemon.period_s:
                held.append(s.step())
            _answered(s, event, held)
            board = getattr(event, "board", None)
            if board is not None and (held[0].reason or "").startswith(f"{board} not answering"):
                # the board failed out and came back: re-opened and re-checked, without restarting the daemon
                assert s.identifies[board] > identified_before[board], f"{board} not re-checked after it came back"
                assert s.steps[-1].health[board] == "ok", s.steps[-1].health
                assert s.daemon.monitor.failures[board] == 0
            # held: the board is not driving by setpoints (MANUAL stays until the resume writes MODE)
            expected = Mode.MANUAL if event.kind == "joystick" else Mode.STOP
            assert s.board.mode == expected, f"CB405 in {s.board.mode.name} while held"
            reply = s.control("resume")
            assert reply["ok"], reply
            after = s.step()
            assert after.mode in DRIVING or after.mode == "arrived", after
        # the CB405 runs with the daemon's settings, whatever happened to it
        assert s.board.holding("WATCHDOG_MS") == CB405["watchdog_ms"]
        assert s.board.holding("JOY_DEADBAND") == CB405["joy_deadband_permille"]
        last = s.drive_to_goal(GOAL_LIMIT_S)
        assert not s.emulator.collided, f"collision at t = {s.emulator.collision_at_s}"
        assert last.mode == "arrived", f"ended {last.mode} ({last.reason}) at t = {last.t:.1f}, {s.distance_to_goal():.2f} m to go"
        assert s.distance_to_goal() < 0.25 + 0.1
        # never a wrong command, one telemetry record per cycle, telemetry says what the daemon did
        sent = s.sent_set()
        wrong = [a for step in s.steps for a in step.applied if (a[1], a[2], a[3]) not in sent]
        assert not wrong, f"the CB405 applied setpoints the daemon never sent: {wrong[:5]}"
        telemetry = s.telemetry()
        assert [c["k"] for c in telemetry.cycles] == [step.k for step in s.steps]
        assert [c["cmd"] for c in telemetry.cycles] == [step.cmd for step in s.steps]
        assert telemetry.modes == [step.mode for step in s.steps]


def test_the_campaign_moments_are_where_they_say() -> None:
    """The base run reaches the wall approach before the doorway, and both within its first minute."""
    moments = base_moments()
    assert 5.0 < moments["wall"] < moments["door"] < 120.0, moments
