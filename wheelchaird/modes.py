"""The mode machine: who drives (seek, avoid, the joystick, nobody) and why, one decision a cycle.

States: idle, seek, avoid, arrived, manual, stopped, fault. Only seek and avoid
command the wheels; every other state commands zero (manual sends nothing: the
board drives from the joystick and ignores setpoints).

Per cycle, `ModeMachine.observe(obs)` applies these in order, the first that
holds deciding:
1. the CB405 cannot be read for N transactions in a row: fault (below N the
   daemon already commands zero for that cycle, see `Observation.degraded`);
2. the CB405 reports MANUAL_ACTIVE: manual, from any state (the joystick always
   wins; other faults are kept as warnings and checked again on resume);
3. ESTOP pressed: stopped;
4. any fault reason (a board silent N times, stale sonar, a tripped board
   watchdog while driving, a NaN, an exception in the cycle): fault, latched;
5. while driving: arrived when inside the goal tolerance, otherwise seek or
   avoid as the hysteresis switch says.

Leaving manual, stopped or fault takes an explicit `resume`, granted only with
the joystick centred, no ESTOP and no fault present; never by itself.
`FaultMonitor` turns the boards' raw blocks into the fault reasons of step 4.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from statemachine import State, StateChart

from firmware_protocol.registers import Cb405Inputs, Cb405Status, PicInputs, PicStatus

MODES = ("idle", "seek", "avoid", "arrived", "manual", "stopped", "fault")
DRIVING = frozenset({"seek", "avoid"})


class Switch(Protocol):
    """The hysteresis switch (wheelchaird.switch.HysteresisSwitch)."""

    def update(self, distances: Sequence[float]) -> str: ...


@dataclass
class Observation:
    """What the cycle learned this period, as the mode machine needs it."""

    cb405_read: bool = True  # the CB405 block was read this cycle
    cb405_failed_out: bool = False  # ... and has now failed N times in a row
    manual_active: bool = False
    joystick_deflected: bool = False
    estop: bool = False
    faults: list[str] = field(default_factory=list)  # reasons for step 4
    distances_m: Sequence[float] = ()  # dl, df, dr for the switch (no echo: +inf)
    arrived: bool = False
    degraded: bool = False  # some input is missing this cycle: command zero, not yet a fault


class _Chart(StateChart):
    """The states and guarded transitions; the policy lives in ModeMachine."""

    # Errors in a guard must reach the cycle (which then faults), not become events.
    catch_errors_as_events = False

    idle = State(initial=True)
    seek = State()
    avoid = State()
    arrived = State()
    manual = State()
    stopped = State()
    fault = State()

    goto = idle.to(seek) | arrived.to(seek) | seek.to.itself() | avoid.to.itself()
    obstacle = seek.to(avoid)
    clear = avoid.to(seek)
    arrive = seek.to(arrived) | avoid.to(arrived)
    joystick = (
        idle.to(manual) | seek.to(manual) | avoid.to(manual) | arrived.to(manual)
        | stopped.to(manual) | fault.to(manual)
    )
    user_stop = (
        idle.to(stopped) | seek.to(stopped) | avoid.to(stopped) | arrived.to(stopped)
        | fault.to(stopped) | manual.to(stopped, cond="joystick_centred") | stopped.to.itself()
    )
    estop = (
        idle.to(stopped) | seek.to(stopped) | avoid.to(stopped) | arrived.to(stopped)
        | manual.to(stopped) | fault.to(stopped)
    )
    failure = (
        idle.to(fault) | seek.to(fault) | avoid.to(fault) | arrived.to(fault)
        | manual.to(fault) | stopped.to(fault) | fault.to.itself()
    )
    resume_drive = (
        manual.to(seek, cond="may_resume") | stopped.to(seek, cond="may_resume")
        | fault.to(seek, cond="may_resume")
    )
    resume_idle = (
        manual.to(idle, cond="may_resume") | stopped.to(idle, cond="may_resume")
        | fault.to(idle, cond="may_resume")
    )

    def __init__(self) -> None:
        self.obs = Observation()
        super().__init__()

    def joystick_centred(self) -> bool:
        return not self.obs.joystick_deflected

    def may_resume(self) -> bool:
        o = self.obs
        return o.cb405_read and not o.joystick_deflected and not o.estop and not o.faults


@dataclass(frozen=True)
class Decision:
    """The mode after this cycle's observation, and whether the wheels may move."""

    mode: str
    reason: str | None
    drive: bool  # seek or avoid, and nothing missing this cycle
    changed: bool


