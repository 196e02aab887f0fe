"""The cycle as named stages: every stage runs each cycle and its compute time reaches the telemetry."""

from __future__ import annotations

import json
from pathlib import Path

from tests.system.harness import bench_scenario, cycles, start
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
