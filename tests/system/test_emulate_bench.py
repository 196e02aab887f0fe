"""`wheelchaird --emulate` on a bench: a fault does not end the run, the live status line (issue 12 items 7, 8)."""

from __future__ import annotations

import io
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.system.harness import ROOT, bench_scenario, config, cycles, start
from wheelchaird import cli
from wheelchaird.logs import BeforeEachWrite
from wheelchaird.telemetry import read_telemetry

UNPLUG = """
[[events]]
kind = "unplug"
at = 5.0
board = "cb405"
"""


def test_an_emulated_run_goes_on_to_its_time_limit_after_a_fault(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = bench_scenario(tmp_path, UNPLUG, time_limit=20.0, goal_x=5.0)
    out = tmp_path / "run.jsonl"
    code = cli.main(["--emulate", "--fast", "--scenario", str(scenario), "--telemetry", str(out)])
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    assert code == 1
    # to the time limit, the reason and when it faulted, and what the board holds then: the
    # daemon could not stop it (the cable is out), the board's own watchdog did
    assert re.match(r"bench: fault at t = 2\d\.\d s", summary), summary
    assert "cb405" in summary and "(at t = " in summary, summary
    assert "cb405 MODE=AUTO" in summary and "watchdog tripped" in summary and "wheels 0/0 mm/s" in summary, summary
    assert "daemon fault (latched, waits for resume)" in summary, summary
    run = read_telemetry(out)
    assert run.end is not None and run.end["result"] == "fault" and "cb405" in run.end["reason"]
    assert run.cycles[-1]["t"] >= 20.0 - 1e-9
    faulted = [c for c in run.cycles if c["mode"] == "fault"]
    assert faulted and faulted[0]["t"] < 8.0 and all(c["mode"] == "fault" for c in run.cycles[run.cycles.index(faulted[0]):])


def test_a_run_that_faulted_and_was_resumed_may_still_arrive(tmp_path: Path) -> None:
    unplug_briefly = UNPLUG + "duration = 3.0\n"
    run = start(bench_scenario(tmp_path, unplug_briefly, time_limit=120.0))
    try:
        for _ in range(40):
            record = cycles(run, 1)[-1]
            if run._ended(record):
                break
            if record.mode == "fault" and run.daemon.submit("resume")["ok"]:
                break
        assert run.first_fault is not None and "cb405" in run.first_fault[1]
        while not run._ended(cycles(run, 1)[-1]):
            pass
        assert run.outcome is not None and run.outcome.result == "arrived", run.summary()
    finally:
        run.finish()


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_status_line_shows_the_daemons_goal_and_log_lines_start_on_a_clean_line(tmp_path: Path) -> None:
    screen = _Terminal()
    run = start(bench_scenario(tmp_path), status_out=screen)
    try:
        cycles(run, 2)
        assert run.daemon.submit("goto", x=1.0, y=2.0)["ok"]  # what `wheelchairctl goto 1 2` does
        record = cycles(run, 1)[-1]
        shown = screen.getvalue().rsplit("\r", 1)[-1]
        pose = record.pose
        assert pose is not None
        assert f"to go {math.hypot(1.0 - pose[0], 2.0 - pose[1]):5.2f} m" in shown, shown
        logs = BeforeEachWrite(screen, run.clear_status)
        logs.write("2026-12-18T07:00:00Z [info] goal_set x=1.0 y=2.0\n")
        after = screen.getvalue().split("to go", 1)[-1]
        assert "\r\x1b[K2026-12-18T07:00:00Z [info]" in after  # the status line wiped, then the log line
        assert logs.isatty()
    finally:
        run.finish()


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs ptys")
def test_on_a_terminal_no_log_line_is_glued_onto_the_status_line() -> None:
    master, slave = os.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "wheelchaird.cli", "--emulate", "--fast"],
        cwd=ROOT, stdin=subprocess.DEVNULL, stdout=slave, stderr=slave,
    )
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert proc.wait(60) == 0
    text = b"".join(chunks).decode(errors="replace")
    assert "to go" in text and "arrived" in text
    for line in re.split(r"\r?\n", text):
        last = line.rsplit("\x1b[K", 1)[-1]  # what is left on the terminal line after the last wipe
        assert not ("to go" in last and re.search(r"\[\s*(info|warning|error)", last)), repr(line)
