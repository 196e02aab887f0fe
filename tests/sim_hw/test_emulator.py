"""The emulator as a whole: physics between events, collisions, truth, registry, from_scenario, determinism."""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import serial

from firmware_protocol.frames import decode_response
from firmware_protocol.registers import Mode, read_cb405_inputs_request, read_pic_inputs_request
from sim_hw.clock import RealtimeClock
from sim_hw.emulator import Emulator, EmulatorError
from sim_hw.line import Corrupt
from tests.sim_hw.emulated import CHAIR_PATH, ROOT, room_world, running_emulator, url, write_scenario
from wheelchaird.boards import Cb405Client, PicClient
from wheelchaird.link import BoardLink, LinkError, transact_all

SCENARIOS = ROOT / "config" / "scenarios"


def drive(emulator: Emulator, name: str, speeds: tuple[float, float], seconds: float, period_s: float = 0.1) -> None:
    """A daemon-like loop: poll both boards, command, sleep to the next period."""
    clock = emulator.daemon_clock()
    cb405 = Cb405Client(BoardLink(url("cb405", name), clock=clock, timeout_s=0.05, retries=1, name="cb405"))
    pic = PicClient(BoardLink(url("pic", name), clock=clock, timeout_s=0.05, retries=1, name="pic"))
    try:
        cb405.set_mode(Mode.AUTO)
    except LinkError:
        pass
    k = 0
    start = clock.now()
    while clock.now() < start + seconds:
        for link in (cb405.link, pic.link):
            if not link.is_open:
                try:
                    link.reopen()
                except LinkError:
                    pass
        transact_all([(cb405.link, cb405.inputs_request()), (pic.link, pic.inputs_request())])
        try:
            cb405.send_command(speeds[0], speeds[1], k)
        except LinkError:
            pass
        k += 1
        clock.sleep_until(start + k * period_s)


def test_straight_drive_matches_the_ramp_exactly() -> None:
    with running_emulator() as (emulator, name):
        drive(emulator, name, (0.2, 0.2), 4.0)
        first = emulator.cb405.applied_commands[0]
        t_c = first.t
        accel = 0.25
        v = 0.2
        expected = v * (emulator.now() - t_c) - v * v / (2 * accel)
        x, y, theta = emulator.true_pose()
        assert x == pytest.approx(expected, abs=1e-6)
        assert abs(y) < 1e-9 and abs(theta) < 1e-9


def test_turning_in_place_follows_the_track() -> None:
    with running_emulator() as (emulator, name):
        drive(emulator, name, (-0.1, 0.1), 3.0)
        x, y, theta = emulator.true_pose()
        assert abs(x) < 1e-6 and abs(y) < 1e-6
        assert theta > 0.5


def test_driving_into_a_wall_is_a_collision_with_its_time() -> None:
    with running_emulator(room_world(start=(3.8, 0.0, 0.0))) as (emulator, name):
        assert not emulator.collided
        before = emulator.min_clearance()
        assert before == pytest.approx(5.0 - 3.8 - 0.8, abs=1e-6)  # nose 0.8 m ahead of the axle
        drive(emulator, name, (0.25, 0.25), 4.0)
        assert emulator.collided
        assert emulator.collision_at_s is not None and 1.0 < emulator.collision_at_s < 4.0
        assert emulator.min_clearance() == 0.0


def test_time_never_runs_backwards() -> None:
    with running_emulator() as (emulator, _):
        emulator.advance_to(1.0)
        emulator.advance_to(0.5)
        assert emulator.now() == 1.0
        with pytest.raises(EmulatorError):
            emulator.advance_to(math.inf)


def test_the_pic_sweeps_while_nobody_talks() -> None:
    with running_emulator() as (emulator, _):
        emulator.advance_to(2.6)
        assert emulator.pic.sweep_seq == int(2.6 / (6 * 0.065))  # six SRF08 rangings of 65 ms each


