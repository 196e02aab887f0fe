"""What the benchmarks print beside their targets: a missed target says it was missed (issue 12 item 11)."""

from __future__ import annotations

from types import ModuleType

from tests.benchmark_module import load_benchmark


def _bench_core() -> ModuleType:
    return load_benchmark("bench_core")


def test_a_missed_p99_target_is_called_missed() -> None:
    bench = _bench_core()
    assert bench.target_verdict(0.31) == "target total p99 < 0.25 ms: MISSED (0.3100 ms, 1.2 x the target)"
    assert bench.target_verdict(0.12).endswith(": met (0.1200 ms)")
    assert "MISSED" in bench.target_verdict(0.25)  # not below the target
