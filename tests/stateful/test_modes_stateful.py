"""The mode machine and fault monitor under random joystick, resume, goto, stop, faults and time.

The test keeps a model of the boards (what the CB405 and the PIC would report)
and feeds the real FaultMonitor and ModeMachine the way a cycle does. Whatever
the sequence: the wheels are commanded only in seek/avoid; never in manual,
fault or stopped; never while a fault, the estop or the joystick is present;
and after manual, stopped or fault the chair drives again only through an
explicit resume (or a goal set after one), never by itself.
"""

from __future__ import annotations

import math

from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from firmware_protocol.registers import Cb405Inputs, Cb405Status, Mode, PicInputs, PicStatus
from tests.fuzz.budget import SCALE
from wheelchaird.modes import DRIVING, FaultMonitor, FaultSettings, ModeMachine, Observation
from wheelchaird.switch import HysteresisSwitch

HELD = frozenset({"manual", "stopped", "fault"})
SENSORS = 4
ranges = st.floats(0.05, 4.0) | st.just(math.inf)


class ModeChart(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.machine = ModeMachine(HysteresisSwitch(0.45, 0.55))
        self.monitor = FaultMonitor(FaultSettings(2, 1.0, 2), sensor_count=SENSORS)
        # the boards' side of the world
        self.cb405_alive = True
        self.pic_alive = True
        self.deflected = False
        self.board_manual = False  # the CB405's MANUAL latch: cleared only by a MODE write with the stick centred
        self.estop = False
        self.watchdog_tripped = False
        self.sweep_seq = 1
        self.sweep_running = True
        self.stalled_cycles = 0  # reads in a row SWEEP_SEQ did not advance (a fault from 2 on)
        self.seen_sweep_seq: int | None = None  # the last SWEEP_SEQ the monitor read
        self.sensor_age_ms = [100] * SENSORS
        self.sensor_dead = [False] * SENSORS
        self.tick_ms = 0
        # what the test checks
        self.authorised = False  # an explicit goto/resume since the chair was last held
        self.last_drive = False

    # ------------------------------------------------------------------ the boards as the daemon reads them
    def _cb405(self) -> Cb405Inputs | None:
        if not self.cb405_alive:
            return None
        status = Cb405Status(0)
        if self.board_manual:
            status |= Cb405Status.MANUAL_ACTIVE
        if self.deflected:
            status |= Cb405Status.JOYSTICK_DEFLECTED
        if self.estop:
            status |= Cb405Status.ESTOP
        if self.watchdog_tripped:
            status |= Cb405Status.WATCHDOG_TRIPPED
        mode = Mode.MANUAL if self.board_manual else Mode.AUTO if self.machine.driving else Mode.STOP
        return Cb405Inputs(0xCB05, 0x0100, status, self.tick_ms, 0, 0, 0, 800 if self.deflected else 0, 24000, 0, mode)

    def _pic(self) -> PicInputs | None:
        if not self.pic_alive:
            return None
        ranges_mm = tuple(0xFFFF if dead else 1500 for dead in self.sensor_dead)
        return PicInputs(0x0877, 0x0100, PicStatus.RANGING, SENSORS, self.sweep_seq & 0xFFFF, self.tick_ms,
                         ranges_mm, tuple(self.sensor_age_ms))

    def _faults_present(self) -> bool:
        return (not self.cb405_alive or not self.pic_alive or self.estop or self.board_manual
                or any(self.sensor_dead) or any(a > 1000 for a in self.sensor_age_ms) or self.stalled_cycles >= 2)

    def _after(self) -> None:
        if self.machine.mode in HELD:
            self.authorised = False

    # ------------------------------------------------------------------ the world
    @rule()
    def push_joystick(self) -> None:
        self.deflected = True
        self.board_manual = True  # the board hands the chair to the joystick by itself, at once

    @rule()
    def release_joystick(self) -> None:
        self.deflected = False  # the board stays MANUAL until a MODE write

    @rule(pressed=st.booleans())
    def estop_button(self, pressed: bool) -> None:
        self.estop = pressed

    @rule(alive=st.booleans())
    def cb405_line(self, alive: bool) -> None:
        self.cb405_alive = alive

    @rule(alive=st.booleans())
    def pic_line(self, alive: bool) -> None:
        self.pic_alive = alive

    @rule(running=st.booleans())
    def sonar_sweep(self, running: bool) -> None:
        self.sweep_running = running

    @rule(sensor=st.integers(0, SENSORS - 1), age_ms=st.sampled_from([50, 300, 999, 1001, 5000, 65535]))
    def sonar_age(self, sensor: int, age_ms: int) -> None:
        self.sensor_age_ms[sensor] = age_ms

    @rule(sensor=st.integers(0, SENSORS - 1), dead=st.booleans())
    def sonar_dead(self, sensor: int, dead: bool) -> None:
        self.sensor_dead[sensor] = dead

    @rule()
    def board_watchdog_trips(self) -> None:
        self.watchdog_tripped = True

    @rule()
    def nan_in_the_cycle(self) -> None:
        decision = self.machine.fail("non-finite pose estimate")
        assert not decision.drive and decision.mode in HELD
        self.last_drive = False
        self._after()

    # ------------------------------------------------------------------ the caregiver
    @rule(x=st.floats(-5, 5), y=st.floats(-5, 5))
    def goto(self, x: float, y: float) -> None:
        before = self.machine.mode
        ok, _ = self.machine.request_goto(x, y)
        if before in HELD:
            assert not ok and self.machine.mode == before  # a goal never lifts a fault, a stop or manual
        if ok:
            assert self.machine.mode in DRIVING
            self.authorised = True
            self.watchdog_tripped = False  # the daemon writes MODE = AUTO on entering driving: re-armed

    @rule()
    def resume(self) -> None:
        before = self.machine.mode
        cb_in, pic_in = self._cb405(), self._pic()
        faults, _ = self.monitor.check(cb_in, pic_in, driving=False, count_sweep=False)
        status = cb_in.status if cb_in is not None else Cb405Status(0)
        obs = Observation(
            cb405_read=cb_in is not None,
            manual_active=bool(status & Cb405Status.MANUAL_ACTIVE),
            joystick_deflected=bool(status & Cb405Status.JOYSTICK_DEFLECTED),
            estop=bool(status & Cb405Status.ESTOP),
            faults=faults,
        )
        ok, _ = self.machine.request_resume(obs)
        if ok:
            assert before in HELD
            assert self.cb405_alive and not self.deflected and not self.estop and not faults
            self.authorised = True
            self.board_manual = False  # MODE written with the stick centred: the board leaves MANUAL
            if self.machine.driving:
                self.watchdog_tripped = False
        else:
            assert self.machine.mode == before

    @rule()
    def stop(self) -> None:
        ok, _ = self.machine.request_stop()
        if ok:
            assert self.machine.mode == "stopped"
        self._after()

    @rule()
    def manual(self) -> None:
        self.machine.request_manual()
        assert self.machine.mode == "manual"
        self._after()

    # ------------------------------------------------------------------ time: one cycle
    @rule(left=ranges, front=ranges, right=ranges, arrived=st.booleans())
    def cycle(self, left: float, front: float, right: float, arrived: bool) -> None:
        self.tick_ms += 1000
        if self.sweep_running:
            self.sweep_seq += 1
        if self.pic_alive:  # the monitor compares SWEEP_SEQ with the last one it read, on reads it got
            same = self.seen_sweep_seq is not None and self.sweep_seq == self.seen_sweep_seq
            self.stalled_cycles = self.stalled_cycles + 1 if same else 0
            self.seen_sweep_seq = self.sweep_seq
        before = self.machine.mode
        cb_in, pic_in = self._cb405(), self._pic()
        self.monitor.link_result("cb405", cb_in is not None)
        self.monitor.link_result("pic", pic_in is not None)
        faults, degraded = self.monitor.check(cb_in, pic_in, driving=self.machine.driving)
        status = cb_in.status if cb_in is not None else Cb405Status(0)
        decision = self.machine.observe(Observation(
            cb405_read=cb_in is not None,
            cb405_failed_out=self.monitor.failed_out("cb405"),
            manual_active=bool(status & Cb405Status.MANUAL_ACTIVE),
            joystick_deflected=bool(status & Cb405Status.JOYSTICK_DEFLECTED),
            estop=bool(status & Cb405Status.ESTOP),
            faults=faults,
            distances_m=(left, front, right),
            arrived=arrived,
            degraded=degraded,
        ))
        # time alone never lifts a hold
        if before in HELD:
            assert decision.mode in HELD, f"{before} -> {decision.mode} without a resume"
        if decision.drive:
            assert decision.mode in DRIVING
            assert self.authorised, "driving without an explicit goto/resume since the last hold"
            assert not self._faults_present() and not self.watchdog_tripped, "driving with a fault present"
            assert cb_in is not None and pic_in is not None
        if decision.mode in HELD:
            assert not decision.drive
        self.last_drive = decision.drive
        self._after()

    @invariant()
    def held_never_drives(self) -> None:
        mode = self.machine.mode
        assert mode in ("idle", "seek", "avoid", "arrived", "manual", "stopped", "fault")
        if mode in DRIVING:
            assert self.authorised

    @precondition(lambda self: self.machine.mode in HELD)
    @rule()
    def a_held_chair_refuses_goals(self) -> None:
        assert not self.machine.request_goto(1.0, 1.0)[0]


ModeChart.TestCase.settings = settings(max_examples=150 * SCALE, stateful_step_count=40, deadline=None)
TestModeChart = ModeChart.TestCase