def test_from_scenario_builds_the_world_registers_and_serves(tmp_path: Path) -> None:
    emulator = Emulator.from_scenario(write_scenario(tmp_path, start="{ x = 1.0, y = 2.0, theta = 0.5 }"), CHAIR_PATH)
    assert emulator.true_pose() == pytest.approx((1.0, 2.0, 0.5))
    assert emulator.time_limit_s == 60.0 and emulator.seed == 1
    with emulator.register("from-scenario"):
        port = serial.serial_for_url("sim://pic?emulator=from-scenario", baudrate=19200, parity="E", timeout=0.1)
        port.write(bytes.fromhex("02 04 00 00 00 20 F1 E1"))
        reply = decode_response(port.read(69), expect=read_pic_inputs_request())
        assert reply.values[3] == 6  # SENSOR_COUNT: the shipped chair's six rangers
    with pytest.raises(serial.SerialException):
        serial.serial_for_url("sim://pic?emulator=from-scenario")


def test_two_emulators_cannot_share_a_name() -> None:
    with running_emulator() as (emulator, name):
        other = Emulator(room_world(), sensor_count=4)
        with pytest.raises(ValueError, match="already registered"):
            other.register(name)


def test_realtime_waits_for_the_wall_clock() -> None:
    emulator = Emulator(room_world(), sensor_count=4, clock=RealtimeClock())
    emulator.advance_to(0.05)
    assert emulator.clock.wall_now() >= 0.05
    assert emulator.now() == 0.05


def _wire_bytes_of_a_run() -> tuple[list, tuple]:  # type: ignore[type-arg]
    with running_emulator(room_world(start=(0.0, 0.0, 0.3)), record_wire=True) as (emulator, name):
        emulator.line("cb405").add_fault(Corrupt(0.01, seed=5))
        emulator.line("pic").add_fault(Corrupt(0.01, seed=6))
        drive(emulator, name, (0.15, 0.2), 6.0)
        return list(emulator.wire_log or []), emulator.true_pose()


def test_same_scenario_and_seed_give_the_same_bytes_on_the_wire() -> None:
    first_log, first_pose = _wire_bytes_of_a_run()
    second_log, second_pose = _wire_bytes_of_a_run()
    assert len(first_log) > 200
    assert {direction for _, _, direction, _ in first_log} == {"request", "reply"}
    assert first_log == second_log
    assert first_pose == second_pose


def test_reading_the_cb405_through_the_emulator_has_the_chairs_encoders() -> None:
    with running_emulator() as (emulator, name):
        drive(emulator, name, (0.2, 0.2), 2.0)
        emulator.advance_to(emulator.now() + 3.0)  # the watchdog stops the wheels
        assert emulator.cb405.wheel_output() == (0.0, 0.0)
        port = serial.serial_for_url(url("cb405", name), baudrate=19200, parity="E", timeout=0.1)
        port.write(bytes.fromhex("01 04 00 00 00 0E 71 CE"))
        values = decode_response(port.read(33), expect=read_cb405_inputs_request()).values
        enc_left = (values[5] << 16) | values[6]
        assert enc_left == emulator.world.encoder_counts()[0]


def _bench_events_run() -> tuple[list, tuple, list]:  # type: ignore[type-arg]
    emulator = Emulator.from_scenario(SCENARIOS / "bench-events.toml", CHAIR_PATH, record_wire=True)
    name = "bench-events-determinism"
    with emulator.register(name):
        drive(emulator, name, (0.05, 0.05), 50.0, period_s=0.2)
    return list(emulator.wire_log or []), emulator.true_pose(), [r.label for r in emulator.schedule.history]


def test_a_shipped_scenario_with_every_event_kind_replays_byte_for_byte() -> None:
    first = _bench_events_run()
    second = _bench_events_run()
    log, _, history = first
    assert {label.split()[1] for label in history} >= {
        "joystick", "estop", "sensor_stuck", "sensor_dead", "line_noise", "board_silent", "unplug", "board_reset"
    }
    assert len(log) > 400
    assert first == second


