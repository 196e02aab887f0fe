"""The CB405 motion board's behaviour, through real bytes: encode a request, feed the slave, decode the reply."""

from __future__ import annotations

import pytest

from firmware_protocol.frames import (
    ExceptionCode,
    ExceptionResponse,
    FunctionCode,
    ReadRequest,
    ReadResponse,
    Request,
    Response,
    WriteMultipleRequest,
    WriteMultipleResponse,
    WriteSingleRequest,
    WriteSingleResponse,
    decode_response,
    encode,
)
from firmware_protocol.registers import (
    CB405_BOARD_ID,
    CB405_HOLDING,
    Cb405Inputs,
    Cb405Status,
    Mode,
    decode_cb405_inputs,
    read_cb405_inputs_request,
    read_holding_request,
    wheel_command_request,
    write_holding_request,
    write_mode_request,
)
from sim_hw.cb405 import Cb405Firmware
from sim_hw.slave import ModbusSlave


class FakeCb405Plant:
    """A stand-in for the world: settable encoders, joystick, e-stop, battery, motor fault."""

    def __init__(self) -> None:
        self.counts = (0, 0)
        self.joy = (0.0, 0.0)
        self.estop = False
        self.battery = 25200
        self.fault = False

    def encoder_counts(self) -> tuple[int, int]:
        return self.counts

    def joystick(self) -> tuple[float, float]:
        return self.joy

    def estop_pressed(self) -> bool:
        return self.estop

    def battery_mv(self) -> int:
        return self.battery

    def motor_fault(self) -> bool:
        return self.fault


class Bench:
    """A CB405 behind its slave address, spoken to in bytes."""

    def __init__(self) -> None:
        self.plant = FakeCb405Plant()
        self.board = Cb405Firmware(self.plant)
        self.slave = ModbusSlave(1, self.board)

    def transact(self, request: Request, t: float) -> Response:
        raw = self.slave.on_frame(encode(request), t)
        assert raw is not None, "the board stayed silent"
        return decode_response(raw, expect=request)

    def inputs(self, t: float) -> Cb405Inputs:
        response = self.transact(read_cb405_inputs_request(), t)
        assert isinstance(response, ReadResponse)
        return decode_cb405_inputs(response.values)

    def holding(self, t: float) -> dict[str, int]:
        response = self.transact(read_holding_request(1, CB405_HOLDING), t)
        assert isinstance(response, ReadResponse)
        return {reg.name: reg.from_words([w]) for reg, w in zip(CB405_HOLDING, response.values)}

    def command(self, left_m_s: float, right_m_s: float, seq: int, t: float) -> Response:
        return self.transact(wheel_command_request(left_m_s, right_m_s, seq), t)

    def mode(self, mode: Mode, t: float) -> Response:
        return self.transact(write_mode_request(mode), t)

    def wheels_at(self, t: float) -> tuple[float, float]:
        self.board.advance(t)
        return self.board.wheel_output()


def _refused(response: Response, code: ExceptionCode) -> bool:
    return isinstance(response, ExceptionResponse) and response.code == code


@pytest.fixture
def bench() -> Bench:
    return Bench()


def test_after_reset_stop_setpoints_zero_motors_disabled(bench: Bench) -> None:
    inputs = bench.inputs(0.0)
    assert (inputs.board_id, inputs.fw_version, inputs.mode_active) == (CB405_BOARD_ID, 0x0100, Mode.STOP)
    assert Cb405Status.MOTORS_ENABLED not in inputs.status
    assert inputs.cmd_seq_applied == 0
    assert bench.holding(0.0) == CB405_HOLDING.reset_values()


def test_stop_stores_setpoints_without_applying_them(bench: Bench) -> None:
    assert bench.command(0.2, 0.2, 5, 0.0) == WriteMultipleResponse(1, 0x100, 3)
    assert bench.inputs(0.1).cmd_seq_applied == 5
    assert bench.holding(0.1)["CMD_LEFT"] == 200
    assert bench.wheels_at(2.0) == (0.0, 0.0)
    assert list(bench.board.applied_commands) == []


