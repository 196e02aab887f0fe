"""The cycle as named stages: every stage runs each cycle and its compute time reaches the telemetry."""

from __future__ import annotations

import json
from pathlib import Path

from tests.system.harness import assert_board_stopped, bench_scenario, cycles, start
from wheelchaird.stages import COMPUTE_STAGES, STAGES
from wheelchaird.telemetry import TelemetryWriter


def test_each_stage_time_is_in_the_telemetry_and_compute_ms_is_their_sum(tmp_path: Path) -> None:
    out = tmp_path / "run.jsonl"
    run = start(bench_scenario(tmp_path), telemetry=TelemetryWriter(out))
    try:
        records = cycles(run, 6)
    finally:
        run.finish()
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    cycle_lines = [line for line in lines if line["type"] == "cycle"]
    assert len(cycle_lines) >= 6
    for line in cycle_lines:
        stage_ms = line["stage_ms"]
        assert list(stage_ms) == list(STAGES)  # every stage, in the order the cycle runs them
        assert all(v >= 0.0 for v in stage_ms.values())
        assert abs(line["compute_ms"] - sum(stage_ms[s] for s in COMPUTE_STAGES)) < 1e-6
    # the chair drove: the stages did their work, not just ran
    assert any(r.cmd is not None and r.cmd[0] > 0.05 for r in records)


def test_a_stage_that_raises_zeroes_the_wheels_puts_the_board_in_stop_and_faults_for_good(tmp_path: Path) -> None:
    from firmware_protocol.registers import Mode

    run = start(bench_scenario(tmp_path))
    try:
        cycles(run, 3)
        cb405 = run.emulator.cb405
        assert cb405.mode == Mode.AUTO and cb405.holding("CMD_LEFT") > 50
        plan = run.daemon._stage_plan
        run.daemon._stage_plan = lambda *a: 1 / 0  # type: ignore[method-assign]  # a bug in one stage
        [rec] = cycles(run, 1)
        assert rec.mode == "fault" and "ZeroDivisionError" in (rec.reason or "")
        assert cb405.mode == Mode.STOP and (cb405.holding("CMD_LEFT"), cb405.holding("CMD_RIGHT")) == (0, 0)
        run.daemon._stage_plan = plan  # type: ignore[method-assign]  # the bug gone: nothing resumes by itself
        later = cycles(run, 4)
        assert all(r.mode == "fault" for r in later)
        assert_board_stopped(run, settle_s=3.0)
    finally:
        run.finish()
