"""Typed board calls over real bytes to the emulated CB405 and PIC: identify, command, mode, configure."""

from __future__ import annotations

import pytest

from firmware_protocol.errors import RegisterError
from firmware_protocol.registers import CB405_BOARD_ID, PIC_BOARD_ID, RANGE_MISSING, Cb405Status, Mode
from tests.sim_hw.emulated import running_emulator, url
from wheelchaird.boards import BoardIdentityError, Cb405Client, PicClient, check_identity
from wheelchaird.link import BoardException, BoardLink, LinkTimeout, transact_all


def clients(emulator, name):  # type: ignore[no-untyped-def]
    clock = emulator.daemon_clock()
    cb405 = BoardLink(url("cb405", name), clock=clock, timeout_s=0.1, retries=1, name="cb405")
    pic = BoardLink(url("pic", name), clock=clock, timeout_s=0.1, retries=1, name="pic")
    return Cb405Client(cb405), PicClient(pic)


def test_both_boards_identify() -> None:
    with running_emulator() as (emulator, name):
        cb405, pic = clients(emulator, name)
        assert cb405.identify().board_id == CB405_BOARD_ID
        assert pic.identify().board_id == PIC_BOARD_ID
        assert cb405.identify().version == "1.0"


def test_a_port_with_the_other_board_behind_it_times_out() -> None:
    with running_emulator() as (emulator, name):
        swapped = Cb405Client(BoardLink(url("pic", name), clock=emulator.daemon_clock(), retries=0, name="cb405"))
        with pytest.raises(LinkTimeout):  # the PIC stays silent to address 1
            swapped.identify()


def test_a_wrong_board_id_is_a_clear_error() -> None:
    with running_emulator() as (emulator, name):
        cb405, _ = clients(emulator, name)
        inputs = cb405.read_inputs()
        with pytest.raises(BoardIdentityError, match="BOARD_ID 0xCB05, expected 0x0877"):
            check_identity(cb405.link, inputs.board_id, inputs.fw_version, PIC_BOARD_ID)
        with pytest.raises(BoardIdentityError, match="firmware interface 2.0"):
            check_identity(cb405.link, CB405_BOARD_ID, 0x0200, CB405_BOARD_ID)


def test_auto_mode_and_a_command_drive_the_chair_forward() -> None:
    with running_emulator() as (emulator, name):
        cb405, _ = clients(emulator, name)
        cb405.set_mode(Mode.AUTO)
        for seq in range(1, 21):
            cb405.send_command(0.2, 0.2, seq)
            emulator.advance_to(seq * 0.2)
        inputs = cb405.read_inputs()
        assert inputs.mode_active is Mode.AUTO
        assert inputs.cmd_seq_applied == 20
        assert inputs.status & Cb405Status.MOTORS_ENABLED
        assert inputs.enc_left > 0 and inputs.enc_right > 0
        x, y, _ = emulator.true_pose()
        assert 0.5 < x < 0.8 and abs(y) < 0.01


def test_configure_is_read_back() -> None:
    with running_emulator() as (emulator, name):
        cb405, pic = clients(emulator, name)
        cb405.configure(watchdog_ms=800, accel_limit_mm_s2=300, joy_deadband=50)
        holding = cb405.read_holding()
        assert (holding["WATCHDOG_MS"], holding["ACCEL_LIMIT"], holding["JOY_DEADBAND"]) == (800, 300, 50)
        pic.configure(enable_mask=0b0101, max_range_mm=2500)
        assert pic.read_holding()["MAX_RANGE_MM"] == 2500
        emulator.advance_to(emulator.now() + 1.0)
        ranges = pic.read_inputs().ranges_mm
        assert ranges[1] == RANGE_MISSING and ranges[3] == RANGE_MISSING
        assert ranges[0] != RANGE_MISSING and ranges[2] != RANGE_MISSING


def test_out_of_range_settings_are_refused_before_anything_is_sent() -> None:
    with running_emulator() as (emulator, name):
        cb405, _ = clients(emulator, name)
        with pytest.raises(RegisterError):
            cb405.configure(watchdog_ms=50, accel_limit_mm_s2=300, joy_deadband=50)
        with pytest.raises(RegisterError):
            cb405.send_command(float("nan"), 0.0, 1)
        assert cb405.link.counters.requests == 0


def test_leaving_manual_with_the_joystick_deflected_is_refused() -> None:
    with running_emulator() as (emulator, name):
        cb405, _ = clients(emulator, name)
        emulator.set_joystick(0.0, 0.6)
        emulator.advance_to(0.1)
        assert cb405.read_inputs().mode_active is Mode.MANUAL
        with pytest.raises(BoardException) as caught:
            cb405.set_mode(Mode.AUTO)
        assert caught.value.code == 0x03


def test_the_cycle_polls_both_boards_with_the_exposed_requests() -> None:
    with running_emulator() as (emulator, name):
        cb405, pic = clients(emulator, name)
        emulator.advance_to(0.5)
        raw = transact_all([(cb405.link, cb405.inputs_request()), (pic.link, pic.inputs_request())])
        motion, sonar = cb405.decode_inputs(raw[0]), pic.decode_inputs(raw[1])
        assert motion.board_id == CB405_BOARD_ID and sonar.board_id == PIC_BOARD_ID
        assert sonar.sensor_count == 6 and sonar.sweep_seq >= 1