def test_auto_tracks_the_command_ramped_by_accel_limit(bench: Bench) -> None:
    bench.mode(Mode.AUTO, 0.0)
    bench.command(0.25, -0.1, 1, 0.0)
    assert bench.board.next_event_time() == pytest.approx(0.4)  # right wheel reaches -100 mm/s at 250 mm/s^2
    left, right = bench.wheels_at(0.2)
    assert left == pytest.approx(0.05) and right == pytest.approx(-0.05)
    assert bench.wheels_at(0.4) == pytest.approx((0.1, -0.1))
    assert bench.board.next_event_time() == pytest.approx(1.0)
    assert bench.wheels_at(1.0) == pytest.approx((0.25, -0.1))
    assert Cb405Status.MOTORS_ENABLED in bench.inputs(1.0).status
    applied = list(bench.board.applied_commands)
    assert [(a.t, a.seq, a.left_mm_s, a.right_mm_s, a.mode) for a in applied] == [(0.0, 1, 250, -100, Mode.AUTO)]


def test_a_higher_accel_limit_ramps_faster(bench: Bench) -> None:
    bench.transact(write_holding_request(1, CB405_HOLDING, "ACCEL_LIMIT", 1000), 0.0)
    bench.mode(Mode.AUTO, 0.0)
    bench.command(0.5, 0.5, 1, 0.0)
    assert bench.wheels_at(0.25) == pytest.approx((0.25, 0.25))
    assert bench.wheels_at(0.5) == pytest.approx((0.5, 0.5))


def test_both_setpoints_are_applied_together_and_a_lone_setpoint_write_is_not_a_command(bench: Bench) -> None:
    bench.mode(Mode.AUTO, 0.0)
    bench.transact(WriteSingleRequest(1, 0x100, 300), 0.0)  # CMD_LEFT alone: stored, no CMD_SEQ
    assert bench.wheels_at(0.5) == (0.0, 0.0)
    assert bench.inputs(0.5).cmd_seq_applied == 0
    bench.transact(WriteSingleRequest(1, 0x102, 9), 0.5)  # CMD_SEQ alone: a command with both stored setpoints
    assert bench.inputs(0.5).cmd_seq_applied == 9
    assert bench.wheels_at(1.5) == pytest.approx((0.25, 0.0))
    assert bench.board.applied_commands[-1].left_mm_s == 300


def test_setpoints_and_mode_in_one_write(bench: Bench) -> None:
    write = WriteMultipleRequest(1, 0x100, (100, 100, 3, Mode.AUTO))
    assert bench.transact(write, 0.0) == WriteMultipleResponse(1, 0x100, 4)
    assert bench.wheels_at(0.4) == pytest.approx((0.1, 0.1))


def test_watchdog_trips_latches_and_re_arms_only_on_a_mode_write(bench: Bench) -> None:
    bench.mode(Mode.AUTO, 0.0)
    bench.command(0.2, 0.2, 1, 0.0)
    assert bench.board.next_event_time() == pytest.approx(0.8)
    bench.board.advance(0.8)
    assert bench.board.next_event_time() == pytest.approx(1.5)  # the watchdog deadline
    assert Cb405Status.WATCHDOG_TRIPPED not in bench.inputs(1.49).status
    inputs = bench.inputs(1.5)
    assert Cb405Status.WATCHDOG_TRIPPED in inputs.status
    assert inputs.mode_active == Mode.AUTO
    assert bench.wheels_at(1.9) == pytest.approx((0.1, 0.1))  # ramping down from 1.5 s
    assert bench.wheels_at(2.3) == (0.0, 0.0)
    # later commands are stored, not applied
    bench.command(0.2, 0.2, 2, 2.5)
    assert bench.inputs(2.5).cmd_seq_applied == 2
    assert bench.wheels_at(3.5) == (0.0, 0.0)
    assert Cb405Status.WATCHDOG_TRIPPED in bench.inputs(60.0).status  # never clears by itself
    assert len(bench.board.applied_commands) == 1
    # MODE = AUTO re-arms and clears; the stored setpoints are not replayed
    bench.mode(Mode.AUTO, 60.0)
    assert Cb405Status.WATCHDOG_TRIPPED not in bench.inputs(60.0).status
    assert bench.wheels_at(60.5) == (0.0, 0.0)
    bench.command(0.1, 0.1, 3, 60.5)
    assert bench.wheels_at(61.0) == pytest.approx((0.1, 0.1))
    # and the re-armed watchdog trips again
    assert Cb405Status.WATCHDOG_TRIPPED in bench.inputs(62.0).status


