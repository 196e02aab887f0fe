"""The CB405 motion board's firmware, emulated: modes, command watchdog, joystick override, e-stop and
the wheel-speed ramp, as the spec's Behaviour section says. A time-driven state machine: time is passed
in (`advance(t)`, `handle(request, t)`), the world is read through a Cb405Plant.

Choices the spec leaves to the firmware (documented here, tested in tests/sim_hw/test_cb405.py):
- Wheel speeds ramp toward their target, each by at most ACCEL_LIMIT mm/s per second; ESTOP, a motor
  fault and a power cycle cut the motors at once (no ramp).
- AUTO applies setpoints only from a command received in AUTO with the watchdog armed. Entering AUTO
  (MODE = 1 from another mode, or re-arming after a trip) starts from setpoints 0 and restarts the
  watchdog: setpoints stored in STOP, MANUAL or while tripped are never replayed.
- Any accepted MODE write ends the watchdog latch (1 re-arms it); nothing else clears it. Only commands
  feed the watchdog: writing MODE = 1 again while armed in AUTO does not.
- The joystick is deflected when |JOY_X| or |JOY_Y| exceeds JOY_DEADBAND (per mille). MANUAL mapping:
  each axis inside the deadband counts as 0; forward = y * manual_max_mm_s, turn = x * manual_turn_mm_s,
  left = forward + turn, right = forward - turn (x > 0 turns right), both scaled down together so
  neither exceeds manual_max_mm_s; ramped like AUTO. Releasing the joystick ramps to 0 (still MANUAL).
- MODE (0x103) reads back the mode the board is in, like MODE_ACTIVE.
- MODE writes: refused 0x03 with anything but 0 while ESTOP is pressed, 0x03 with anything but 2 in
  MANUAL while the joystick is deflected, 0x04 (cannot perform) for AUTO or MANUAL under a motor fault.
- MOTORS_ENABLED: no ESTOP, no motor fault, and the board is driving (a mode other than STOP, or still
  ramping down in STOP). BATTERY_LOW below battery_low_mv.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

from firmware_protocol.errors import RegisterError
from firmware_protocol.frames import ExceptionCode
from firmware_protocol.registers import (
    CB405_BOARD_ID,
    CB405_HOLDING,
    CB405_INPUTS,
    FW_VERSION,
    Cb405Inputs,
    Cb405Status,
    Mode,
    encode_cb405_inputs,
)
from sim_hw.plant import Cb405Plant
from sim_hw.slave import RegisterBoard

# Snap a wheel to its target when this close (mm/s): float rounding of the ramp's end time.
_SNAP_MM_S = 1e-6
# The modes as plain names: an Enum member looked up on its class costs more than the comparison.
_STOP, _AUTO, _MANUAL = Mode.STOP, Mode.AUTO, Mode.MANUAL
_MOTORS_ENABLED, _MANUAL_ACTIVE, _JOYSTICK_DEFLECTED, _WATCHDOG_TRIPPED, _MOTOR_FAULT, _ESTOP, _BATTERY_LOW = (
    int(Cb405Status.MOTORS_ENABLED), int(Cb405Status.MANUAL_ACTIVE), int(Cb405Status.JOYSTICK_DEFLECTED),
    int(Cb405Status.WATCHDOG_TRIPPED), int(Cb405Status.MOTOR_FAULT), int(Cb405Status.ESTOP),
    int(Cb405Status.BATTERY_LOW),
)


@dataclass(frozen=True, slots=True)
class AppliedCommand:
    """A setpoint pair the board actually applied (in AUTO, watchdog armed)."""

    t: float
    seq: int
    left_mm_s: int
    right_mm_s: int
    mode: Mode


class Cb405Firmware(RegisterBoard):
    """The motion board. `wheel_output()` is what its motor controller drives now (configured-wheel m/s)."""

    inputs_map = CB405_INPUTS
    holding_map = CB405_HOLDING

    def __init__(
        self,
        plant: Cb405Plant,
        *,
        t0: float = 0.0,
        manual_max_mm_s: float = 250.0,
        manual_turn_mm_s: float = 125.0,
        battery_low_mv: int = 22000,
        log_size: int = 4096,
    ) -> None:
        if not (manual_max_mm_s > 0 and manual_turn_mm_s >= 0):
            raise ValueError("cb405: manual_max_mm_s must be > 0 and manual_turn_mm_s >= 0")
        self.plant = plant
        self.manual_max_mm_s = float(manual_max_mm_s)
        self.manual_turn_mm_s = float(manual_turn_mm_s)
        self.battery_low_mv = int(battery_low_mv)
        # The last `log_size` setpoint pairs applied in AUTO (about 80 B each: 330 kB, not a soak's
        # every cycle); `commands_applied` counts them all.
        self.applied_commands: deque[AppliedCommand] = deque(maxlen=log_size)
        self.commands_applied = 0
        self.resets = 0
        self.reset(t0)
        self.resets = 0

    # ------------------------------------------------------------------ state
    def reset(self, t: float) -> None:
        """Power cycle at `t`: registers to reset values, STOP, motors off at once, TICK_MS and encoders from 0."""
        self.resets += 1
        self._t = float(t)
        self._t_reset = float(t)
        self._enc_offset = tuple(self.plant.encoder_counts())
        self._holding: dict[str, int] = CB405_HOLDING.reset_values()
        self._mode = Mode.STOP
        self._tripped = False
        self._last_feed_t = float(t)
        self._target_mm_s = (0.0, 0.0)
        self._out_mm_s = [0.0, 0.0]
        self._cmd_seq_applied = 0
        self._estop = False
        self._fault = False
        self._joy = (0, 0)
        self._sampled: tuple[object, ...] | None = None  # the plant inputs _sample last applied
        self._sampled_version: int | None = None  # the plant's inputs_version when they were read
        # next_event_time() while the wheels are at their targets: it changes only when the state does
        # (a write, a reset, new plant inputs, the watchdog tripping), each of which forgets it.
        self._next_s: float | None = None
        self._sample()

    @property
    def mode(self) -> Mode:
        """The mode the board is in (MODE_ACTIVE)."""
        return self._mode

    @property
    def watchdog_tripped(self) -> bool:
        """The latched WATCHDOG_TRIPPED bit."""
        return self._tripped

    @property
    def time(self) -> float:
        """The board's time: the last `t` it was advanced to."""
        return self._t

    def holding(self, name: str) -> int:
        """A holding register's value by name (interpreted: signed for CMD_LEFT/CMD_RIGHT)."""
        CB405_HOLDING.by_name(name)
        return self._holding[name]

    def wheel_output(self) -> tuple[float, float]:
        """(left, right) speeds the motor controller drives now, m/s of the board's configured wheels."""
        return (self._out_mm_s[0] / 1000.0, self._out_mm_s[1] / 1000.0)

    def ramping(self) -> bool:
        """Whether a wheel output is moving toward its target now (linearly, until next_event_time())."""
        if self._estop or self._fault:
            return False
        target = self._target_now()
        return self._out_mm_s[0] != target[0] or self._out_mm_s[1] != target[1]

    def status(self) -> Cb405Status:
        """The STATUS bits now."""
        bits = 0  # as plain ints, one Cb405Status made at the end (an IntFlag `|` is a Python call)
        if self._motors_enabled():
            bits |= _MOTORS_ENABLED
        if self._mode == _MANUAL:
            bits |= _MANUAL_ACTIVE
        if self._deflected():
            bits |= _JOYSTICK_DEFLECTED
        if self._tripped:
            bits |= _WATCHDOG_TRIPPED
        if self._fault:
            bits |= _MOTOR_FAULT
        if self._estop:
            bits |= _ESTOP
        if self.plant.battery_mv() < self.battery_low_mv:
            bits |= _BATTERY_LOW
        return Cb405Status(bits)

    # ------------------------------------------------------------------ time
    def advance(self, t: float) -> None:
        """Run the board to `t`: sample the plant (at the board's current time), ramp, trip the watchdog
        at its exact deadline. A `t` earlier than the board's time is ignored."""
        t = float(t)
        self._sample()
        while self._t < t:
            t_next = t
            # _watchdog_deadline(), inline (the same expression)
            deadline = (self._last_feed_t + self._holding["WATCHDOG_MS"] / 1000.0
                        if self._mode == _AUTO and not self._tripped else None)
            if deadline is not None and deadline < t_next:
                t_next = deadline
            self._ramp(t_next - self._t)
            self._t = t_next
            if deadline is not None and t_next >= deadline:
                self._tripped = True
                self._next_s = None

    def next_event_time(self) -> float:
        """The next instant the board changes by itself (watchdog deadline, a wheel reaching its target);
        math.inf when it is at rest."""
        if self._next_s is not None:
            return self._next_s
        now = self._t
        best = math.inf
        deadline = self._watchdog_deadline()
        if deadline is not None and deadline > now:
            best = deadline
        out = self._out_mm_s
        target = self._target_now()
        if out[0] != target[0] or out[1] != target[1]:
            accel = self._holding["ACCEL_LIMIT"]
            for i in (0, 1):
                if out[i] != target[i]:
                    end = now + abs(target[i] - out[i]) / accel
                    if now < end < best:
                        best = end
        else:
            # At the targets only the watchdog's deadline is ahead (time reaching it trips it: forgotten).
            self._next_s = best
        return best

    def _watchdog_deadline(self) -> float | None:
        if self._mode == _AUTO and not self._tripped:
            return self._last_feed_t + self._holding["WATCHDOG_MS"] / 1000.0
        return None

    def _sample(self) -> None:
        """Read the plant and apply what it forces: ESTOP, motor fault, joystick override.

        Applying the same inputs twice changes nothing (what they force is
        already in force: only a register write or a reset could have undone
        it, and both forget the inputs applied), so unchanged inputs return early.
        """
        plant = self.plant
        # A plant that counts its input changes (the World) lets unchanged inputs be seen without reading them.
        version = getattr(plant, "inputs_version", None)
        if version is not None and version == self._sampled_version and self._sampled is not None:
            return
        self._sampled_version = version
        inputs = (plant.estop_pressed(), plant.motor_fault(), plant.joystick())
        if inputs == self._sampled:
            return
        self._sampled = inputs
        self._next_s = None
        self._estop = bool(inputs[0])
        self._fault = bool(inputs[1])
        x, y = inputs[2]
        self._joy = (_per_mille(x), _per_mille(y))
        if self._estop or self._fault:
            self._out_mm_s = [0.0, 0.0]
        if self._estop:
            self._set_mode(Mode.STOP)
        elif self._deflected() and self._mode != Mode.MANUAL:
            self._set_mode(Mode.MANUAL)

    def _ramp(self, dt: float) -> None:
        if self._estop or self._fault:
            self._out_mm_s = [0.0, 0.0]
            return
        targets = self._target_now()
        out = self._out_mm_s
        if out[0] == targets[0] and out[1] == targets[1]:
            return  # at the targets: nothing ramps
        step = self._holding["ACCEL_LIMIT"] * dt
        snap = step + _SNAP_MM_S
        for i in (0, 1):
            target = targets[i]
            diff = target - out[i]
            if abs(diff) <= snap:
                out[i] = target
            else:
                out[i] += math.copysign(step, diff)

    def _target_now(self) -> tuple[float, float]:
        mode = self._mode
        if self._estop or self._fault or mode == _STOP:
            return (0.0, 0.0)
        if mode == _AUTO:
            return (0.0, 0.0) if self._tripped else self._target_mm_s
        return self._manual_target()

    def _manual_target(self) -> tuple[float, float]:
        deadband = self._holding["JOY_DEADBAND"]
        jx, jy = (v if abs(v) > deadband else 0 for v in self._joy)
        forward = jy / 1000.0 * self.manual_max_mm_s
        turn = jx / 1000.0 * self.manual_turn_mm_s
        left, right = forward + turn, forward - turn
        biggest = max(abs(left), abs(right))
        if biggest > self.manual_max_mm_s:
            left, right = left * self.manual_max_mm_s / biggest, right * self.manual_max_mm_s / biggest
        return (left, right)

    def _deflected(self) -> bool:
        return max(abs(self._joy[0]), abs(self._joy[1])) > self._holding["JOY_DEADBAND"]

    def _motors_enabled(self) -> bool:
        if self._estop or self._fault:
            return False
        return self._mode != Mode.STOP or self._out_mm_s != [0.0, 0.0]

    def _set_mode(self, mode: Mode) -> None:
        self._mode = mode
        self._holding["MODE"] = mode

    # ------------------------------------------------------------------ registers
    def input_words(self, t: float) -> list[int]:
        """Input registers 0..13 now (the list's index is the address)."""
        left, right = self.plant.encoder_counts()
        inputs = Cb405Inputs(
            board_id=CB405_BOARD_ID,
            fw_version=FW_VERSION,
            status=self.status(),
            tick_ms=int(math.floor((self._t - self._t_reset) * 1000.0 + 1e-6)),
            enc_left=left - self._enc_offset[0],
            enc_right=right - self._enc_offset[1],
            joy_x=self._joy[0],
            joy_y=self._joy[1],
            battery_mv=min(max(int(self.plant.battery_mv()), 0), 0xFFFF),
            cmd_seq_applied=self._cmd_seq_applied,
            mode_active=self._mode,
        )
        return encode_cb405_inputs(inputs)

    def holding_words(self) -> Mapping[int, int]:
        """Holding registers 0x100..0x106."""
        return {reg.address: reg.to_words(self._holding[reg.name])[0] for reg in CB405_HOLDING}

    def write_holding(self, values: dict[str, int], t: float) -> None:
        """Apply a validated write: MODE rules first (refusing writes nothing), then the values, the mode,
        and, when CMD_SEQ is among them, the command (both setpoints together)."""
        self._sampled = None  # JOY_DEADBAND or MODE may change what the plant's inputs force
        self._next_s = None
        if "MODE" in values:
            self._check_mode_write(Mode(values["MODE"]))
        for name, value in values.items():
            if name != "MODE":
                self._holding[name] = value
        if "MODE" in values:
            self._enter_mode(Mode(values["MODE"]), t)
        if "CMD_SEQ" in values:
            self._command(t)

    def _check_mode_write(self, mode: Mode) -> None:
        if self._estop and mode != Mode.STOP:
            raise RegisterError("cb405: ESTOP is pressed; only MODE = 0 is accepted", ExceptionCode.ILLEGAL_DATA_VALUE)
        if self._mode == Mode.MANUAL and mode != Mode.MANUAL and self._deflected():
            raise RegisterError("cb405: the joystick is deflected; MANUAL cannot be left", ExceptionCode.ILLEGAL_DATA_VALUE)
        if self._fault and mode != Mode.STOP:
            raise RegisterError("cb405: motor fault; cannot drive", ExceptionCode.SERVER_DEVICE_FAILURE)

    def _enter_mode(self, mode: Mode, t: float) -> None:
        # Entering AUTO (or re-arming) starts the watchdog from setpoints 0. Writing AUTO while already
        # armed in AUTO changes nothing: only commands feed the watchdog.
        if mode == Mode.AUTO and (self._mode != Mode.AUTO or self._tripped):
            self._target_mm_s = (0.0, 0.0)
            self._last_feed_t = t
        self._tripped = False
        self._set_mode(mode)

    def _command(self, t: float) -> None:
        seq = self._holding["CMD_SEQ"]
        self._cmd_seq_applied = seq
        self._last_feed_t = t
        if self._mode == Mode.AUTO and not self._tripped:
            left, right = self._holding["CMD_LEFT"], self._holding["CMD_RIGHT"]
            self._target_mm_s = (float(left), float(right))
            self.applied_commands.append(AppliedCommand(t, seq, left, right, self._mode))
            self.commands_applied += 1


def _per_mille(deflection: float) -> int:
    if not math.isfinite(deflection):
        return 0
    return int(round(min(max(deflection, -1.0), 1.0) * 1000.0))
