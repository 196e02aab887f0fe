"""Both boards' register maps as data (the single source for the daemon and the emulator) and typed helpers.

Units at this boundary are the firmware's (mm, mm/s, ms, per mille, counts); the helpers convert to
and from SI (m, m/s) where the daemon needs it. Raw register values are u16 (0..65535) on the wire;
32-bit values take two registers, high word first; signed values are two's complement.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, fields
from enum import Enum, IntEnum, IntFlag
from typing import Literal

from firmware_protocol.errors import RegisterError
from firmware_protocol.frames import (
    ExceptionCode,
    FunctionCode,
    ReadRequest,
    WriteMultipleRequest,
    WriteSingleRequest,
)

CB405_ADDRESS = 1
PIC_ADDRESS = 2
CB405_BOARD_ID = 0xCB05
PIC_BOARD_ID = 0x0877
FW_VERSION = 0x0100
PIC_CHANNELS = 8
RANGE_NO_ECHO = 0
RANGE_MISSING = 0xFFFF
AGE_MAX_MS = 0xFFFF
WHEEL_SPEED_LIMIT_MM_S = 1000

Kind = Literal["u16", "i16", "u32", "i32", "bits"]
Access = Literal["input", "holding"]

_WIDTH = {"u16": 1, "i16": 1, "bits": 1, "u32": 2, "i32": 2}
_NATURAL = {"u16": (0, 0xFFFF), "bits": (0, 0xFFFF), "i16": (-0x8000, 0x7FFF), "u32": (0, 0xFFFFFFFF), "i32": (-0x80000000, 0x7FFFFFFF)}


class Mode(IntEnum):
    """CB405 MODE / MODE_ACTIVE."""

    STOP = 0
    AUTO = 1
    MANUAL = 2


class Cb405Status(IntFlag):
    """CB405 STATUS bits."""

    MOTORS_ENABLED = 1 << 0
    MANUAL_ACTIVE = 1 << 1
    JOYSTICK_DEFLECTED = 1 << 2
    WATCHDOG_TRIPPED = 1 << 3
    MOTOR_FAULT = 1 << 4
    ESTOP = 1 << 5
    BATTERY_LOW = 1 << 6


class PicStatus(IntFlag):
    """PIC STATUS bits."""

    RANGING = 1 << 0
    BUS_FAULT = 1 << 1


@dataclass(frozen=True, slots=True)
class Register:
    """One register (two consecutive addresses for u32/i32). `minimum`/`maximum` are in the register's
    own interpretation (signed for i16/i32); `reset` is the value after a board reset (None = live)."""

    address: int
    name: str
    kind: Kind
    unit: str
    minimum: int
    maximum: int
    reset: int | None
    access: Access
    doc: str

    @property
    def width(self) -> int:
        """Number of 16-bit registers it takes."""
        return _WIDTH[self.kind]

    def check(self, value: int) -> None:
        """Raise RegisterError (code 0x03) unless `value` (interpreted) is within the register's range."""
        if not isinstance(value, int) or not self.minimum <= value <= self.maximum:
            raise RegisterError(
                f"{self.name} (0x{self.address:03X}) accepts {self.minimum}..{self.maximum}, got {value!r}",
                ExceptionCode.ILLEGAL_DATA_VALUE,
            )

    def to_words(self, value: int) -> tuple[int, ...]:
        """The raw u16 words of an interpreted value (32-bit high word first, two's complement, wrapping)."""
        if self.width == 2:
            raw = value & 0xFFFFFFFF
            return (raw >> 16, raw & 0xFFFF)
        return (value & 0xFFFF,)

    def from_words(self, words: Sequence[int]) -> int:
        """The interpreted value of raw u16 words."""
        if self.width == 2:
            raw = (words[0] << 16) | words[1]
            return raw - (1 << 32) if self.kind == "i32" and raw & 0x80000000 else raw
        raw = words[0]
        return raw - (1 << 16) if self.kind == "i16" and raw & 0x8000 else raw


