"""Every scenario event kind, at its time, through real bytes; a duration left out lasts to the end."""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_protocol.registers import RANGE_MISSING, Cb405Status, Mode
from sim_hw.emulator import Emulator
from tests.sim_hw.emulated import CHAIR_PATH, write_scenario
from wheelchaird.boards import Cb405Client, PicClient
from wheelchaird.link import BoardLink, LinkError, LinkLost, LinkTimeout


def emulator_with(tmp_path: Path, events: str, **kwargs: str) -> tuple[Emulator, Cb405Client, PicClient]:
    emulator = Emulator.from_scenario(write_scenario(tmp_path, events, **kwargs), CHAIR_PATH)
    name = f"events-{tmp_path.name}"
    emulator.register(name)
    clock = emulator.daemon_clock()
    cb405 = Cb405Client(BoardLink(f"sim://cb405?emulator={name}", clock=clock, timeout_s=0.05, retries=0, name="cb405"))
    pic = PicClient(BoardLink(f"sim://pic?emulator={name}", clock=clock, timeout_s=0.05, retries=0, name="pic"))
    return emulator, cb405, pic


def event(kind: str, at: float, **fields: object) -> str:
    body = "".join(f"{k} = {v!r}\n" if not isinstance(v, str) else f'{k} = "{v}"\n' for k, v in fields.items())
    return f'[[events]]\nat = {at}\nkind = "{kind}"\n{body}\n'


def test_joystick_takes_over_for_its_duration(tmp_path: Path) -> None:
    emulator, cb405, _ = emulator_with(tmp_path, event("joystick", 1.0, x=0.0, y=0.5, duration=2.0))
    try:
        emulator.advance_to(0.9)
        assert cb405.read_inputs().mode_active is Mode.STOP
        emulator.advance_to(1.5)
        inputs = cb405.read_inputs()
        assert inputs.mode_active is Mode.MANUAL and inputs.joy_y == 500
        emulator.advance_to(3.5)
        assert cb405.read_inputs().joy_y == 0
        assert emulator.true_pose()[0] > 0.1  # the joystick drove the chair forward
        assert [r.label for r in emulator.schedule.history] == ["events[0] joystick start", "events[0] joystick end"]
    finally:
        emulator.close()


def test_estop_is_pressed_then_released(tmp_path: Path) -> None:
    emulator, cb405, _ = emulator_with(tmp_path, event("estop", 1.0, duration=1.0))
    try:
        emulator.advance_to(1.5)
        assert cb405.read_inputs().status & Cb405Status.ESTOP
        emulator.advance_to(2.5)
        assert not cb405.read_inputs().status & Cb405Status.ESTOP
    finally:
        emulator.close()


def test_an_event_without_duration_lasts_until_the_end(tmp_path: Path) -> None:
    emulator, cb405, _ = emulator_with(tmp_path, event("estop", 1.0))
    try:
        emulator.advance_to(100.0)
        assert cb405.read_inputs().status & Cb405Status.ESTOP
    finally:
        emulator.close()


def test_board_silent_makes_the_link_time_out_for_its_duration(tmp_path: Path) -> None:
    emulator, _, pic = emulator_with(tmp_path, event("board_silent", 1.0, board="pic", duration=1.0))
    try:
        pic.read_inputs()
        emulator.advance_to(1.2)
        with pytest.raises(LinkTimeout):
            pic.read_inputs()
        emulator.advance_to(2.0)
        assert pic.read_inputs().sensor_count == 6
    finally:
        emulator.close()


def test_board_silent_starves_the_watchdog_which_stops_the_wheels(tmp_path: Path) -> None:
    emulator, cb405, _ = emulator_with(tmp_path, event("board_silent", 1.0, board="cb405", duration=3.0))
    try:
        cb405.set_mode(Mode.AUTO)
        cb405.send_command(0.2, 0.2, 1)
        emulator.advance_to(1.0 + 1.5 + 1.2)  # silent from 1 s: commands cannot arrive; watchdog 1.5 s + ramp
        assert emulator.cb405.watchdog_tripped
        assert emulator.cb405.wheel_output() == (0.0, 0.0)
    finally:
        emulator.close()


