"""Lock-step throughput of the whole stack (daemon + emulator + bytes on the emulated wire), with a breakdown.

Run: .venv/bin/python benchmarks/bench_lockstep.py [SCENARIO ...] [--repeat N] [--no-profile] [--top K] [--method ekf|pf] [--against REV]

Each scenario (default config/scenarios/paper-fig12.toml and bench-straight)
is run end to end in lock-step through `wheelchaird.emulate.EmulatedRun`, the
same wiring as `wheelchaird --emulate --fast`, telemetry written to a
temporary file. Printed: emulated control cycles (T = the config's period,
1 s) per wall second and per CPU second (the steadier figure on a busy
machine), best of `--repeat` runs. Then the time of one run split, without a
profiler, between the emulator (inside the sim:// port calls and the
emulated clock) and the daemon's own work; then one run under cProfile, its
functions' own time summed by component (a library function counts for the
component that called it most):

- emulator world: physics, collisions, sonar cones (sim_hw.world / chair / sonar / geometry),
- boards: the emulated firmware and its Modbus slave (sim_hw.cb405 / pic / slave),
- line/bytes: the sim:// port, the lines, framing and CRC (sim_hw.line / urlhandler, firmware_protocol),
- daemon core: the navigation (wheelchaird control, fuzzy, EKF, odometry, governor, modes),
- telemetry: the record and the JSON line written (wheelchaird.telemetry),
- the rest (the daemon's cycle bookkeeping, links, logging).
The profiler slows Python calls unevenly, so the split is a guide, not a measure.
The stage times are each stage's compute time as the daemon records it
(`stage_ms` in the telemetry): mean, p50 and p99 per cycle of the best run.
The ceilings are arithmetic on the best run: its cycles over its wall time
less the localise and plan stages' recorded time (and then the emulator's,
per cycle of the split run): the most that making those parts free could buy.

`--against REV` first runs this benchmark as it is at git revision REV, from
a temporary worktree of REV (its own code and its own copy of this file,
--no-profile), on the same scenarios and methods (a REV older than --method
runs its default localiser, compared with each method here), and prints the ratio of
cycles per wall and CPU second, this tree over REV: a speed-up measured in
the same run on the same machine.
Figures, not asserts.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import re
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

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
    ("wheelchaird/localisation/ekf.py", "daemon core"),
    ("wheelchaird/localisation/odometry.py", "daemon core"),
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


class EmulatorStopwatch:
    """Wall time spent inside the emulator: the sim:// port calls and the daemon's emulated clock.

    Installed by wrapping those methods for the duration of a `with`; what is
    not in them is the daemon's own work (cycle, links, decoders, telemetry).
    A nested call (a port call inside the clock, say) is counted once.
    """

    def __init__(self) -> None:
        self.seconds = 0.0
        self._depth = 0
        self._saved: list[tuple[Any, str, Any]] = []

    def _wrap(self, cls: Any, name: str) -> None:
        original = cls.__dict__[name]
        watch = self

        if isinstance(original, property):
            getter = original.fget

            def timed_get(obj: Any) -> Any:
                return watch._timed(getter, obj)

            setattr(cls, name, property(timed_get, original.fset))
        else:

            def timed(*args: Any, **kwargs: Any) -> Any:
                return watch._timed(original, *args, **kwargs)

            setattr(cls, name, timed)
        self._saved.append((cls, name, original))

    def _timed(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        if self._depth:
            return fn(*args, **kwargs)
        self._depth += 1
        start = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - start
            self._depth -= 1

    def __enter__(self) -> EmulatorStopwatch:
        from sim_hw.emulator import EmulatorClock
        from sim_hw.urlhandler.protocol_sim import Serial

        for name in ("read", "write", "reset_input_buffer", "reset_output_buffer", "flush", "in_waiting"):
            self._wrap(Serial, name)
        for name in ("now", "sleep_until"):
            self._wrap(EmulatorClock, name)
        return self

    def __exit__(self, *exc: object) -> None:
        for cls, name, original in reversed(self._saved):
            setattr(cls, name, original)
        self._saved.clear()


COMPUTE_MS: list[float] = []  # the last run's compute_ms of every cycle


def one_run(scenario: Path, telemetry_dir: Path, method: str | None = None) -> tuple[float, float, int, float, str]:
    """(wall seconds, CPU seconds, cycles, emulated seconds, outcome) of one lock-step run of the scenario.

    Timed from `begin()` (start checks included) to the end of the run; loading
    the scenario and building the emulator and daemon are not. `method`: the
    [localisation] method (None: the config's).
    """
    config = load_config(DEFAULT_CONFIG)
    if method is not None:
        config = config.model_copy(update={"localisation": config.localisation.model_copy(update={"method": method})})
    COMPUTE_MS.clear()
    with TelemetryWriter(telemetry_dir / f"{scenario.stem}.jsonl", keep_previous=0) as writer:
        run = emulate.EmulatedRun(config, scenario, fast=True, telemetry=writer)
        cycles = 0
        original = run.daemon.run_cycle

        def counted() -> Any:
            nonlocal cycles
            cycles += 1
            record = original()
            COMPUTE_MS.append(record.compute_ms)
            return record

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
    """Seconds by component: each function's own time, given to the component of its file or, for a
    library function (numpy, json, builtins), to that of the caller that spent the most time in it."""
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
    parser.add_argument("--method", action="append", choices=["ekf", "pf"], dest="methods",
                        help="[localisation] method to run (repeatable; default: ekf and pf side by side)")
    parser.add_argument("--against", default=None, metavar="REV",
                        help="first run this benchmark at git revision REV and print the ratio")
    args = parser.parse_args()
    args.methods = args.methods or ["ekf", "pf"]
    configure_logging("error", sys.stderr)
    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    args.scenarios = [Path(s).resolve() for s in args.scenarios]
    base = against(args.against, args) if args.against else {}
    with tempfile.TemporaryDirectory(prefix="bench-lockstep-") as name:
        for scenario in args.scenarios:
            for method in args.methods:
                rate = measure_method(scenario, Path(name), args, method)
                key = f"{scenario.stem} {method}"
                old = base.get(key) or base.get(scenario.stem)
                if old is not None:
                    print(f"  against {args.against}: {old[0]:.0f} -> {rate[0]:.0f} cycles per wall second "
                          f"({rate[0] / old[0]:.2f}x), {old[1]:.0f} -> {rate[1]:.0f} per CPU second ({rate[1] / old[1]:.2f}x)")
    print(f"load average at end {os.getloadavg()[0]:.2f}")


_RATE = re.compile(r"^(\S+(?: (?:ekf|pf))?)\s+\S+\s+\d+ cycles .*?:\s+(\d+) cycles per wall second \(\s*(\d+) per CPU second\)")


def against(rev: str, args: argparse.Namespace) -> dict[str, tuple[float, float]]:
    """Cycles per (wall, CPU) second of each scenario and method, from this benchmark as it is at `rev`."""
    with tempfile.TemporaryDirectory(prefix="bench-lockstep-base-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(tree), rev], check=True)
        try:
            short = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                                   capture_output=True, text=True).stdout.strip()
            cmd = [sys.executable, str(tree / "benchmarks" / "bench_lockstep.py"), *map(str, args.scenarios),
                   "--repeat", str(args.repeat), "--no-profile"]
            script = (tree / "benchmarks" / "bench_lockstep.py").read_text()
            if "--method" in script:
                for method in args.methods:
                    cmd += ["--method", method]
                print(f"--- {rev} ({short}), from a worktree of it:")
            else:
                # Older than the particle filter: one localiser, its default; compared with each method here.
                print(f"--- {rev} ({short}), from a worktree of it (no --method there: its default localiser):")
            out = subprocess.run(cmd, cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)},
                                 capture_output=True, text=True)
            print(out.stdout.rstrip())
            if out.returncode:
                print(out.stderr.rstrip()[-2000:])
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False)
    print("--- this tree:")
    rates = {}
    for line in out.stdout.splitlines():
        m = _RATE.match(line)
        if m:
            rates[m.group(1)] = (float(m.group(2)), float(m.group(3)))
    return rates


def stage_ms(telemetry: Path) -> dict[str, list[float]]:
    """Each stage's compute time (ms) in every cycle of a run, from `stage_ms` in its records."""
    per: dict[str, list[float]] = defaultdict(list)
    with telemetry.open() as fh:
        for line in fh:
            rec = json.loads(line)
            for name, ms in (rec.get("stage_ms") or {}).items():
                per[name].append(float(ms))
    return dict(per)


def stage_times(per: dict[str, list[float]]) -> str:
    """Mean, p50 and p99 (ms) of each stage over a run's cycles."""
    if not per:
        return "  stage times: none in the telemetry (no stage_ms)"
    rows = [f"  stage times (ms a cycle, stage_ms of the best run's {len(next(iter(per.values())))} cycles):"]
    for name, values in per.items():
        a = np.asarray(values)
        rows.append(f"    {name:9s} mean {a.mean():7.3f}  p50 {np.percentile(a, 50):7.3f}  p99 {np.percentile(a, 99):7.3f}")
    return "\n".join(rows)


def ceilings(per: dict[str, list[float]], wall_s: float, cycles: int, emulator_s_per_cycle: float) -> str:
    """What the best run's rate would be if some of its cost were nothing: its wall time less the
    stages' recorded time (and the emulator's, from the split run, per cycle), the cycles the same.
    Arithmetic on measured times, not a run: an upper bound on what speeding those parts up can buy."""
    def rate(free_s: float) -> str:
        left = wall_s - free_s
        return f"{cycles / left:6.0f}" if left > 0 else "   inf"

    sums = {name: sum(values) / 1e3 for name, values in per.items()}
    localise, plan = sums.get("localise", 0.0), sums.get("plan", 0.0)
    emulator = emulator_s_per_cycle * cycles
    return (f"  ceiling (cycles per wall second if these cost nothing): localise {rate(localise)}, plan {rate(plan)}, "
            f"both {rate(localise + plan)}, both and the emulator {rate(localise + plan + emulator)}")


def measure_method(scenario: Path, tmp: Path, args: argparse.Namespace, method: str) -> tuple[float, float]:
    """The best of `args.repeat` timed runs of one scenario with one [localisation] method, its stage
    times, then (unless --no-profile) its breakdown; (cycles per wall second, per CPU second) of the best."""
    best: tuple[float, float, int, float, str] | None = None
    walls = []
    compute: list[float] = []
    stages: dict[str, list[float]] = {}
    for _ in range(max(1, args.repeat)):
        result = one_run(scenario, tmp, method)
        walls.append(result[0])
        compute.extend(COMPUTE_MS)
        if best is None or result[0] < best[0]:
            best = result
            stages = stage_ms(tmp / f"{scenario.stem}.jsonl")
    assert best is not None
    wall, cpu, cycles, emulated_s, outcome = best
    ordered = sorted(compute)
    p50, p99 = ordered[len(ordered) // 2], ordered[min(len(ordered) - 1, int(0.99 * (len(ordered) - 1) + 0.5))]
    print(
        f"{scenario.stem + ' ' + method:20s} {outcome:9s} {cycles:5d} cycles ({emulated_s:6.1f} s emulated) in {wall:6.3f} s wall "
        f"({cpu:6.3f} s CPU): {cycles / wall:6.0f} cycles per wall second ({cycles / cpu:6.0f} per CPU second), "
        f"{emulated_s / wall:6.0f} x real time; an hour of driving in {3600 / (cycles / wall):5.1f} s "
        f"(runs: {', '.join(f'{w:.3f}' for w in walls)} s)"
    )
    print(f"  cycle compute_ms (sense to govern, every cycle of the {len(walls)} runs): p50 {p50:.2f} ms, "
          f"p99 {p99:.2f} ms, max {ordered[-1]:.2f} ms")
    print(stage_times(stages))
    rate = (cycles / wall, cycles / cpu)
    with EmulatorStopwatch() as watch:
        s_wall, _, s_cycles, _, _ = one_run(scenario, tmp, method)
    per = 1e3 / max(s_cycles, 1)
    print(f"  split (no profiler, one run): emulator and its ports {watch.seconds * per:.3f} ms a cycle, "
          f"the daemon's own work {(s_wall - watch.seconds) * per:.3f} ms a cycle")
    print(ceilings(stages, wall, cycles, watch.seconds / max(s_cycles, 1)))
    if args.no_profile:
        return rate
    profiler = cProfile.Profile()
    profiler.enable()
    p_wall, _, p_cycles, _, _ = one_run(scenario, tmp, method)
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
    return rate


if __name__ == "__main__":
    main()