class ModeMachine:
    """The daemon's mode; one `observe` a cycle, plus the control requests."""

    def __init__(self, switch: Switch) -> None:
        self._chart = _Chart()
        self._mode = str(self._chart.current_state_value)  # read a dozen times a cycle: kept, set on every send
        self.switch = switch
        self.goal: tuple[float, float] | None = None
        self.reason: str | None = None
        self.warnings: list[str] = []
        self.last_obs = Observation()

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def driving(self) -> bool:
        return self.mode in DRIVING

    def _send(self, event: str, reason: str | None = None) -> bool:
        """Send an event; on a change of state, the reason becomes `reason`."""
        before = self.mode
        try:
            self._chart.send(event)
        finally:  # the chart's state is the mode, whatever the send did
            self._mode = str(self._chart.current_state_value)
        if self.mode != before:
            self.reason = reason
            return True
        return False

    # ---- the per-cycle decision -----------------------------------------------------
    def observe(self, obs: Observation) -> Decision:
        """Apply one cycle's observation; return the mode and whether to drive."""
        self.last_obs = obs
        self._chart.obs = obs
        before = self.mode
        self.warnings = []
        if obs.cb405_failed_out:
            reason = next((f for f in obs.faults if f.startswith("cb405")), "cb405 not answering")
            self._fault(reason)
        elif not obs.cb405_read:
            pass  # below N: keep the mode, the daemon commands zero (degraded)
        elif obs.manual_active:
            if self.mode != "manual":
                self._send("joystick", "joystick")
            self.warnings = list(obs.faults)
        elif obs.estop:
            if self.mode != "stopped":
                self._send("estop", "estop")
            self.reason = "estop"
        elif obs.faults:
            self._fault("; ".join(obs.faults))
        elif self.driving:
            if obs.arrived:
                self._send("arrive", None)
                self.goal = None
            else:
                choice = self.switch.update(list(obs.distances_m))
                if choice == "avoid" and self.mode == "seek":
                    self._send("obstacle")
                elif choice == "seek" and self.mode == "avoid":
                    self._send("clear")
        drive = self.driving and obs.cb405_read and not obs.degraded and not obs.faults
        return Decision(self.mode, self.reason, drive, self.mode != before)

    def _fault(self, reason: str) -> None:
        if self.mode == "fault":
            return  # latched: the first reason stays
        self._send("failure", reason)

    def fail(self, reason: str) -> Decision:
        """A fault found outside `observe` (an exception in the cycle, a NaN)."""
        self._fault(reason)
        return Decision(self.mode, self.reason, False, True)

    # ---- requests -------------------------------------------------------------------
    def request_goto(self, x: float, y: float) -> tuple[bool, str]:
        """Set a goal and drive (from idle, arrived, seek, avoid)."""
        if not (math.isfinite(x) and math.isfinite(y)):
            return False, "goal must be finite"
        if self.mode not in ("idle", "arrived", "seek", "avoid"):
            return False, f"cannot take a goal in mode {self.mode}: resume first"
        self.goal = (float(x), float(y))
        self._send("goto", None)
        return True, f"driving to ({x:.2f}, {y:.2f})"

    def request_stop(self, reason: str = "user stop") -> tuple[bool, str]:
        """Stop now (from anything but manual with the joystick deflected)."""
        before = self.mode
        self._send("user_stop", reason)
        if self.mode != "stopped":
            return False, f"the joystick drives (mode {before}): release it first"
        if before == "stopped" and self.reason == "estop":
            return True, "stopped (estop pressed)"
        self.reason = reason
        return True, "stopped"

    def request_manual(self) -> tuple[bool, str]:
        """Hand the chair to the joystick (the caregiver's request)."""
        if self.mode == "manual":
            return True, "already manual"
        self._send("joystick", "manual requested")
        return True, "manual"

    def request_resume(self, obs: Observation | None = None) -> tuple[bool, str]:
        """Back to automatic: to seek if there is a goal, else idle; guarded."""
        if obs is not None:
            self.last_obs = obs
        self._chart.obs = self.last_obs
        if self.mode not in ("manual", "stopped", "fault"):
            return False, f"nothing to resume from in mode {self.mode}"
        o = self.last_obs
        if not self._chart.may_resume():
            why = []
            if not o.cb405_read:
                why.append("cb405 not answering")
            if o.joystick_deflected:
                why.append("joystick not centred")
            if o.estop:
                why.append("estop pressed")
            why.extend(o.faults)
            return False, "cannot resume: " + "; ".join(why or ["not allowed"])
        self._send("resume_drive" if self.goal is not None else "resume_idle", None)
        self.reason = None
        return True, self.mode

    def snapshot(self) -> dict[str, Any]:
        return {"mode": self.mode, "reason": self.reason, "goal": self.goal, "warnings": list(self.warnings)}