def test_commands_within_the_watchdog_keep_it_fed(bench: Bench) -> None:
    bench.transact(write_holding_request(1, CB405_HOLDING, "WATCHDOG_MS", 300), 0.0)
    bench.mode(Mode.AUTO, 0.0)
    for i in range(40):
        bench.command(0.2, 0.2, i, i * 0.25)
    assert Cb405Status.WATCHDOG_TRIPPED not in bench.inputs(39 * 0.25 + 0.29).status
    assert bench.wheels_at(39 * 0.25 + 0.29) == pytest.approx((0.2, 0.2))
    assert Cb405Status.WATCHDOG_TRIPPED in bench.inputs(39 * 0.25 + 0.3).status


def test_rewriting_auto_does_not_feed_the_watchdog(bench: Bench) -> None:
    bench.mode(Mode.AUTO, 0.0)
    bench.command(0.2, 0.2, 1, 0.0)
    for i in range(1, 8):
        assert bench.mode(Mode.AUTO, i * 0.2) == WriteSingleResponse(1, 0x103, 1)
    assert Cb405Status.WATCHDOG_TRIPPED in bench.inputs(1.5).status
    assert bench.wheels_at(2.3) == (0.0, 0.0)


def test_watchdog_range(bench: Bench) -> None:
    assert _refused(bench.transact(WriteSingleRequest(1, 0x104, 99), 0.0), ExceptionCode.ILLEGAL_DATA_VALUE)
    assert _refused(bench.transact(WriteSingleRequest(1, 0x104, 10001), 0.0), ExceptionCode.ILLEGAL_DATA_VALUE)
    assert bench.transact(WriteSingleRequest(1, 0x104, 100), 0.0) == WriteSingleResponse(1, 0x104, 100)
    assert bench.holding(0.0)["WATCHDOG_MS"] == 100


def test_joystick_overrides_auto_and_drives_with_its_own_mapping(bench: Bench) -> None:
    bench.mode(Mode.AUTO, 0.0)
    bench.command(0.2, 0.2, 1, 0.0)
    bench.board.advance(1.0)
    bench.plant.joy = (0.0, 0.5)  # half forward
    inputs = bench.inputs(1.0)
    assert inputs.mode_active == Mode.MANUAL
    assert {Cb405Status.MANUAL_ACTIVE, Cb405Status.JOYSTICK_DEFLECTED} <= set(inputs.status)
    assert (inputs.joy_x, inputs.joy_y) == (0, 500)
    bench.command(0.0, 0.0, 2, 1.0)  # ignored in MANUAL
    assert bench.wheels_at(2.0) == pytest.approx((0.125, 0.125))
    assert len(bench.board.applied_commands) == 1
    bench.plant.joy = (1.0, 0.0)  # full right: spin right
    assert bench.wheels_at(4.0) == pytest.approx((0.125, -0.125))
    bench.plant.joy = (1.0, 1.0)  # forward right, scaled to the manual top speed
    left, right = bench.wheels_at(8.0)
    assert left == pytest.approx(0.25) and right == pytest.approx(0.25 * 125 / 375)


