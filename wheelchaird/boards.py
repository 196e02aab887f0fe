"""Typed calls to the two boards over their links: read the inputs, command the wheels, set MODE, configure.

Each client also exposes its requests and decoders (`inputs_request()`,
`decode_inputs(response)`, `command_request(...)`) so that the control cycle
can poll both boards at once with `link.transact_all`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from firmware_protocol.frames import ReadRequest, ReadResponse, WriteMultipleRequest, WriteSingleRequest
from firmware_protocol.registers import (
    CB405_ADDRESS,
    CB405_BOARD_ID,
    CB405_HOLDING,
    FW_VERSION,
    PIC_ADDRESS,
    PIC_BOARD_ID,
    PIC_HOLDING,
    Cb405Inputs,
    Mode,
    PicInputs,
    decode_cb405_inputs,
    decode_pic_inputs,
    read_cb405_inputs_request,
    read_holding_request,
    read_pic_inputs_request,
    wheel_command_request,
    write_mode_request,
)
from wheelchaird.link import BoardLink, LinkError


class BoardIdentityError(LinkError):
    """The port answers, but not as the board it should be (wrong BOARD_ID or FW_VERSION)."""


@dataclass(frozen=True)
class BoardIdentity:
    board_id: int
    fw_version: int

    @property
    def version(self) -> str:
        return f"{self.fw_version >> 8}.{self.fw_version & 0xFF}"


def _values(response: Any, what: str, link: BoardLink) -> tuple[int, ...]:
    if not isinstance(response, ReadResponse):
        raise LinkError(link.name, f"{what}: expected a read response, got {response!r}")
    return tuple(response.values)


def check_identity(link: BoardLink, board_id: int, fw_version: int, want_id: int) -> BoardIdentity:
    """The identity read from a board, or BoardIdentityError naming the port and what was wrong."""
    if board_id != want_id:
        raise BoardIdentityError(
            link.name,
            f"{link.url} answers with BOARD_ID 0x{board_id:04X}, expected 0x{want_id:04X}: is it the right port?",
        )
    if fw_version >> 8 != FW_VERSION >> 8:
        raise BoardIdentityError(
            link.name,
            f"{link.url} runs firmware interface {fw_version >> 8}.{fw_version & 0xFF}, "
            f"this daemon speaks {FW_VERSION >> 8}.x",
        )
    return BoardIdentity(board_id, fw_version)


# The two polls, made once: the same (frozen) request every cycle, so its link encodes it once.
_CB405_INPUTS_REQUEST = read_cb405_inputs_request()
_PIC_INPUTS_REQUEST = read_pic_inputs_request()


def _write_holding(address: int, start: int, values: list[int]) -> WriteMultipleRequest:
    return WriteMultipleRequest(address, start, tuple(values))


class Cb405Client:
    """The CB405 motion board: encoders, joystick, status in; wheel setpoints, MODE, limits out."""

    def __init__(self, link: BoardLink) -> None:
        self.link = link

    # requests and decoders, for transact_all
    @staticmethod
    def inputs_request() -> ReadRequest:
        return _CB405_INPUTS_REQUEST

    def decode_inputs(self, response: Any) -> Cb405Inputs:
        return decode_cb405_inputs(_values(response, "CB405 inputs", self.link))

    @staticmethod
    def command_request(left_m_s: float, right_m_s: float, seq: int) -> WriteMultipleRequest:
        """0x10 over CMD_LEFT, CMD_RIGHT, CMD_SEQ (RegisterError for a non-finite or too-fast speed)."""
        return wheel_command_request(left_m_s, right_m_s, seq)

    @staticmethod
    def mode_request(mode: Mode | int) -> WriteSingleRequest:
        return write_mode_request(mode)

    @staticmethod
    def configure_request(watchdog_ms: int, accel_limit_mm_s2: int, joy_deadband: int) -> WriteMultipleRequest:
        """One all-or-nothing write of WATCHDOG_MS, ACCEL_LIMIT, JOY_DEADBAND (ranges checked here first)."""
        names = ("WATCHDOG_MS", "ACCEL_LIMIT", "JOY_DEADBAND")
        values = [int(watchdog_ms), int(accel_limit_mm_s2), int(joy_deadband)]
        for name, value in zip(names, values):
            CB405_HOLDING.by_name(name).check(value)
        return _write_holding(CB405_ADDRESS, CB405_HOLDING.by_name(names[0]).address, values)

    # typed calls, one transaction each
    def read_inputs(self) -> Cb405Inputs:
        return self.decode_inputs(self.link.transact(self.inputs_request()))

    def send_command(self, left_m_s: float, right_m_s: float, seq: int) -> None:
        self.link.transact(self.command_request(left_m_s, right_m_s, seq))

    def set_mode(self, mode: Mode | int) -> None:
        """Write MODE (BoardException 0x03 while the joystick is deflected or ESTOP is pressed)."""
        self.link.transact(self.mode_request(mode))

    def configure(self, watchdog_ms: int, accel_limit_mm_s2: int, joy_deadband: int) -> None:
        self.link.transact(self.configure_request(watchdog_ms, accel_limit_mm_s2, joy_deadband))

    def read_holding(self) -> dict[str, int]:
        """The holding registers by name (raw values; CMD_LEFT/RIGHT as signed mm/s)."""
        request = read_holding_request(CB405_ADDRESS, CB405_HOLDING)
        values = _values(self.link.transact(request), "CB405 holding", self.link)
        return {reg.name: reg.from_words(values[reg.address - request.start : reg.address - request.start + reg.width])
                for reg in CB405_HOLDING}

    def identify(self) -> BoardIdentity:
        inputs = self.read_inputs()
        return check_identity(self.link, inputs.board_id, inputs.fw_version, CB405_BOARD_ID)


class PicClient:
    """The PIC sonar board: ranges, ages, sweep counter in; enabled sensors and max range out."""

    def __init__(self, link: BoardLink) -> None:
        self.link = link

    @staticmethod
    def inputs_request() -> ReadRequest:
        return _PIC_INPUTS_REQUEST

    def decode_inputs(self, response: Any) -> PicInputs:
        return decode_pic_inputs(_values(response, "PIC inputs", self.link))

    @staticmethod
    def configure_request(enable_mask: int, max_range_mm: int) -> WriteMultipleRequest:
        names = ("ENABLE_MASK", "MAX_RANGE_MM")
        values = [int(enable_mask), int(max_range_mm)]
        for name, value in zip(names, values):
            PIC_HOLDING.by_name(name).check(value)
        return _write_holding(PIC_ADDRESS, PIC_HOLDING.by_name(names[0]).address, values)

    def read_inputs(self) -> PicInputs:
        return self.decode_inputs(self.link.transact(self.inputs_request()))

    def configure(self, enable_mask: int, max_range_mm: int) -> None:
        self.link.transact(self.configure_request(enable_mask, max_range_mm))

    def read_holding(self) -> dict[str, int]:
        request = read_holding_request(PIC_ADDRESS, PIC_HOLDING)
        values = _values(self.link.transact(request), "PIC holding", self.link)
        return {reg.name: reg.from_words(values[reg.address - request.start : reg.address - request.start + reg.width])
                for reg in PIC_HOLDING}

    def identify(self) -> BoardIdentity:
        inputs = self.read_inputs()
        return check_identity(self.link, inputs.board_id, inputs.fw_version, PIC_BOARD_ID)