_WATCHDOG_TRIPPED = int(Cb405Status.WATCHDOG_TRIPPED)
_MOTOR_FAULT = int(Cb405Status.MOTOR_FAULT)
_BUS_FAULT = int(PicStatus.BUS_FAULT)


@dataclass(frozen=True)
class FaultSettings:
    """Thresholds of the fault monitor (SI units)."""

    max_consecutive_failures: int = 2
    sonar_max_age_s: float = 1.0
    sweep_stall_cycles: int = 2


class FaultMonitor:
    """Turns each cycle's board blocks (or their absence) into fault reasons."""

    def __init__(self, settings: FaultSettings, sensor_count: int) -> None:
        self.settings = settings
        self.sensor_count = sensor_count
        self.failures = {"cb405": 0, "pic": 0}
        self._last_sweep: int | None = None
        self._stalled = 0

    def reset_sonar(self) -> None:
        """Forget the sweep history (after the PIC was re-opened or reset)."""
        self._last_sweep = None
        self._stalled = 0

    def link_result(self, board: str, ok: bool) -> bool:
        """Count a transaction result; True once the board has failed N in a row."""
        self.failures[board] = 0 if ok else self.failures[board] + 1
        return self.failures[board] >= self.settings.max_consecutive_failures

    def failed_out(self, board: str) -> bool:
        return self.failures[board] >= self.settings.max_consecutive_failures

    def check(
        self, cb405: Cb405Inputs | None, pic: PicInputs | None, driving: bool, count_sweep: bool = True
    ) -> tuple[list[str], bool]:
        """(fault reasons, degraded): reasons latch a fault; degraded only zeroes this cycle.

        `count_sweep=False` judges a reading without counting it towards a
        stalled sweep (an extra read between cycles, e.g. for `resume`).
        """
        s = self.settings
        reasons: list[str] = []
        degraded = False
        if cb405 is None:
            degraded = True
            if self.failed_out("cb405"):
                reasons.append(f"cb405 not answering ({self.failures['cb405']} transactions in a row)")
        else:
            status = int(cb405.status)  # a bit test on the IntFlag itself costs 0.6 us
            if driving and status & _WATCHDOG_TRIPPED:
                reasons.append("cb405 watchdog tripped")
            if status & _MOTOR_FAULT:
                reasons.append("cb405 motor fault")
        if pic is None:
            degraded = True
            if self.failed_out("pic"):
                reasons.append(f"pic not answering ({self.failures['pic']} transactions in a row)")
        else:
            if int(pic.status) & _BUS_FAULT:
                reasons.append("pic sonar bus fault")
            if count_sweep:
                if self._last_sweep is not None and pic.sweep_seq == self._last_sweep:
                    self._stalled += 1
                else:
                    self._stalled = 0
                self._last_sweep = pic.sweep_seq
            if self._stalled >= s.sweep_stall_cycles:
                reasons.append(f"sonar sweep stalled (SWEEP_SEQ {pic.sweep_seq} for {self._stalled} cycles)")
            max_age_ms = s.sonar_max_age_s * 1000.0
            for i in range(self.sensor_count):
                if i >= len(pic.ranges_mm):
                    reasons.append(f"sonar {i} not on the board")
                    continue
                if pic.ranges_mm[i] == 0xFFFF:
                    reasons.append(f"sonar {i} missing or faulted")
                elif pic.ages_ms[i] > max_age_ms:
                    reasons.append(f"sonar {i} stale (age {pic.ages_ms[i]} ms)")
        return reasons, degraded
