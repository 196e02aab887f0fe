"""The emulated CB405 (sim_hw/cb405.py behind sim_hw/slave.py), spoken to in real bytes, under random
commands, mode writes, corrupted frames, joystick, estop, motor faults, resets and time.

A small model of the spec's Behaviour section predicts the mode, the latched watchdog and CMD_SEQ_APPLIED
(checked against what the board reports over the wire), and which commands the board may apply. Whatever
the sequence: the board applies only setpoints it was sent, only in AUTO with the watchdog armed; after
an estop, a trip, a motor fault or a reset the wheels only slow down until MODE = AUTO is written again
and a new command arrives; it never leaves MANUAL, STOP or a trip by itself.
"""

from __future__ import annotations

from hypothesis import settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, rule

from firmware_protocol.frames import (
    ExceptionResponse,
    ReadResponse,
    WriteMultipleRequest,
    WriteMultipleResponse,
    WriteSingleResponse,
    decode_response,
    encode,
)
from firmware_protocol.registers import (
    CB405_HOLDING,
    Cb405Status,
    Mode,
    decode_cb405_inputs,
    read_cb405_inputs_request,
    write_holding_request,
    write_mode_request,
)
from sim_hw.cb405 import Cb405Firmware
from sim_hw.slave import ModbusSlave
from tests.fuzz.budget import SCALE

DEADBAND = 100  # per mille (the reset value; this test never changes it)
EPS_MM_S = 1e-6


class Plant:
    """The world as the CB405 senses it: encoders at rest, a settable joystick, estop and motor fault."""

    def __init__(self) -> None:
        self.joy = (0.0, 0.0)
        self.estop = False
        self.fault = False

    def encoder_counts(self) -> tuple[int, int]:
        return (0, 0)

    def joystick(self) -> tuple[float, float]:
        return self.joy

    def estop_pressed(self) -> bool:
        return self.estop

    def battery_mv(self) -> int:
        return 25200

    def motor_fault(self) -> bool:
        return self.fault


speeds_mm_s = st.sampled_from([0, 1, -1, 100, -250, 500, 1000, -1000, 1001, -1500])
joy_axis = st.sampled_from([0.0, 0.05, -0.09, 0.3, -0.8, 1.0])