def test_board_reset_restarts_the_board(tmp_path: Path) -> None:
    emulator, cb405, _ = emulator_with(tmp_path, event("board_reset", 2.0, board="cb405"))
    try:
        cb405.set_mode(Mode.AUTO)
        emulator.advance_to(1.9)
        assert cb405.read_inputs().tick_ms > 1800
        emulator.advance_to(2.1)
        inputs = cb405.read_inputs()
        assert inputs.tick_ms < 200 and inputs.mode_active is Mode.STOP
    finally:
        emulator.close()


def test_line_noise_garbles_replies_for_its_duration_only(tmp_path: Path) -> None:
    emulator, cb405, _ = emulator_with(tmp_path, event("line_noise", 1.0, board="cb405", byte_error_rate=0.5, duration=1.0))
    try:
        emulator.advance_to(1.0)
        failures = 0
        for _ in range(10):
            try:
                cb405.read_inputs()
            except LinkError:
                failures += 1
        assert failures >= 8
        emulator.advance_to(2.0)
        cb405.read_inputs()
        assert cb405.link.counters.crc_errors + cb405.link.counters.timeouts >= 8
    finally:
        emulator.close()


def test_unplug_loses_the_port_until_it_is_back(tmp_path: Path) -> None:
    emulator, cb405, _ = emulator_with(tmp_path, event("unplug", 1.0, board="cb405", duration=2.0))
    try:
        cb405.read_inputs()
        emulator.advance_to(1.5)
        with pytest.raises(LinkLost):
            cb405.read_inputs()
        with pytest.raises(LinkLost):
            cb405.link.reopen()
        emulator.advance_to(3.0)
        cb405.link.reopen()
        assert cb405.read_inputs().board_id == 0xCB05
    finally:
        emulator.close()


def test_sensor_dead_reads_missing_then_recovers(tmp_path: Path) -> None:
    emulator, _, pic = emulator_with(
        tmp_path, event("sensor_dead", 1.0, sensor=1, duration=2.0), start="{ x = 2.0, y = 0.0, theta = 0.0 }"
    )
    try:
        emulator.advance_to(0.9)
        assert pic.read_inputs().ranges_mm[1] not in (0, RANGE_MISSING)
        emulator.advance_to(1.6)
        assert pic.read_inputs().ranges_mm[1] == RANGE_MISSING
        emulator.advance_to(3.6)
        assert pic.read_inputs().ranges_mm[1] not in (0, RANGE_MISSING)
    finally:
        emulator.close()


def test_sensor_stuck_repeats_its_range_while_the_chair_moves(tmp_path: Path) -> None:
    # the chair drives towards the +x wall: the front sonar's range shrinks, unless stuck
    emulator, cb405, pic = emulator_with(
        tmp_path,
        event("joystick", 0.5, x=0.0, y=1.0, duration=6.0) + event("sensor_stuck", 2.0, sensor=1, duration=2.0),
        start="{ x = 1.5, y = 0.0, theta = 0.0 }",
    )
    try:
        emulator.advance_to(2.2)
        stuck_at = pic.read_inputs().ranges_mm[1]
        emulator.advance_to(3.9)
        assert pic.read_inputs().ranges_mm[1] == stuck_at
        emulator.advance_to(4.5)
        assert pic.read_inputs().ranges_mm[1] < stuck_at
    finally:
        emulator.close()


def test_estop_stops_the_wheels_at_the_instant_it_is_pressed(tmp_path: Path) -> None:
    emulator, cb405, _ = emulator_with(tmp_path, event("estop", 2.0))
    try:
        cb405.set_mode(Mode.AUTO)
        for seq in range(1, 10):
            cb405.send_command(0.2, 0.2, seq)
            emulator.advance_to(seq * 0.2)
        assert emulator.cb405.wheel_output() != (0.0, 0.0)
        emulator.advance_to(2.0)
        assert emulator.cb405.wheel_output() == (0.0, 0.0)
    finally:
        emulator.close()
