"""Whole stack: start checks, bad configs opening nothing, stop at once, shutdown leaving the CB405 stopped."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from firmware_protocol.registers import Mode
from sim_hw.emulator import Emulator
from tests.system.harness import ROOT, assert_board_stopped, bench_scenario, config_file, cycles, start
from wheelchaird import cli


def test_shutdown_leaves_the_cb405_stopped_with_zero_setpoints(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path))
    try:
        cycles(run, 4)
        cb405 = run.emulator.cb405
        assert cb405.mode == Mode.AUTO and cb405.holding("CMD_LEFT") > 100
        run.daemon.request_shutdown("SIGTERM")
        run.daemon.shutdown()
        assert not run.daemon.cb405.link.is_open and not run.daemon.pic.link.is_open
        assert_board_stopped(run)
    finally:
        run.finish()


def test_start_puts_the_cb405_in_stop_and_configures_it(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path), goto=False)
    try:
        cb405 = run.emulator.cb405
        assert cb405.mode == Mode.STOP
        assert cb405.holding("WATCHDOG_MS") == 1500
        assert cb405.holding("ACCEL_LIMIT") == 250
        assert run.daemon.identities["cb405"].board_id == 0xCB05
        assert run.daemon.identities["pic"].board_id == 0x0877
        records = cycles(run, 3)
        assert all(r.mode == "idle" and r.cmd == [0.0, 0.0] for r in records)
        assert [r.k for r in records] == [0, 1, 2]
    finally:
        run.finish()


def test_command_sequence_increments(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path))
    try:
        seqs = []
        for _ in range(3):
            cycles(run, 1)
            seqs.append(run.emulator.cb405.holding("CMD_SEQ"))
        assert seqs[1] == seqs[0] + 1 and seqs[2] == seqs[1] + 1
    finally:
        run.finish()


def test_stop_request_acts_before_the_next_deadline(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path, goal_x=5.5))
    daemon = run.daemon
    try:
        records: list = []
        done = threading.Event()
        thread = threading.Thread(target=lambda: daemon.run(until=lambda r: records.append(r) or done.is_set()))
        thread.start()
        while len(records) < 3 and thread.is_alive():
            threading.Event().wait(0.0005)
        result = daemon.submit("stop")  # from this thread, while the cycle thread runs
        done.set()
        thread.join(30)
        assert result["ok"] and result["mode"] == "stopped"
        stopped_at = result["t"]  # when the cycle thread executed it (zero + MODE = STOP written)
        assert run.emulator.cb405.mode == Mode.STOP
        before = [r for r in records if r.t <= stopped_at]
        assert before[-1].mode == "seek"  # it was driving
        # between two cycles: the wake-up cut the wait short, mid-period
        assert stopped_at - before[-1].t < daemon.period_s
        after = [r for r in records if r.t > stopped_at]
        assert all(r.mode == "stopped" and r.cmd == [0.0, 0.0] for r in after)
    finally:
        run.finish()


def test_goto_refused_outside_the_map_or_too_close_to_a_wall(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path), goto=False)
    try:
        reply = run.daemon.submit("goto", x=20.0, y=0.0)
        assert not reply["ok"] and "outside the map" in reply["error"]
        reply = run.daemon.submit("goto", x=5.9, y=0.0)  # 0.1 m from the wall at x = 6
        assert not reply["ok"] and "wall" in reply["error"]
        assert run.daemon.modes.mode == "idle"
        reply = run.daemon.submit("goto", x=2.0, y=1.0)
        assert reply["ok"] and run.daemon.modes.mode == "seek"
    finally:
        run.finish()


def test_pose_request_resets_the_estimate(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path), goto=False)
    try:
        reply = run.daemon.submit("pose", x=1.0, y=-1.0, theta=0.5)
        assert reply["ok"]
        record = cycles(run, 1)[-1]
        assert record.pose is not None and abs(record.pose[0] - 1.0) < 0.05 and abs(record.pose[2] - 0.5) < 0.05
        assert record.cov is not None and record.cov[0][0] <= 0.011
        assert not run.daemon.submit("pose", x=50.0, y=0.0, theta=0.0)["ok"]
    finally:
        run.finish()


def _bad_config(tmp_path: Path, port_cb405: str, port_pic: str) -> Path:
    return config_file(tmp_path, cb405=port_cb405, pic=port_pic, name="bad.toml",
                       replace={"stop_distance_m = 0.25": "stop_distance_m = -0.25"})


def test_bad_config_exits_2_and_never_opens_a_port(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    emulator = Emulator.from_scenario(bench_scenario(tmp_path), ROOT / "config" / "chair.toml", record_wire=True)
    emulator.register("badconfig")
    try:
        path = _bad_config(tmp_path, "sim://cb405?emulator=badconfig", "sim://pic?emulator=badconfig")
        assert cli.main(["--config", str(path)]) == 2
        err = capsys.readouterr().err
        assert str(path) in err and "governor.stop_distance_m" in err and "greater than" in err
        assert cli.main(["--config", str(path), "--emulate", "--fast"]) == 2
        emulator.advance_to(1.0)
        assert emulator.wire_log == []  # the CB405 (and the PIC) received no byte
    finally:
        emulator.close()


def test_emulated_run_exits_0_on_arrival(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out" / "run.jsonl"  # a directory that does not exist yet (the README's command)
    assert cli.main(["--emulate", "--fast", "--telemetry", str(out)]) == 0
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    assert "arrived" in summary and "MODE=STOP setpoints 0/0" in summary
    from wheelchaird.telemetry import read_telemetry

    run = read_telemetry(out)
    assert run.end is not None and run.end["result"] == "arrived"
    assert run.cycles and {"k", "t", "mode", "pose", "cov", "odom", "truth", "ranges", "wheel", "cmd", "goal",
                            "compute_ms", "latency_ms"} <= set(run.cycles[0])


def test_sigterm_to_a_real_process_leaves_the_cb405_stopped() -> None:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "wheelchaird.cli", "--emulate"],  # real time
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        # wait until it reports ready (the log goes to stderr), then let it drive a little
        assert proc.stderr is not None
        for line in proc.stderr:
            if "goal_set" in line:
                break
        threading.Event().wait(2.5)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0
    last = out.strip().splitlines()[-1]
    assert "stopped" in last and "MODE=STOP setpoints 0/0" in last


def test_a_late_cycle_skips_to_the_next_deadline_without_a_burst(tmp_path: Path) -> None:
    run = start(bench_scenario(tmp_path), goto=False)
    daemon = run.daemon
    try:
        real_cycle = daemon.run_cycle
        calls = []

        def cycle_with_one_stall():
            record = real_cycle()
            calls.append(record.t)
            if len(calls) == 3:
                daemon.clock.sleep_until(record.t + 2.5)  # this cycle takes 2.5 periods
            return record

        daemon.run_cycle = cycle_with_one_stall  # type: ignore[method-assign]
        daemon.run(max_cycles=6)
        t0 = daemon.timer.t0
        slots = [round(t - t0, 6) for t in calls]
        # cycles 0, 1, 2 on time; cycle 2 overran to 4.5 s: deadlines 3 and 4 are skipped,
        # the next cycle runs at 5 s, and the grid t0 + k*T is kept (no drift)
        assert [int(s) for s in slots] == [0, 1, 2, 5, 6, 7]
        assert all(s - int(s) < 0.05 for s in slots)
        assert daemon.timer.stats.overruns == 1 and daemon.timer.stats.skipped == 2
    finally:
        run.finish()


def test_fuzzy_subcommand_is_dispatched(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["fuzzy", "eval", "seek", "--d", "2.0", "--phi", "0.0"]) == 0
    out = capsys.readouterr().out
    assert "Vd" in out and "Vg" in out


def test_fast_without_emulate_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["--fast"]) == 2
    assert "--emulate" in capsys.readouterr().err


def test_swapped_ports_fail_the_start_checks_with_the_board_id(tmp_path: Path) -> None:
    from wheelchaird.daemon import StartError
    from wheelchaird.emulate import EmulatedRun

    from tests.system.harness import config

    run = EmulatedRun(config(), bench_scenario(tmp_path), fast=True)
    boards = run.config.boards
    swapped = boards.model_copy(update={
        "cb405": boards.cb405.model_copy(update={"port": boards.pic.port}),
        "pic": boards.pic.model_copy(update={"port": boards.cb405.port}),
    })
    run.daemon.config = run.config.model_copy(update={"boards": swapped})
    try:
        # the PIC does not answer address 1 at all: a timeout that names the board and its port
        with pytest.raises(StartError, match=r"no reply .*board cb405 on port sim://pic"):
            run.daemon.start()
        assert run.emulator.cb405.mode == Mode.STOP  # nothing was set to drive
        assert not run.daemon.cb405.link.is_open
    finally:
        run.emulator.close()
