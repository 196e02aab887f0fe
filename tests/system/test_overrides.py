"""Whole stack through the emulator: the joystick wins, silent boards fault, nothing restarts by itself."""

from __future__ import annotations

from pathlib import Path

from firmware_protocol.registers import Mode
from tests.system.harness import bench_scenario, config, cycles, moved_m, start


def test_joystick_takes_over_and_the_daemon_waits_for_resume(tmp_path: Path) -> None:
    events = """
[[events]]
at = 4.2
kind = "joystick"
x = 0.0
y = 0.4
duration = 2.0
"""
    run = start(bench_scenario(tmp_path, events))
    try:
        before = cycles(run, 4)
        assert [r.mode for r in before] == ["seek"] * 4
        assert run.emulator.true_pose()[0] > 0.3  # it was driving
        records = cycles(run, 1)  # t ~ 4.5: the joystick is deflected
        assert records[-1].mode == "manual"
        assert records[-1].cmd is None  # the daemon stops commanding
        # the joystick drives the chair (the board's own mapping), then is released
        records = cycles(run, 6)
        assert all(r.mode == "manual" for r in records)
        assert all(r.cmd is None for r in records)
        resting = run.emulator.true_pose()
        records = cycles(run, 5)
        assert all(r.mode == "manual" for r in records)  # never back by itself
        assert moved_m(resting, run.emulator.true_pose()) < 0.01
        # localising from odometry went on while the joystick drove
        assert records[-1].pose is not None
        assert abs(records[-1].pose[0] - run.emulator.true_pose()[0]) < 0.2
        # now the caregiver resumes: back to the goal
        reply = run.daemon.submit("resume")
        assert reply["ok"], reply
        assert run.emulator.cb405.mode == Mode.AUTO
        records = cycles(run, 40)
        modes = [r.mode for r in records]
        assert "arrived" in modes
        assert not run.emulator.collided
    finally:
        run.finish()


def test_resume_refused_while_the_joystick_is_deflected(tmp_path: Path) -> None:
    events = """
[[events]]
at = 2.5
kind = "joystick"
x = 0.3
y = 0.0
"""
    run = start(bench_scenario(tmp_path, events))
    try:
        records = cycles(run, 5)
        assert records[-1].mode == "manual"
        reply = run.daemon.submit("resume")
        assert not reply["ok"] and "joystick" in reply["error"]
        assert cycles(run, 2)[-1].mode == "manual"
    finally:
        run.finish()


def _silent(board: str, at: float, duration: float) -> str:
    """The [[events]] TOML of one board going silent."""
    return f'\n[[events]]\nat = {at}\nkind = "board_silent"\nboard = "{board}"\nduration = {duration}\n'


def test_sonar_board_silent_gives_zero_at_once_then_fault_and_no_restart(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path, _silent("pic", 4.6, 3.0)), config(max_consecutive_failures=2))
    try:
        records = cycles(run, 5)
        assert records[-1].mode == "seek" and records[-1].cmd is not None and records[-1].cmd[0] > 0.1
        first_silent = cycles(run, 1)[-1]  # t ~ 5.5: the PIC does not answer
        assert first_silent.cmd == [0.0, 0.0]  # zero within one cycle
        second = cycles(run, 1)[-1]
        assert second.mode == "fault" and "pic" in (second.reason or "")
        assert run.emulator.cb405.mode == Mode.STOP
        assert run.daemon.status()["boards"]["pic"]["health"] == "lost"  # as the fault says
        # the board comes back at t = 7.6: the daemon re-checks it, but stays in fault
        records = cycles(run, 6)
        assert all(r.mode == "fault" for r in records)
        assert all(r.cmd in (None, [0.0, 0.0]) for r in records)
        status = run.daemon.status()
        assert status["boards"]["pic"]["failures_in_a_row"] == 0  # recovered in the background
        pose = run.emulator.true_pose()
        cycles(run, 3)
        assert moved_m(pose, run.emulator.true_pose()) < 0.005  # no motion by itself
        # an explicit resume drives on to the goal
        assert run.daemon.submit("resume")["ok"]
        assert "arrived" in [r.mode for r in cycles(run, 40)]
    finally:
        run.finish()