def test_joystick_overrides_stop_but_not_inside_the_deadband(bench: Bench) -> None:
    bench.plant.joy = (0.05, -0.09)
    assert bench.inputs(0.0).mode_active == Mode.STOP
    bench.plant.joy = (0.0, -0.11)
    assert bench.inputs(0.0).mode_active == Mode.MANUAL
    assert bench.wheels_at(1.0)[0] < 0  # backwards


def test_manual_cannot_be_left_while_deflected_and_release_stops(bench: Bench) -> None:
    bench.plant.joy = (0.0, 1.0)
    bench.board.advance(0.0)
    for mode in (Mode.AUTO, Mode.STOP):
        assert _refused(bench.mode(mode, 0.5), ExceptionCode.ILLEGAL_DATA_VALUE)
        assert bench.inputs(0.5).mode_active == Mode.MANUAL
    assert bench.wheels_at(1.0) == pytest.approx((0.25, 0.25))
    bench.plant.joy = (0.0, 0.0)  # released
    assert bench.inputs(1.0).mode_active == Mode.MANUAL
    assert bench.wheels_at(2.0) == (0.0, 0.0)
    assert bench.mode(Mode.AUTO, 2.0) == WriteSingleResponse(1, 0x103, 1)
    assert bench.inputs(2.0).mode_active == Mode.AUTO


def test_estop_cuts_motors_at_once_and_refuses_modes_but_stop(bench: Bench) -> None:
    bench.mode(Mode.AUTO, 0.0)
    bench.command(0.2, 0.2, 1, 0.0)
    bench.board.advance(1.0)
    assert bench.board.wheel_output() == pytest.approx((0.2, 0.2))
    bench.plant.estop = True
    inputs = bench.inputs(1.0)
    assert bench.board.wheel_output() == (0.0, 0.0)  # at once, no ramp
    assert inputs.mode_active == Mode.STOP
    assert Cb405Status.ESTOP in inputs.status and Cb405Status.MOTORS_ENABLED not in inputs.status
    for mode in (Mode.AUTO, Mode.MANUAL):
        assert _refused(bench.mode(mode, 1.1), ExceptionCode.ILLEGAL_DATA_VALUE)
    assert not isinstance(bench.mode(Mode.STOP, 1.1), ExceptionResponse)
    bench.plant.joy = (0.0, 1.0)  # the joystick cannot take over either
    bench.command(0.2, 0.2, 2, 1.2)
    assert bench.inputs(1.5).mode_active == Mode.STOP
    assert bench.wheels_at(3.0) == (0.0, 0.0)
    # released: the board stays in STOP until told (the joystick, still deflected, takes over as in STOP)
    bench.plant.joy = (0.0, 0.0)
    bench.plant.estop = False
    assert bench.inputs(3.0).mode_active == Mode.STOP
    assert not isinstance(bench.mode(Mode.AUTO, 3.0), ExceptionResponse)


def test_motor_fault_stops_at_once_and_auto_is_refused_with_device_failure(bench: Bench) -> None:
    bench.mode(Mode.AUTO, 0.0)
    bench.command(0.2, 0.2, 1, 0.0)
    bench.board.advance(1.0)
    bench.plant.fault = True
    assert Cb405Status.MOTOR_FAULT in bench.inputs(1.0).status
    assert bench.board.wheel_output() == (0.0, 0.0)
    assert _refused(bench.mode(Mode.AUTO, 1.1), ExceptionCode.SERVER_DEVICE_FAILURE)
    assert not isinstance(bench.mode(Mode.STOP, 1.1), ExceptionResponse)