@pytest.mark.parametrize("scenario", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_builds_and_runs(scenario: Path) -> None:
    emulator = Emulator.from_scenario(scenario, CHAIR_PATH)
    start = emulator.true_pose()
    emulator.advance_to(2.0)
    assert emulator.pic.sweep_seq >= 1
    assert emulator.true_pose() == start  # nobody commanded anything
    assert not emulator.collided


def test_the_replay_is_the_same_in_another_process_with_another_hash_seed() -> None:
    code = (
        "import hashlib; from tests.sim_hw.test_emulator import _bench_events_run; "
        "log, pose, _ = _bench_events_run(); print(hashlib.sha256(repr((log, pose)).encode()).hexdigest())"
    )
    digests = {
        subprocess.run(
            [sys.executable, "-c", code], cwd=ROOT, env={**os.environ, "PYTHONHASHSEED": seed},
            capture_output=True, text=True, check=True, timeout=120,
        ).stdout.strip()
        for seed in ("1", "2")
    }
    log, pose, _ = _bench_events_run()
    assert digests == {hashlib.sha256(repr((log, pose)).encode()).hexdigest()}


def test_the_lockstep_clock_only_moves_forward() -> None:
    from sim_hw.clock import ClockError, LockstepClock

    clock = LockstepClock()
    clock.wait_until(100.0)  # lock-step: nothing to wait for, and time does not move by itself
    assert clock.now() == 0.0 == clock.wall_now()
    clock.advance_to(1.5)
    assert clock.now() == 1.5
    with pytest.raises(ClockError, match="cannot go back"):
        clock.advance_to(1.0)
    with pytest.raises(ClockError, match="finite"):
        clock.advance_to(float("nan"))


def test_the_world_is_where_the_clock_is_whenever_it_is_looked_at() -> None:
    with running_emulator() as (emulator, name):
        drive(emulator, name, (0.2, 0.2), 2.0)  # the ramp to 0.2 m/s is over after 0.8 s
        assert emulator.cb405.wheel_output() == (0.2, 0.2)
        x0 = emulator.true_pose()[0]
        t0 = emulator.now()
        for k in range(1, 11):  # instants where nothing is due (the watchdog trips 1.5 s after the last command)
            emulator.advance_to(t0 + 0.01 * k)
            assert emulator.true_pose()[0] == pytest.approx(x0 + 0.2 * 0.01 * k, abs=1e-9)
        assert emulator.world.encoder_counts()[0] == emulator.world.encoder_counts()[1] > 0


class _BoardEveryStep(Emulator):
    """The emulator as it was: every physics step goes through the board (never 'the speeds hold')."""

    _speeds_may_change = property(lambda self: True, lambda self, value: None)

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._ramping = lambda: True


def _trajectory(emulator_class: type[Emulator]) -> tuple[list, list, tuple, float]:  # type: ignore[type-arg]
    world = room_world(start=(-3.0, -1.0, 0.3))
    emulator = emulator_class(world, sensor_count=world.sensor_count, ramp_step_s=0.05, motion_step_s=0.05,
                              record_wire=True)
    poses: list[tuple[float, float, float]] = []
    original_step = world.step

    def step(dt: float, wheels: tuple[float, float]) -> None:
        original_step(dt, wheels)
        poses.append(tuple(world.pose))

    world.step = step  # type: ignore[method-assign]
    name = f"every-step-{emulator_class.__name__}"
    with emulator.register(name):
        drive(emulator, name, (0.2, 0.25), 3.0, period_s=0.25)
        drive(emulator, name, (-0.1, 0.15), 2.0, period_s=0.2)
        emulator.advance_to(emulator.now() + 2.0)  # the watchdog ramps the wheels down
    return poses, list(emulator.wire_log or []), emulator.true_pose(), emulator.min_clearance()


def test_steps_at_speeds_that_hold_move_the_board_once_and_the_world_exactly_as_step_by_step() -> None:
    # With ramp_step_s = motion_step_s the steps fall where they did when the board was advanced at
    # every step; skipping those board advances while the speeds hold changes no pose, byte or clearance.
    fast = _trajectory(Emulator)
    every = _trajectory(_BoardEveryStep)
    assert len(fast[0]) > 100
    assert fast == every