def test_a_silent_board_stays_lost_while_its_port_reopens(tmp_path: Path) -> None:
    # a silent board's port opens fine: the background re-open must not make it look healthy
    run = start(bench_scenario(tmp_path, _silent("pic", 2.6, 10.0)), config(max_consecutive_failures=2))
    try:
        records = cycles(run, 8)
        assert any(r.mode == "fault" for r in records)
        for _ in range(3):
            cycles(run, 1)
            assert run.daemon.status()["boards"]["pic"]["health"] == "lost"
        records = cycles(run, 4)  # silent until t = 12.6: back, and healthy again
        assert run.daemon.status()["boards"]["pic"]["health"] == "ok"
    finally:
        run.finish()


def test_motion_board_silent_faults_and_its_watchdog_stops_the_wheels(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path, _silent("cb405", 4.6, 4.0)), config(max_consecutive_failures=2))
    try:
        cycles(run, 5)
        assert run.emulator.cb405.wheel_output()[0] > 0.1
        records = cycles(run, 2)
        assert records[-1].mode == "fault" and "cb405" in (records[-1].reason or "")
        # Its replies are lost: either the zero command and MODE = STOP the daemon
        # still sends reach it, or its own watchdog (1.5 s) ramps the wheels down.
        cycles(run, 2)
        cb405 = run.emulator.cb405
        assert cb405.watchdog_tripped or cb405.mode == Mode.STOP
        assert cb405.wheel_output() == (0.0, 0.0)
        records = cycles(run, 5)  # back at t = 8.6
        assert all(r.mode == "fault" for r in records)
        assert run.emulator.cb405.mode == Mode.STOP
        assert run.emulator.cb405.wheel_output() == (0.0, 0.0)
    finally:
        run.finish()


def test_estop_stops_and_needs_resume(tmp_path: Path) -> None:
    events = """
[[events]]
at = 3.5
kind = "estop"
duration = 1.0
"""
    run = start(bench_scenario(tmp_path, events))
    try:
        records = cycles(run, 5)
        assert records[-1].mode == "stopped" and records[-1].reason == "estop"
        records = cycles(run, 4)  # released at 4.5
        assert all(r.mode == "stopped" for r in records)
        assert run.daemon.submit("resume")["ok"]
        assert "arrived" in [r.mode for r in cycles(run, 40)]
    finally:
        run.finish()


def test_an_exception_inside_a_cycle_zeroes_and_faults_and_the_loop_goes_on(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path))
    try:
        cycles(run, 3)
        assert run.emulator.cb405.holding("CMD_LEFT") > 100

        def broken(d: float, phi: float) -> tuple[float, float]:
            raise ZeroDivisionError("injected")

        run.daemon.seek.command = broken  # type: ignore[method-assign]
        record = cycles(run, 1)[-1]
        assert record.mode == "fault" and "ZeroDivisionError" in (record.reason or "")
        assert run.emulator.cb405.holding("CMD_LEFT") == 0
        records = cycles(run, 3)  # the loop is alive and keeps the chair stopped
        assert [r.k for r in records] == [record.k + 1, record.k + 2, record.k + 3]
        assert all(r.mode == "fault" for r in records)
    finally:
        run.finish()


def test_a_dead_sensor_faults(tmp_path: Path) -> None:
    events = """
[[events]]
at = 3.5
kind = "sensor_dead"
sensor = 1
"""
    run = start(bench_scenario(tmp_path, events))
    try:
        records = cycles(run, 6)
        assert records[-1].mode == "fault" and "sonar 1" in (records[-1].reason or "")
        assert run.emulator.cb405.mode == Mode.STOP
    finally:
        run.finish()


def test_a_cb405_reset_while_driving_faults_and_does_not_restart(tmp_path: Path) -> None:
    events = """
[[events]]
at = 3.5
kind = "board_reset"
board = "cb405"
"""
    run = start(bench_scenario(tmp_path, events))
    try:
        records = cycles(run, 6)
        assert records[-1].mode == "fault"
        assert run.emulator.cb405.mode == Mode.STOP
        pose = run.emulator.true_pose()
        cycles(run, 3)
        assert moved_m(pose, run.emulator.true_pose()) < 0.005
    finally:
        run.finish()


def test_a_nan_from_the_controller_zeroes_and_faults(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path))
    try:
        cycles(run, 3)
        run.daemon.seek.command = lambda d, phi: (float("nan"), 0.1)  # type: ignore[method-assign]
        record = cycles(run, 1)[-1]
        assert record.mode == "fault" and "non-finite" in (record.reason or "")
        assert record.cmd == [0.0, 0.0]
        assert run.emulator.cb405.mode == Mode.STOP
    finally:
        run.finish()