class RegisterMap:
    """One block of registers (a board's inputs or its holding registers): lookup, span and value checks."""

    def __init__(self, board: str, access: Access, registers: Iterable[Register]) -> None:
        self.board = board
        self.access = access
        self.registers: tuple[Register, ...] = tuple(sorted(registers, key=lambda r: r.address))
        self._by_name = {r.name: r for r in self.registers}
        if len(self._by_name) != len(self.registers):
            raise ValueError(f"{board}: duplicate register names in the {access} map")
        self._by_address: dict[int, Register] = {}
        for r in self.registers:
            if r.access != access:
                raise ValueError(f"{board}: {r.name} is not a {access} register")
            for a in range(r.address, r.address + r.width):
                if a in self._by_address:
                    raise ValueError(f"{board}: {r.name} overlaps {self._by_address[a].name} at 0x{a:03X}")
                self._by_address[a] = r
        self._good_spans: set[tuple[int, int]] = set()  # spans check_span has passed (the few a master reads)
        # (name, address, width, signed) of every register in address order, for the block codecs.
        self.codec: tuple[tuple[str, int, int, bool], ...] = tuple(
            (r.name, r.address, r.width, r.kind in ("i16", "i32")) for r in self.registers
        )

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self.registers)

    def __len__(self) -> int:
        return len(self.registers)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def by_name(self, name: str) -> Register:
        """The register called `name`; KeyError names the board when there is none."""
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"{self.board} has no {self.access} register {name!r}") from None

    def by_address(self, address: int) -> Register:
        """The register covering `address` (either word of a 32-bit one); RegisterError (0x02) if none."""
        try:
            return self._by_address[address]
        except KeyError:
            raise RegisterError(
                f"{self.board} has no {self.access} register at 0x{address:03X}", ExceptionCode.ILLEGAL_DATA_ADDRESS
            ) from None

    def addresses(self) -> range:
        """From the first to past the last address (there may be holes)."""
        first = self.registers[0].address
        last = self.registers[-1]
        return range(first, last.address + last.width)

    def check_span(self, start: int, count: int) -> None:
        """Raise RegisterError (code 0x02) unless every address of start..start+count-1 is defined."""
        if (start, count) in self._good_spans:
            return
        for a in range(start, start + count):
            if a not in self._by_address:
                raise RegisterError(
                    f"{self.board}: {self.access} registers 0x{start:03X}..0x{start + count - 1:03X} include "
                    f"undefined 0x{a:03X}",
                    ExceptionCode.ILLEGAL_DATA_ADDRESS,
                )
        if len(self._good_spans) < 256:
            self._good_spans.add((start, count))

    def check_write(self, start: int, words: Sequence[int]) -> dict[str, int]:
        """Validate writing raw `words` from `start`: every address defined (else 0x02), whole 32-bit
        registers only and every value in range (else 0x03). Returns {name: interpreted value} in
        address order; nothing is written by this call (all or nothing is the caller's to keep)."""
        self.check_span(start, len(words))
        out: dict[str, int] = {}
        i = 0
        while i < len(words):
            reg = self._by_address[start + i]
            if reg.address != start + i or i + reg.width > len(words):
                raise RegisterError(f"{self.board}: a write must cover all of {reg.name}", ExceptionCode.ILLEGAL_DATA_VALUE)
            value = reg.from_words(words[i : i + reg.width])
            reg.check(value)
            out[reg.name] = value
            i += reg.width
        return out

    def reset_values(self) -> dict[str, int]:
        """{name: reset value} of the registers that have one."""
        return {r.name: r.reset for r in self.registers if r.reset is not None}


def _reg(address: int, name: str, kind: Kind, unit: str, access: Access, doc: str,
         minimum: int | None = None, maximum: int | None = None, reset: int | None = None) -> Register:
    lo, hi = _NATURAL[kind]
    return Register(address, name, kind, unit, lo if minimum is None else minimum, hi if maximum is None else maximum,
                    reset, access, doc)


# ----------------------------------------------------------------------------------------- CB405 (address 1)