def test_a_refused_multiple_write_writes_nothing(bench: Bench) -> None:
    bench.plant.estop = True
    refused = bench.transact(WriteMultipleRequest(1, 0x100, (100, 100, 9, Mode.AUTO)), 0.0)
    assert _refused(refused, ExceptionCode.ILLEGAL_DATA_VALUE)
    held = bench.holding(0.0)
    assert (held["CMD_LEFT"], held["CMD_SEQ"]) == (0, 0)
    assert bench.inputs(0.0).cmd_seq_applied == 0
    # a value out of range in the middle of a write: nothing before it is written either
    refused = bench.transact(WriteMultipleRequest(1, 0x104, (500, 5000, 50)), 0.0)
    assert _refused(refused, ExceptionCode.ILLEGAL_DATA_VALUE)
    held = bench.holding(0.0)
    assert (held["WATCHDOG_MS"], held["ACCEL_LIMIT"], held["JOY_DEADBAND"]) == (1500, 250, 100)


@pytest.mark.parametrize(
    "request_",
    [
        ReadRequest(1, FunctionCode.READ_INPUT, 0, 15),
        ReadRequest(1, FunctionCode.READ_INPUT, 14, 1),
        ReadRequest(1, FunctionCode.READ_HOLDING, 0xFF, 2),
        ReadRequest(1, FunctionCode.READ_HOLDING, 0x106, 2),
        WriteSingleRequest(1, 0x107, 0),
        WriteSingleRequest(1, 2, 0),  # an input register is not writable
        WriteMultipleRequest(1, 0x105, (250, 100, 0)),
    ],
)
def test_undefined_addresses_are_illegal_data_address(bench: Bench, request_: Request) -> None:
    assert _refused(bench.transact(request_, 0.0), ExceptionCode.ILLEGAL_DATA_ADDRESS)


def test_values_out_of_range_are_illegal_data_value(bench: Bench) -> None:
    for register, value in ((0x100, 1001), (0x101, 0x10000 - 1001), (0x103, 3), (0x105, 9), (0x106, 501)):
        assert _refused(bench.transact(WriteSingleRequest(1, register, value), 0.0), ExceptionCode.ILLEGAL_DATA_VALUE)
    assert bench.holding(0.0) == CB405_HOLDING.reset_values()


def test_encoders_wrap_and_count_from_reset(bench: Bench) -> None:
    bench.plant.counts = (2**31 + 10, -5)
    inputs = bench.inputs(0.0)
    assert inputs.enc_left == -(2**31) + 10
    assert inputs.enc_right == -5
    bench.board.reset(1.0)
    assert (bench.inputs(1.0).enc_left, bench.inputs(1.0).enc_right) == (0, 0)
    bench.plant.counts = (2**31 + 110, -6)
    assert (bench.inputs(1.1).enc_left, bench.inputs(1.1).enc_right) == (100, -1)


def test_tick_counts_from_reset_and_wraps(bench: Bench) -> None:
    assert bench.inputs(2.5).tick_ms == 2500
    bench.board.reset(3.0)
    assert bench.inputs(3.25).tick_ms == 250
    assert bench.inputs(3.0 + 4294967.5).tick_ms == 4294967500 - 2**32


def test_battery_low(bench: Bench) -> None:
    assert Cb405Status.BATTERY_LOW not in bench.inputs(0.0).status
    bench.plant.battery = 21500
    inputs = bench.inputs(0.0)
    assert Cb405Status.BATTERY_LOW in inputs.status and inputs.battery_mv == 21500


def test_reset_is_a_power_cycle(bench: Bench) -> None:
    bench.transact(write_holding_request(1, CB405_HOLDING, "ACCEL_LIMIT", 1000), 0.0)
    bench.mode(Mode.AUTO, 0.0)
    bench.command(0.3, 0.3, 77, 0.0)
    bench.board.advance(0.5)
    bench.board.reset(0.5)
    assert bench.board.wheel_output() == (0.0, 0.0)
    inputs = bench.inputs(0.5)
    assert (inputs.mode_active, inputs.cmd_seq_applied, inputs.tick_ms) == (Mode.STOP, 0, 0)
    assert bench.holding(0.5) == CB405_HOLDING.reset_values()


