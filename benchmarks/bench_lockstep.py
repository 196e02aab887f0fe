"""Lock-step throughput of the whole stack (daemon + emulator + bytes on the emulated wire), with a breakdown.

Run: .venv/bin/python benchmarks/bench_lockstep.py [SCENARIO ...] [--repeat N] [--no-profile] [--top K]

Each scenario (default config/scenarios/paper-fig12.toml and bench-straight)
is run end to end in lock-step through `wheelchaird.emulate.EmulatedRun`, the
same wiring as `wheelchaird --emulate --fast`, telemetry written to a
temporary file. Printed: emulated control cycles (T = the config's period,
1 s) per wall second, best of `--repeat` runs without the profiler. Then one
run under cProfile, and the wall time split by component from the
cumulative times of the functions that enter each one (a component's own
callees in another component are subtracted, so the parts add up):

- emulator world: physics, collisions, sonar cones (sim_hw.world / chair / sonar / geometry),
- boards: the emulated firmware and its Modbus slave (sim_hw.cb405 / pic / slave),
- line/bytes: the sim:// port, the lines, framing and CRC (sim_hw.line / urlhandler, firmware_protocol),
- daemon core: the navigation (wheelchaird control, fuzzy, EKF, odometry, governor, modes),
- telemetry: the record and the JSON line written (wheelchaird.telemetry),
- the rest (the daemon's cycle bookkeeping, links, logging).
The profiler slows Python calls unevenly, so the split is a guide, not a measure.
Figures, not asserts.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

from wheelchaird import emulate
from wheelchaird.config import DEFAULT_CONFIG, load_config
from wheelchaird.logs import configure_logging
from wheelchaird.telemetry import TelemetryWriter

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SCENARIOS = [ROOT / "config" / "scenarios" / "paper-fig12.toml", ROOT / "config" / "scenarios" / "bench-straight.toml"]

# Component of a function by the file it lives in (first match wins); None: not a component boundary.
COMPONENTS: list[tuple[str, str]] = [
    ("sim_hw/world.py", "emulator world"),
    ("sim_hw/chair.py", "emulator world"),
    ("sim_hw/sonar.py", "emulator world"),
    ("sim_hw/geometry.py", "emulator world"),
    ("sim_hw/cb405.py", "boards"),
    ("sim_hw/pic.py", "boards"),
    ("sim_hw/slave.py", "boards"),
    ("sim_hw/line.py", "line/bytes"),
    ("sim_hw/urlhandler/", "line/bytes"),
    ("firmware_protocol/", "line/bytes"),
    ("serial/", "line/bytes"),
    ("wheelchaird/link.py", "line/bytes"),
    ("wheelchaird/boards.py", "line/bytes"),
    ("wheelchaird/telemetry.py", "telemetry"),
    ("wheelchaird/control.py", "daemon core"),
    ("wheelchaird/fuzzy.py", "daemon core"),
    ("wheelchaird/ekf.py", "daemon core"),
    ("wheelchaird/odometry.py", "daemon core"),
    ("wheelchaird/controllers.py", "daemon core"),
    ("wheelchaird/governor.py", "daemon core"),
    ("wheelchaird/modes.py", "daemon core"),
    ("wheelchaird/switch.py", "daemon core"),
    ("sim_hw/emulator.py", "emulator loop"),
    ("sim_hw/events.py", "emulator loop"),
    ("sim_hw/clock.py", "emulator loop"),
]


def component_of(filename: str) -> str | None:
    name = filename.replace(os.sep, "/")
    for part, component in COMPONENTS:
        if part in name:
            return component
    return None


def one_run(scenario: Path, telemetry_dir: Path) -> tuple[float, float, int, float, str]:
    """(wall seconds, CPU seconds, cycles, emulated seconds, outcome) of one lock-step run of the scenario.

    Timed from `begin()` (start checks included) to the end of the run; loading
    the scenario and building the emulator and daemon are not.
    """
    config = load_config(DEFAULT_CONFIG)
    with TelemetryWriter(telemetry_dir / f"{scenario.stem}.jsonl", keep_previous=0) as writer:
        run = emulate.EmulatedRun(config, scenario, fast=True, telemetry=writer)
        cycles = 0
        original = run.daemon.run_cycle

        def counted() -> Any:
            nonlocal cycles
            cycles += 1
            return original()

        run.daemon.run_cycle = counted  # type: ignore[method-assign]
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            run.begin()
            outcome = run.run()
        finally:
            run.finish()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return wall, cpu, cycles, outcome.t, outcome.result


def breakdown(stats: pstats.Stats) -> dict[str, float]:
    """Wall seconds by component: inclusive time of each component's entry points minus nested components."""
    # Exclusive (tottime) seconds of each function, attributed to the innermost enclosing component:
    # walk each function's own time up its callers is not possible from pstats, so attribute by the
    # function's own file, falling back to the nearest caller with a component.
    raw: dict[Any, Any] = stats.stats  # type: ignore[attr-defined]
    memo: dict[Any, str] = {}

    def owner(func: Any, depth: int = 0) -> str:
        if func in memo:
            return memo[func]
        component = component_of(func[0])
        if component is None:
            callers = raw.get(func, (0, 0, 0, 0, {}))[4]
            if callers and depth < 30:
                # the caller that spent the most time calling it
                best = max(callers.items(), key=lambda kv: kv[1][3])[0]
                memo[func] = "rest"  # cycle guard
                component = owner(best, depth + 1)
            else:
                component = "rest"
        memo[func] = component
        return component

    totals: dict[str, float] = defaultdict(float)
    for func, (_cc, _nc, tottime, _cum, _callers) in raw.items():
        totals[owner(func)] += tottime
    return dict(totals)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", type=Path, default=DEFAULT_SCENARIOS)
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per scenario, the best is printed (default 3)")
    parser.add_argument("--no-profile", action="store_true", help="skip the cProfile breakdown")
    parser.add_argument("--top", type=int, default=0, help="also print the K functions with the most own time")
    args = parser.parse_args()
    configure_logging("error", sys.stderr)
    tmp = Path(tempfile.mkdtemp(prefix="bench-lockstep-"))
    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    for scenario in args.scenarios:
        best: tuple[float, float, int, float, str] | None = None
        walls = []
        for _ in range(max(1, args.repeat)):
            result = one_run(scenario, tmp)
            walls.append(result[0])
            if best is None or result[0] < best[0]:
                best = result
        assert best is not None
        wall, cpu, cycles, emulated_s, outcome = best
        print(
            f"{scenario.stem:16s} {outcome:9s} {cycles:5d} cycles ({emulated_s:6.1f} s emulated) in {wall:6.3f} s wall "
            f"({cpu:6.3f} s CPU): {cycles / wall:6.0f} cycles per wall second ({cycles / cpu:6.0f} per CPU second), "
            f"{emulated_s / wall:6.0f} x real time; an hour of driving in {3600 / (cycles / wall):5.1f} s "
            f"(runs: {', '.join(f'{w:.3f}' for w in walls)} s)"
        )
        if args.no_profile:
            continue
        profiler = cProfile.Profile()
        profiler.enable()
        p_wall, _, p_cycles, _, _ = one_run(scenario, tmp)
        profiler.disable()
        stats = pstats.Stats(profiler, stream=io.StringIO())
        parts = breakdown(stats)
        total = sum(parts.values()) or 1.0
        print(f"  under cProfile {p_wall:.3f} s; own time by component (per cycle, share):")
        for name, seconds in sorted(parts.items(), key=lambda kv: -kv[1]):
            print(f"    {name:16s} {seconds / max(p_cycles, 1) * 1e6:8.0f} us  {seconds / total:6.1%}")
        if args.top:
            out = io.StringIO()
            pstats.Stats(profiler, stream=out).sort_stats("tottime").print_stats(args.top)
            print(out.getvalue())
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