CB405_INPUTS = RegisterMap("cb405", "input", [
    _reg(0, "BOARD_ID", "u16", "", "input", "0xCB05", reset=CB405_BOARD_ID),
    _reg(1, "FW_VERSION", "u16", "", "input", "major*256 + minor", reset=FW_VERSION),
    _reg(2, "STATUS", "bits", "", "input", "Cb405Status bits", reset=0),
    _reg(3, "TICK_MS", "u32", "ms", "input", "time since board reset; wraps at 2^32", reset=0),
    _reg(5, "ENC_LEFT", "i32", "counts", "input", "cumulative left wheel count; wraps; forward positive"),
    _reg(7, "ENC_RIGHT", "i32", "counts", "input", "cumulative right wheel count; wraps; forward positive"),
    _reg(9, "JOY_X", "i16", "per mille", "input", "joystick deflection, positive = right", -1000, 1000),
    _reg(10, "JOY_Y", "i16", "per mille", "input", "joystick deflection, positive = forward", -1000, 1000),
    _reg(11, "BATTERY_MV", "u16", "mV", "input", "battery voltage (24 V system)"),
    _reg(12, "CMD_SEQ_APPLIED", "u16", "", "input", "CMD_SEQ of the last command the board accepted", reset=0),
    _reg(13, "MODE_ACTIVE", "u16", "", "input", "the mode the board is in now (Mode)", 0, 2, reset=Mode.STOP),
])

CB405_HOLDING = RegisterMap("cb405", "holding", [
    _reg(0x100, "CMD_LEFT", "i16", "mm/s", "holding", "left wheel setpoint", -1000, 1000, 0),
    _reg(0x101, "CMD_RIGHT", "i16", "mm/s", "holding", "right wheel setpoint", -1000, 1000, 0),
    _reg(0x102, "CMD_SEQ", "u16", "", "holding", "command sequence number; a write including it is a command", 0, 0xFFFF, 0),
    _reg(0x103, "MODE", "u16", "", "holding", "0 STOP, 1 AUTO, 2 MANUAL", 0, 2, Mode.STOP),
    _reg(0x104, "WATCHDOG_MS", "u16", "ms", "holding", "command watchdog in AUTO", 100, 10000, 1500),
    _reg(0x105, "ACCEL_LIMIT", "u16", "mm/s^2", "holding", "wheel speed ramp", 10, 2000, 250),
    _reg(0x106, "JOY_DEADBAND", "u16", "per mille", "holding", "joystick deflection that takes over", 0, 500, 100),
])

CB405_INPUT_COUNT = 14  # registers 0..13, one read
CB405_CMD_START = 0x100
CB405_MODE_REGISTER = 0x103

# ----------------------------------------------------------------------------------------- PIC (address 2)

PIC_INPUTS = RegisterMap("pic", "input", [
    _reg(0, "BOARD_ID", "u16", "", "input", "0x0877", reset=PIC_BOARD_ID),
    _reg(1, "FW_VERSION", "u16", "", "input", "major*256 + minor", reset=FW_VERSION),
    _reg(2, "STATUS", "bits", "", "input", "PicStatus bits", reset=0),
    _reg(3, "SENSOR_COUNT", "u16", "", "input", "channels fitted", 1, PIC_CHANNELS),
    _reg(4, "SWEEP_SEQ", "u16", "", "input", "+1 after each completed sweep; wraps", reset=0),
    _reg(5, "TICK_MS", "u32", "ms", "input", "time since board reset; wraps at 2^32", reset=0),
    *(_reg(a, f"RESERVED_{a}", "u16", "", "input", "reserved, reads 0", 0, 0, 0) for a in range(7, 16)),
    *(_reg(16 + i, f"RANGE_{i}", "u16", "mm", "input",
           f"latest range of sensor {i}; 0 = no echo, 0xFFFF = missing/disabled/faulted", reset=RANGE_MISSING)
      for i in range(PIC_CHANNELS)),
    *(_reg(24 + i, f"AGE_{i}", "u16", "ms", "input", f"time since RANGE_{i} was measured, saturating",
           reset=AGE_MAX_MS) for i in range(PIC_CHANNELS)),
])