def test_next_event_time_is_infinite_at_rest(bench: Bench) -> None:
    assert bench.board.next_event_time() == float("inf")
    bench.mode(Mode.AUTO, 0.0)
    assert bench.board.next_event_time() == pytest.approx(1.5)  # the watchdog runs from the MODE write


# ---------------------------------------------------------------------------------------------- state machine

from hypothesis import settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule  # noqa: E402


class Cb405Machine(RuleBasedStateMachine):
    """Random writes, joystick, e-stop, faults and time against the safety properties of the board."""

    def __init__(self) -> None:
        super().__init__()
        self.bench = Bench()
        self.t = 0.0
        self.seq = 0
        self._note_stop()
        self.tripped_before = False

    # what the board must never do ------------------------------------------------------------------
    def _peak_mm_s(self) -> float:
        return max(abs(v) for v in self.bench.board.wheel_output()) * 1000.0

    def _note_stop(self) -> None:
        # Start of a STOP period: from here the wheels may only slow down, at ACCEL_LIMIT or faster.
        self.stop_since = self.t
        self.stop_peak = self._peak_mm_s()
        self.stop_accel = self.bench.board.holding("ACCEL_LIMIT")

    def _observe(self, mode_before: Mode, deflected_before: bool, mode_write_accepted: bool) -> None:
        board = self.bench.board
        inputs = self.bench.inputs(self.t)
        mode = inputs.mode_active
        if self.bench.plant.estop:
            assert board.wheel_output() == (0.0, 0.0), "moving with ESTOP pressed"
            assert mode == Mode.STOP
        if mode == Mode.STOP:
            if mode_before != Mode.STOP:
                self._note_stop()
            allowed = max(0.0, self.stop_peak - self.stop_accel * (self.t - self.stop_since)) + 1e-6
            assert self._peak_mm_s() <= allowed, "still moving in STOP after the ramp time"
        if mode_before == Mode.MANUAL and deflected_before and self.bench.board._deflected() and not self.bench.plant.estop:
            assert mode == Mode.MANUAL, "left MANUAL while the joystick was deflected"
        tripped = Cb405Status.WATCHDOG_TRIPPED in inputs.status
        if self.tripped_before and not mode_write_accepted:
            assert tripped, "the watchdog latch cleared by itself"
        self.tripped_before = tripped
        assert self._peak_mm_s() <= 1000.0

    def _before(self) -> tuple[Mode, bool]:
        return self.bench.board.mode, self.bench.board._deflected()

    def _stop_accel_update(self) -> None:
        self.stop_accel = min(self.stop_accel, self.bench.board.holding("ACCEL_LIMIT"))

    # what happens ----------------------------------------------------------------------------------
    @rule(dt=st.one_of(st.floats(0.0, 0.5), st.floats(0.5, 8.0)))
    def time_passes(self, dt: float) -> None:
        before = self._before()
        self.t += dt
        self.bench.board.advance(self.t)
        self._observe(*before, mode_write_accepted=False)

    @rule(left=st.integers(-1000, 1000), right=st.integers(-1000, 1000))
    def command(self, left: int, right: int) -> None:
        before = self._before()
        self.seq += 1
        self.bench.command(left / 1000.0, right / 1000.0, self.seq, self.t)
        self._observe(*before, mode_write_accepted=False)

    @rule()
    def write_auto(self) -> None:
        self.write_mode(Mode.AUTO)

    @rule(mode=st.sampled_from(list(Mode)))
    def write_mode(self, mode: Mode) -> None:
        before = self._before()
        response = self.bench.mode(mode, self.t)
        accepted = not isinstance(response, ExceptionResponse)
        if before[0] == Mode.MANUAL and before[1] and mode != Mode.MANUAL:
            assert not accepted
        self._observe(*before, mode_write_accepted=accepted)

    @rule(name=st.sampled_from(["WATCHDOG_MS", "ACCEL_LIMIT", "JOY_DEADBAND"]), raw=st.integers(0, 0xFFFF))
    def write_setting(self, name: str, raw: int) -> None:
        before = self._before()
        register = CB405_HOLDING.by_name(name)
        self.bench.transact(WriteSingleRequest(1, register.address, raw), self.t)
        self._stop_accel_update()
        self._observe(*before, mode_write_accepted=False)

    @rule(x=st.sampled_from([-1.0, -0.3, 0.0, 0.05, 0.2, 1.0]), y=st.sampled_from([-1.0, -0.12, 0.0, 0.08, 0.5, 1.0]))
    def joystick(self, x: float, y: float) -> None:
        self._joystick(x, y)

    @rule()
    def release_joystick(self) -> None:
        self._joystick(0.0, 0.0)

    def _joystick(self, x: float, y: float) -> None:
        before = self._before()
        self.bench.plant.joy = (x, y)
        self.bench.board.advance(self.t)
        self._observe(*before, mode_write_accepted=False)

    @rule(pressed=st.booleans())
    def estop(self, pressed: bool) -> None:
        before = self._before()
        self.bench.plant.estop = pressed
        self.bench.board.advance(self.t)
        self._observe(*before, mode_write_accepted=False)

    @precondition(lambda self: self.bench.board.mode == Mode.AUTO)
    @rule()
    def next_event(self) -> None:
        before = self._before()
        t_next = self.bench.board.next_event_time()
        if t_next != float("inf"):
            assert t_next > self.t
            self.t = t_next
            self.bench.board.advance(self.t)
        self._observe(*before, mode_write_accepted=False)

    @invariant()
    def mode_register_reads_the_active_mode(self) -> None:
        assert self.bench.board.holding("MODE") == self.bench.board.mode


