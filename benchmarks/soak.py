"""The 24-hour soak: 86,400 one-second cycles in lock-step with random goals and random faults (seeded).

Run: .venv/bin/python benchmarks/soak.py [--hours 24] [--seed 1] [--method ekf|pf]

Prints cycles, telemetry records, faults injected (by kind), detected, answered in time, missed,
wrong commands applied (must be 0), collisions, arrivals, goals given up as a share of the reachable
goals (issue 11: under 10 %), RSS at the start (after the first
simulated 10 min) and the end, the peak RSS of the first and the last hour, wall time and the
cycle's p50/p99 wall time. The checks themselves are tests/reliability/soak.py (the same code runs
one simulated hour in CI: tests/reliability/test_soak.py). Exit status 1 when any check failed.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import structlog  # noqa: E402

from tests.reliability.soak import soak  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=24.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--method", default=None, help="[localisation] method (default: the shipped config's)")
    args = parser.parse_args()
    # the daemon's events (mode changes, faults, recoveries) are thousands over a day: warnings and up only
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.ERROR))
    try:
        report = soak(args.hours, args.seed, progress=lambda line: print(line, flush=True), method=args.method)
    except ValueError as exc:  # --method the daemon does not have
        print(f"soak: {exc}", file=sys.stderr)
        return 2
    print("\n".join(report.lines()), flush=True)
    ok = (
        report.crashed is None
        and report.telemetry_records == report.cycles
        and report.wrong_commands_applied == 0
        and report.collisions == 0
        and report.faults_missed == 0
        and report.faults_answered_in_time == report.faults_detected
        and not report.problems
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