PIC_HOLDING = RegisterMap("pic", "holding", [
    _reg(0x100, "ENABLE_MASK", "bits", "", "holding", "bit i enables sensor i; reset: all fitted", 0, 0xFF),
    _reg(0x101, "MAX_RANGE_MM", "u16", "mm", "holding", "ranging cut-off", 430, 11000, 3000),
    _reg(0x102, "SRF08_GAIN", "u16", "", "holding", "SRF08 analogue gain", 0, 31, 31),
])

PIC_INPUT_COUNT = 32  # registers 0..31, one read


# ----------------------------------------------------------------------------------------- typed blocks


def _words_to_fields(block: RegisterMap, values: Sequence[int], count: int) -> dict[str, int]:
    if len(values) != count:
        raise RegisterError(f"{block.board} input block has {count} registers, got {len(values)}")
    # the common case in C (plain ints in range); otherwise name the first bad one
    if not (set(map(type, values)) == {int} and min(values) >= 0 and max(values) <= 0xFFFF):
        for i, v in enumerate(values):
            if not isinstance(v, int) or not 0 <= v <= 0xFFFF:
                raise RegisterError(f"{block.board} input register {i} is not a u16: {v!r}")
    out: dict[str, int] = {}
    for name, address, width, signed in block.codec:  # Register.from_words, unrolled
        if address + width > count:
            continue
        if width == 2:
            raw = (values[address] << 16) | values[address + 1]
            out[name] = raw - (1 << 32) if signed and raw & 0x80000000 else raw
        else:
            raw = values[address]
            out[name] = raw - (1 << 16) if signed and raw & 0x8000 else raw
    return out


def _mode(value: int) -> Mode:
    try:
        return Mode(value)
    except ValueError:
        raise RegisterError(f"cb405 MODE_ACTIVE {value} is not a mode (0 STOP, 1 AUTO, 2 MANUAL)") from None


@dataclass(frozen=True, slots=True)
class Cb405Inputs:
    """The CB405 input registers 0..13, decoded (firmware units)."""

    board_id: int
    fw_version: int
    status: Cb405Status
    tick_ms: int
    enc_left: int
    enc_right: int
    joy_x: int
    joy_y: int
    battery_mv: int
    cmd_seq_applied: int
    mode_active: Mode


_CB405_FIELDS = tuple((f.name, f.name.upper()) for f in fields(Cb405Inputs))


def decode_cb405_inputs(values: Sequence[int]) -> Cb405Inputs:
    """Cb405Inputs from the 14 raw values of a read of input registers 0..13."""
    f = _words_to_fields(CB405_INPUTS, values, CB405_INPUT_COUNT)
    return Cb405Inputs(
        board_id=f["BOARD_ID"], fw_version=f["FW_VERSION"], status=Cb405Status(f["STATUS"]), tick_ms=f["TICK_MS"],
        enc_left=f["ENC_LEFT"], enc_right=f["ENC_RIGHT"], joy_x=f["JOY_X"], joy_y=f["JOY_Y"],
        battery_mv=f["BATTERY_MV"], cmd_seq_applied=f["CMD_SEQ_APPLIED"], mode_active=_mode(f["MODE_ACTIVE"]),
    )


def _field_plan(block: RegisterMap, attributes: Sequence[str]) -> tuple[tuple[str, int, int], ...]:
    """(attribute, address, width) of each register an attribute of the same name (upper-cased) fills."""
    return tuple((name, block.by_name(name.upper()).address, block.by_name(name.upper()).width) for name in attributes)


def _plan_to_words(plan: tuple[tuple[str, int, int], ...], inputs: object, count: int) -> list[int]:
    """The block's raw words from the planned attributes of `inputs` (Register.to_words, unrolled); the
    registers no attribute fills (reserved) read 0."""
    words = [0] * count
    for name, address, width in plan:
        value = int(getattr(inputs, name))
        if width == 2:
            raw = value & 0xFFFFFFFF
            words[address] = raw >> 16
            words[address + 1] = raw & 0xFFFF
        else:
            words[address] = value & 0xFFFF
    return words


