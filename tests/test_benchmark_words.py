"""What the benchmarks print beside their targets: a missed target says it was missed (issue 12 item 11)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _bench_core():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("bench_core", ROOT / "benchmarks" / "bench_core.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_missed_p99_target_is_called_missed() -> None:
    bench = _bench_core()
    assert bench.target_verdict(0.31) == "target total p99 < 0.25 ms: MISSED (0.3100 ms, 1.2 x the target)"
    assert bench.target_verdict(0.12).endswith(": met (0.1200 ms)")
    assert "MISSED" in bench.target_verdict(0.25)  # not below the target