class Cb405Bench(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.plant = Plant()
        self.board = Cb405Firmware(self.plant)
        self.slave = ModbusSlave(1, self.board)
        self.t = 0.0
        self.t_model = 0.0  # the time the model was last advanced to
        self.seq = 0
        self.sent: set[tuple[int, int, int]] = set()  # every (seq, left, right) put on the wire
        # the model
        self.mode = Mode.STOP
        self.tripped = False
        self.last_feed_t = 0.0
        self.watchdog_s = 1.5
        self.target = (0.0, 0.0)  # AUTO setpoints in force (mm/s)
        self.cmd_seq_applied = 0
        self.out_before = (0.0, 0.0)
        self.targets_seen: list[tuple[float, float]] = [(0.0, 0.0)]
        self.log_len = 0

    # ------------------------------------------------------------------ the model
    def _deflected(self) -> bool:
        return max(abs(round(v * 1000)) for v in self.plant.joy) > DEADBAND

    def _model_advance(self, t: float) -> None:
        """What the board does by itself up to `t`: the watchdog, then what the plant forces."""
        # The board trips when time moves on to (or past) the deadline; a deadline already behind it (the
        # watchdog just shortened) trips at its next step forward.
        if self.mode == Mode.AUTO and not self.tripped and t > self.t_model and t >= self.last_feed_t + self.watchdog_s:
            self.tripped = True
        self.t_model = max(self.t_model, t)
        if self.plant.estop:
            self.mode = Mode.STOP
        elif self._deflected() and self.mode != Mode.MANUAL:
            self.mode = Mode.MANUAL

    def _model_target(self) -> tuple[float, float]:
        if self.plant.estop or self.plant.fault or self.mode == Mode.STOP:
            return (0.0, 0.0)
        if self.mode == Mode.AUTO:
            return (0.0, 0.0) if self.tripped else self.target
        jx, jy = (round(v * 1000) if abs(round(v * 1000)) > DEADBAND else 0 for v in self.plant.joy)
        forward, turn = jy / 1000 * 250.0, jx / 1000 * 125.0
        left, right = forward + turn, forward - turn
        big = max(abs(left), abs(right))
        return (left * 250.0 / big, right * 250.0 / big) if big > 250.0 else (left, right)

    def _transact(self, raw: bytes):  # type: ignore[no-untyped-def]
        """Feed the frame at the current time; the decoded reply (or None for silence)."""
        self.targets_seen.append(self._model_target())
        self._model_advance(self.t)
        self.targets_seen.append(self._model_target())
        reply = self.slave.on_frame(raw, self.t)
        return None if reply is None else decode_response(reply)

    def _mode_write_ok(self, mode: Mode) -> bool:
        if self.plant.estop and mode != Mode.STOP:
            return False
        if self.mode == Mode.MANUAL and mode != Mode.MANUAL and self._deflected():
            return False
        if self.plant.fault and mode != Mode.STOP:
            return False
        return True

    # ------------------------------------------------------------------ the master's frames
    @rule(left=speeds_mm_s, right=speeds_mm_s, dt=st.sampled_from([0.0, 0.0, 0.5, 1.0, 2.0]))
    def command(self, left: int, right: int, dt: float) -> None:
        self.t += dt  # a command after a while (a late cycle, a lost one)
        self.seq = (self.seq + 1) & 0xFFFF
        request = WriteMultipleRequest(1, 0x100, (left & 0xFFFF, right & 0xFFFF, self.seq))
        self.sent.add((self.seq, left, right))
        reply = self._transact(encode(request))
        if max(abs(left), abs(right)) > 1000:
            assert isinstance(reply, ExceptionResponse) and reply.code == 0x03  # all or nothing
            return
        assert isinstance(reply, WriteMultipleResponse)
        self.cmd_seq_applied = self.seq
        self.last_feed_t = self.t
        if self.mode == Mode.AUTO and not self.tripped:
            self.target = (float(left), float(right))
        self.targets_seen.append(self._model_target())

    @rule(mode=st.sampled_from([Mode.STOP, Mode.AUTO, Mode.MANUAL]))
    def write_mode(self, mode: Mode) -> None:
        reply = self._transact(encode(write_mode_request(mode)))
        if not self._mode_write_ok(mode):
            assert isinstance(reply, ExceptionResponse), f"MODE = {mode.name} accepted against the rules"
            return
        assert isinstance(reply, WriteSingleResponse)
        if mode == Mode.AUTO and (self.mode != Mode.AUTO or self.tripped):
            self.target = (0.0, 0.0)  # entering AUTO starts from rest: stored setpoints are not replayed
            self.last_feed_t = self.t
        self.tripped = False
        self.mode = mode
        self.targets_seen.append(self._model_target())

    @rule(watchdog_ms=st.sampled_from([100, 500, 1500, 3000]))
    def set_watchdog(self, watchdog_ms: int) -> None:
        reply = self._transact(encode(write_holding_request(1, CB405_HOLDING, "WATCHDOG_MS", watchdog_ms)))
        assert isinstance(reply, WriteSingleResponse)
        self.watchdog_s = watchdog_ms / 1000.0

    @rule(left=speeds_mm_s, right=speeds_mm_s, at=st.integers(0, 14), xor=st.integers(1, 255))
    def corrupted_command(self, left: int, right: int, at: int, xor: int) -> None:
        """A command hit by line noise: one byte changed. The CRC catches it; the board stays silent."""
        raw = bytearray(encode(WriteMultipleRequest(1, 0x100, (left & 0xFFFF, right & 0xFFFF, (self.seq + 1) & 0xFFFF))))
        raw[at] ^= xor
        before = self.board.commands_applied
        assert self._transact(bytes(raw)) is None
        assert self.board.commands_applied == before

    @rule(jx=joy_axis, jy=joy_axis)
    def joystick(self, jx: float, jy: float) -> None:
        self.plant.joy = (jx, jy)
        self._sample()

    @rule(what=st.sampled_from(["estop", "release estop", "motor fault", "fault cleared"]))
    def button_or_fault(self, what: str) -> None:
        if what.endswith("estop"):
            self.plant.estop = what == "estop"
        else:
            self.plant.fault = what == "motor fault"
        self._sample()

    @rule()
    def power_cycle(self) -> None:
        self.targets_seen.append(self._model_target())
        self.board.reset(self.t)
        self.mode, self.tripped, self.target, self.cmd_seq_applied = Mode.STOP, False, (0.0, 0.0), 0
        self.watchdog_s, self.last_feed_t = 1.5, self.t
        self.out_before = (0.0, 0.0)  # a power cycle cuts the motors at once
        self.targets_seen = [(0.0, 0.0)]
        self._sample()

    @rule(dt=st.sampled_from([0.01, 0.1, 0.5, 1.0, 1.49, 1.51, 3.0]))
    def time_passes(self, dt: float) -> None:
        self.targets_seen.append(self._model_target())
        self.t += dt
        self._sample()

    def _sample(self) -> None:
        self.targets_seen.append(self._model_target())
        self._model_advance(self.t)
        self.board.advance(self.t)
        self.targets_seen.append(self._model_target())

    # ------------------------------------------------------------------ what must always hold
    @invariant()
    def reports_what_the_model_says(self) -> None:
        reply = self._transact(encode(read_cb405_inputs_request()))
        assert isinstance(reply, ReadResponse)
        inputs = decode_cb405_inputs(reply.values)
        assert inputs.mode_active == self.mode, "the board changed mode by itself"
        assert bool(inputs.status & Cb405Status.WATCHDOG_TRIPPED) == self.tripped
        assert bool(inputs.status & Cb405Status.MANUAL_ACTIVE) == (self.mode == Mode.MANUAL)
        assert inputs.cmd_seq_applied == self.cmd_seq_applied

    @invariant()
    def applies_only_what_was_sent_when_armed(self) -> None:
        log = list(self.board.applied_commands)
        for entry in log[self.log_len:]:
            assert (entry.seq, entry.left_mm_s, entry.right_mm_s) in self.sent, f"applied a command never sent: {entry}"
            assert entry.mode == Mode.AUTO
        self.log_len = len(log)

    @invariant()
    def wheels_only_move_toward_a_permitted_target(self) -> None:
        out = tuple(v * 1000.0 for v in self.board.wheel_output())
        if self.plant.estop or self.plant.fault:
            assert out == (0.0, 0.0), "motors not cut at once under estop / motor fault"
        for i in range(2):
            bound = max([abs(self.out_before[i])] + [abs(t[i]) for t in self.targets_seen])
            assert abs(out[i]) <= bound + EPS_MM_S, f"wheel {i} at {out[i]} mm/s beyond every permitted target"
        if all(t == (0.0, 0.0) for t in self.targets_seen):
            # held (STOP, tripped, MANUAL released, not yet commanded since AUTO): only slowing down
            for i in range(2):
                assert abs(out[i]) <= abs(self.out_before[i]) + EPS_MM_S, "a held wheel sped up"
        self.out_before = out
        self.targets_seen = [self._model_target()]


Cb405Bench.TestCase.settings = settings(max_examples=200 * SCALE, stateful_step_count=60, deadline=None)
TestCb405Bench = Cb405Bench.TestCase