_CB405_PLAN = _field_plan(CB405_INPUTS, [name for name, _ in _CB405_FIELDS])


def encode_cb405_inputs(inputs: Cb405Inputs) -> list[int]:
    """The 14 raw values of input registers 0..13 (32-bit values wrap, signed ones in two's complement)."""
    return _plan_to_words(_CB405_PLAN, inputs, CB405_INPUT_COUNT)


@dataclass(frozen=True, slots=True)
class PicInputs:
    """The PIC input registers 0..31, decoded (firmware units; ranges in mm, ages in ms)."""

    board_id: int
    fw_version: int
    status: PicStatus
    sensor_count: int
    sweep_seq: int
    tick_ms: int
    ranges_mm: tuple[int, ...]
    ages_ms: tuple[int, ...]


_RANGE_NAMES = tuple(f"RANGE_{i}" for i in range(PIC_CHANNELS))
_AGE_NAMES = tuple(f"AGE_{i}" for i in range(PIC_CHANNELS))


def decode_pic_inputs(values: Sequence[int]) -> PicInputs:
    """PicInputs from the 32 raw values of a read of input registers 0..31."""
    f = _words_to_fields(PIC_INPUTS, values, PIC_INPUT_COUNT)
    return PicInputs(
        board_id=f["BOARD_ID"], fw_version=f["FW_VERSION"], status=PicStatus(f["STATUS"]),
        sensor_count=f["SENSOR_COUNT"], sweep_seq=f["SWEEP_SEQ"], tick_ms=f["TICK_MS"],
        ranges_mm=tuple(map(f.__getitem__, _RANGE_NAMES)),
        ages_ms=tuple(map(f.__getitem__, _AGE_NAMES)),
    )


_PIC_PLAN = _field_plan(PIC_INPUTS, ["board_id", "fw_version", "status", "sensor_count", "sweep_seq", "tick_ms"])
# RANGE_0..7 and AGE_0..7 are consecutive u16 runs (asserted, so the slices below stay the map's)
_PIC_RANGES = PIC_INPUTS.by_name(_RANGE_NAMES[0]).address
_PIC_AGES = PIC_INPUTS.by_name(_AGE_NAMES[0]).address
assert [PIC_INPUTS.by_name(n).address for n in _RANGE_NAMES] == list(range(_PIC_RANGES, _PIC_RANGES + PIC_CHANNELS))
assert [PIC_INPUTS.by_name(n).address for n in _AGE_NAMES] == list(range(_PIC_AGES, _PIC_AGES + PIC_CHANNELS))


def encode_pic_inputs(inputs: PicInputs) -> list[int]:
    """The 32 raw values of input registers 0..31 (reserved registers 0)."""
    if len(inputs.ranges_mm) != PIC_CHANNELS or len(inputs.ages_ms) != PIC_CHANNELS:
        raise RegisterError(f"pic inputs carry {PIC_CHANNELS} ranges and ages")
    words = _plan_to_words(_PIC_PLAN, inputs, PIC_INPUT_COUNT)
    words[_PIC_RANGES : _PIC_RANGES + PIC_CHANNELS] = [int(v) & 0xFFFF for v in inputs.ranges_mm]
    words[_PIC_AGES : _PIC_AGES + PIC_CHANNELS] = [int(v) & 0xFFFF for v in inputs.ages_ms]
    return words


class SensorMissing(Enum):
    """Sentinel of a RANGE register reading 0xFFFF (sensor missing, disabled or faulted)."""

    MISSING = "missing"


SENSOR_MISSING = SensorMissing.MISSING


def range_m(raw_mm: int) -> float | None | Literal[SensorMissing.MISSING]:
    """A RANGE_i register in metres: None = no echo within MAX_RANGE_MM (0), SENSOR_MISSING = 0xFFFF."""
    if raw_mm == RANGE_MISSING:
        return SENSOR_MISSING
    if raw_mm == RANGE_NO_ECHO:
        return None
    if not isinstance(raw_mm, int) or not 0 < raw_mm < RANGE_MISSING:
        raise RegisterError(f"a RANGE register is a u16, got {raw_mm!r}")
    return raw_mm / 1000.0


