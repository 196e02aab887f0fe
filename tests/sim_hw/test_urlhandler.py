"""sim:// ports through pyserial: real bytes to the emulated boards, virtual wire time, timeouts, unplug."""

from __future__ import annotations

import pytest
import serial

from firmware_protocol.frames import decode_response
from firmware_protocol.registers import CB405_BOARD_ID, PIC_BOARD_ID, read_cb405_inputs_request, read_pic_inputs_request
from sim_hw.line import Delay, Unplug
from tests.sim_hw.emulated import running_emulator, url

READ_CB405 = bytes.fromhex("01 04 00 00 00 0E 71 CE")
READ_PIC = bytes.fromhex("02 04 00 00 00 20 F1 E1")


def test_sim_cb405_answers_the_spec_vector_in_its_wire_time() -> None:
    with running_emulator() as (emulator, name):
        port = serial.serial_for_url(url("cb405", name), baudrate=19200, parity="E", timeout=0.1)
        t0 = emulator.now()
        assert port.write(READ_CB405) == 8
        reply = port.read(33)
        response = decode_response(reply, expect=read_cb405_inputs_request())
        assert response.values[0] == CB405_BOARD_ID
        char_s = 11 / 19200
        assert emulator.now() - t0 == pytest.approx(8 * char_s + 0.005 + 33 * char_s)
        port.close()


def test_parity_none_makes_characters_ten_bits_long() -> None:
    with running_emulator() as (emulator, name):
        port = serial.serial_for_url(url("pic", name), baudrate=19200, parity="N", timeout=0.1)
        port.write(READ_PIC)
        reply = port.read(69)
        assert decode_response(reply, expect=read_pic_inputs_request()).values[0] == PIC_BOARD_ID
        assert emulator.now() == pytest.approx(8 * 10 / 19200 + 0.005 + 69 * 10 / 19200)


def test_the_default_emulator_needs_no_query() -> None:
    with running_emulator() as (emulator, name):
        emulator.register("default")
        port = serial.serial_for_url("sim://cb405", timeout=0.1)
        port.write(READ_CB405)
        assert len(port.read(33)) == 33


def test_a_read_waits_out_its_timeout_in_virtual_time() -> None:
    with running_emulator() as (emulator, name):
        port = serial.serial_for_url(url("cb405", name), timeout=0.25)
        port.write(READ_CB405)
        assert len(port.read(100)) == 33  # fewer than asked: the timeout ended the read
        assert emulator.now() == pytest.approx(0.25)


def test_timeout_zero_does_not_advance_time_and_in_waiting_counts() -> None:
    with running_emulator() as (emulator, name):
        port = serial.serial_for_url(url("cb405", name), baudrate=19200, parity="E", timeout=0)
        port.write(READ_CB405)
        assert port.read(33) == b""
        assert emulator.now() == 0.0
        emulator.advance_to(0.015)
        waiting = port.in_waiting
        assert 0 < waiting < 33
        assert len(port.read(waiting)) == waiting


def test_no_timeout_reads_until_the_line_falls_quiet() -> None:
    with running_emulator() as (emulator, name):
        port = serial.serial_for_url(url("cb405", name), timeout=None)
        port.write(READ_CB405)
        assert len(port.read(1000)) == 33  # lock-step never hangs: nothing more is on its way


def test_reset_input_buffer_drops_what_arrived() -> None:
    with running_emulator() as (emulator, name):
        port = serial.serial_for_url(url("cb405", name), timeout=0.1)
        port.write(READ_CB405)
        emulator.advance_to(0.1)
        assert port.in_waiting == 33
        port.reset_input_buffer()
        assert port.in_waiting == 0


def test_bad_urls_and_missing_emulators_raise_serial_exception() -> None:
    with pytest.raises(serial.SerialException, match="unknown board"):
        serial.serial_for_url("sim://motor", timeout=0.1)
    with pytest.raises(serial.SerialException, match="no emulator registered as 'nobody'"):
        serial.serial_for_url("sim://cb405?emulator=nobody", timeout=0.1)
    with pytest.raises(serial.SerialException, match="unknown option"):
        serial.serial_for_url("sim://cb405?speed=3", timeout=0.1)


def test_a_port_of_a_closed_emulator_raises() -> None:
    with running_emulator() as (emulator, name):
        port = serial.serial_for_url(url("cb405", name), timeout=0.1)
    with pytest.raises(serial.SerialException, match="shut down"):
        port.write(READ_CB405)


def test_unplug_raises_on_every_call_and_open_until_plugged_back() -> None:
    with running_emulator() as (emulator, name):
        port = serial.serial_for_url(url("cb405", name), timeout=0.1)
        emulator.line("cb405").add_fault(Unplug(start_s=1.0, end_s=2.0))
        emulator.advance_to(1.5)
        with pytest.raises(serial.SerialException, match="disconnected"):
            port.write(READ_CB405)
        with pytest.raises(serial.SerialException):
            port.read(1)
        with pytest.raises(serial.SerialException):
            _ = port.in_waiting
        port.close()
        with pytest.raises(serial.SerialException, match="unplugged"):
            serial.serial_for_url(url("cb405", name), timeout=0.1)
        emulator.advance_to(2.0)
        port = serial.serial_for_url(url("cb405", name), timeout=0.1)
        port.write(READ_CB405)
        assert len(port.read(33)) == 33


def test_a_port_that_slept_through_an_unplug_is_dead() -> None:
    with running_emulator() as (emulator, name):
        port = serial.serial_for_url(url("cb405", name), timeout=0.1)
        emulator.line("cb405").add_fault(Unplug(start_s=1.0, end_s=1.1))
        emulator.advance_to(3.0)
        with pytest.raises(serial.SerialException):
            port.write(READ_CB405)


def test_a_delayed_reply_shows_in_the_time_a_read_takes() -> None:
    with running_emulator() as (emulator, name):
        emulator.line("cb405").add_fault(Delay(0.040))
        port = serial.serial_for_url(url("cb405", name), baudrate=19200, parity="E", timeout=0.2)
        port.write(READ_CB405)
        port.read(33)
        assert emulator.now() == pytest.approx(8 * 11 / 19200 + 0.045 + 33 * 11 / 19200)


def test_settings_changed_on_an_open_port_retime_the_line() -> None:
    with running_emulator() as (emulator, name):
        port = serial.serial_for_url(url("cb405", name), do_not_open=True, timeout=0.1)
        port.open()
        port.baudrate, port.parity = 9600, "N"
        assert emulator.line("cb405").settings.char_time_s == pytest.approx(10 / 9600)
        port.write(READ_CB405)
        port.read(33)
        assert emulator.now() == pytest.approx(8 * 10 / 9600 + 0.005 + 33 * 10 / 9600)
        port.flush()
        assert port.out_waiting == 0
