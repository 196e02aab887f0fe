"""benchmarks/bench_emulator.py on a short scenario: a run's emulator calls, replayed on a fresh emulator, answer the same."""

from __future__ import annotations

import pytest

from tests.benchmark_module import ROOT, load_benchmark


def test_a_recorded_run_replays_identically_and_a_changed_answer_is_caught() -> None:
    bench = load_benchmark("bench_emulator")
    scenario = ROOT / "config" / "scenarios" / "bench-straight.toml"
    log, cycles = bench.record(scenario, "pf")
    assert cycles > 5
    kinds = {kind for kind, *_ in log}
    assert {"write", "read", "timeout=", "sleep_until", "true_pose"} <= kinds
    chair = ROOT / "config" / "chair.toml"
    assert bench.replay(scenario, log, chair) > 0.0  # raises if any call answers otherwise
    # A log the emulator does not agree with is refused, naming the call.
    i = next(i for i, (kind, *_) in enumerate(log) if kind == "read" and log[i][3])
    kind, board, args, result = log[i]
    bad = log[:i] + [(kind, board, args, bytes([result[0] ^ 0xFF]) + result[1:])] + log[i + 1:]
    with pytest.raises(RuntimeError, match=f"replay diverged at call {i} \\(read"):
        bench.replay(scenario, bad, chair)