def range_mm(range_m_: float | None, max_range_mm: int) -> int:
    """The RANGE register value for a measured range in metres (None or beyond max = 0, no echo).
    A range that rounds to 0 mm reads 1 mm, so that it is never mistaken for no echo."""
    if range_m_ is None or not math.isfinite(range_m_):
        return RANGE_NO_ECHO
    mm = round(range_m_ * 1000.0)
    if mm > max_range_mm:
        return RANGE_NO_ECHO
    return min(max(mm, 1), RANGE_MISSING - 1)


# ----------------------------------------------------------------------------------------- commands


def speed_mm_s(speed_m_s: float) -> int:
    """A wheel speed in m/s as the CB405's i16 mm/s, rounded; RegisterError if not finite or beyond ±1000."""
    if not isinstance(speed_m_s, (int, float)) or not math.isfinite(speed_m_s):
        raise RegisterError(f"wheel speed must be a finite number of m/s, got {speed_m_s!r}")
    mm = round(speed_m_s * 1000.0)
    if not -WHEEL_SPEED_LIMIT_MM_S <= mm <= WHEEL_SPEED_LIMIT_MM_S:
        raise RegisterError(f"wheel speed {speed_m_s!r} m/s is beyond ±{WHEEL_SPEED_LIMIT_MM_S} mm/s")
    return mm


def wheel_command_values(left_m_s: float, right_m_s: float, seq: int) -> list[int]:
    """The raw values of CMD_LEFT, CMD_RIGHT, CMD_SEQ (0x100..0x102) for a wheel command; `seq` wraps at 2^16."""
    if not isinstance(seq, int):
        raise RegisterError(f"CMD_SEQ must be an integer, got {seq!r}")
    return [speed_mm_s(left_m_s) & 0xFFFF, speed_mm_s(right_m_s) & 0xFFFF, seq & 0xFFFF]


def read_cb405_inputs_request() -> ReadRequest:
    """Read CB405 input registers 0..13 (the test vector 01 04 00 00 00 0E 71 CE)."""
    return ReadRequest(CB405_ADDRESS, FunctionCode.READ_INPUT, 0, CB405_INPUT_COUNT)


def read_pic_inputs_request() -> ReadRequest:
    """Read PIC input registers 0..31 (the test vector 02 04 00 00 00 20 F1 E1)."""
    return ReadRequest(PIC_ADDRESS, FunctionCode.READ_INPUT, 0, PIC_INPUT_COUNT)


def wheel_command_request(left_m_s: float, right_m_s: float, seq: int) -> WriteMultipleRequest:
    """The command: 0x10 over CMD_LEFT, CMD_RIGHT, CMD_SEQ, both setpoints applied together."""
    return WriteMultipleRequest(CB405_ADDRESS, CB405_CMD_START, tuple(wheel_command_values(left_m_s, right_m_s, seq)))


def write_mode_request(mode: Mode | int) -> WriteSingleRequest:
    """Write MODE (0x06 to 0x103); 1 = AUTO also re-arms a tripped watchdog."""
    CB405_HOLDING.by_name("MODE").check(int(mode))
    return WriteSingleRequest(CB405_ADDRESS, CB405_MODE_REGISTER, int(mode))


def write_holding_request(board_address: int, holding: RegisterMap, name: str, value: int) -> WriteSingleRequest | WriteMultipleRequest:
    """Write one holding register by name (checked against the map; 32-bit ones take a 0x10)."""
    reg = holding.by_name(name)
    reg.check(value)
    words = reg.to_words(value)
    if len(words) == 1:
        return WriteSingleRequest(board_address, reg.address, words[0])
    return WriteMultipleRequest(board_address, reg.address, words)


def read_holding_request(board_address: int, holding: RegisterMap) -> ReadRequest:
    """Read a board's whole holding block."""
    span = holding.addresses()
    return ReadRequest(board_address, FunctionCode.READ_HOLDING, span.start, len(span))