TestCb405Machine = Cb405Machine.TestCase
TestCb405Machine.settings = settings(max_examples=100, stateful_step_count=30, deadline=None)


def test_ramping_says_whether_the_outputs_are_still_moving(bench: Bench) -> None:
    bench.mode(Mode.AUTO, 0.0)
    assert not bench.board.ramping()
    bench.command(0.2, 0.1, 1, 0.0)
    assert bench.wheels_at(0.4) == pytest.approx((0.1, 0.1)) and bench.board.ramping()
    assert bench.wheels_at(0.8) == pytest.approx((0.2, 0.1)) and not bench.board.ramping()
    bench.plant.estop = True  # the motors are cut at once: nothing ramps
    assert bench.wheels_at(0.9) == (0.0, 0.0) and not bench.board.ramping()


def test_the_plant_is_obeyed_again_after_a_write_changes_what_it_forces(bench: Bench) -> None:
    bench.plant.joy = (0.0, 0.09)  # inside the reset deadband (100 per mille): not deflected
    bench.board.advance(0.1)
    assert bench.board.mode == Mode.STOP
    bench.transact(write_holding_request(1, CB405_HOLDING, "JOY_DEADBAND", 50), 0.2)
    bench.board.advance(0.3)  # the same joystick is now deflected: MANUAL takes over
    assert bench.board.mode == Mode.MANUAL


def test_a_long_run_keeps_the_applied_command_log_bounded(bench: Bench) -> None:
    """Issue 12 item 11: 80 B a cycle, kept for a whole soak (100 000 entries); now the last 4096."""
    bench.mode(Mode.AUTO, 0.0)
    for seq in range(1, 10_001):
        bench.command(0.1, 0.1, seq & 0xFFFF, seq * 0.001)
    assert bench.board.commands_applied == 10_000
    assert len(bench.board.applied_commands) == 4096
    assert bench.board.applied_commands[-1].seq == 10_000
