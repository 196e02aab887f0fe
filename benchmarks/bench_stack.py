"""The whole stack (daemon + emulated boards + bytes on the emulated wire): throughput, jitter, latency, memory.

Run: .venv/bin/python benchmarks/bench_stack.py [--cycles 3600] [--rt-cycles 300] [--rt-period 0.1]

1. Lock-step throughput: the daemon drives a loop of goals in the open room
   (bench-straight's map) for an hour of emulated time (3600 cycles of
   T = 1 s), telemetry written; emulated cycles per wall second. Then each
   of the paper's scenarios end to end, once.
2. Real-time cycle-start jitter: the same loop paced by the wall clock at a
   short period; each cycle's start (wall, perf_counter) against its
   deadline t0 + k T, with t0 taken as the least late cycle's (so lateness
   >= 0). The shortest period the config allows is 0.1 s, and the wire
   alone needs ~57 ms a cycle at 19200 baud, so 20 ms cannot be run: the
   floor is printed.
3. Sense-to-actuate latency (the telemetry's latency_ms: cycle start to the
   command's reply) against the wire time of the frames on the critical path
   at 19200 baud 8E1 (11 bits a character): the longer of the two concurrent
   polls (request + reply) plus the command write (request + reply), with no
   silences, turnarounds or computing: the physical floor. As a ratio.
4. Memory of a long lock-step run under tracemalloc: traced memory after
   10 %, 50 % and 100 % of the cycles (it should not grow), the peak, and
   the process's max RSS.
Figures, not asserts.
"""

from __future__ import annotations

import argparse
import io
import os
import resource
import statistics
import sys
import tempfile
import time
import tracemalloc
from collections import Counter
from pathlib import Path
from typing import Any

from firmware_protocol.frames import FunctionCode, ReadResponse, WriteMultipleResponse, encode
from firmware_protocol.registers import (
    read_cb405_inputs_request,
    read_pic_inputs_request,
    wheel_command_request,
)
from wheelchaird import emulate
from wheelchaird.chairconfig import read_toml
from wheelchaird.config import DEFAULT_CONFIG, DaemonConfig, config_from_dict
from wheelchaird.logs import configure_logging
from wheelchaird.telemetry import TelemetryWriter

ROOT = Path(__file__).resolve().parent.parent
LOOP_SCENARIO = ROOT / "config" / "scenarios" / "bench-straight.toml"
PAPER = sorted((ROOT / "config" / "scenarios").glob("paper-*.toml"))
# A loop of goals in the 8 x 6 m open room, each well clear of the walls.
GOALS = [(4.0, 1.5), (0.0, 1.5), (0.0, -1.5), (4.0, -1.5)]
BAUD = 19200
BITS_PER_CHAR = 11  # 8E1: start + 8 data + parity + stop


def wire_floor_s() -> tuple[float, str]:
    """The wire time of the frames on one cycle's critical path, and how it was counted."""
    cb_req = read_cb405_inputs_request()
    pic_req = read_pic_inputs_request()
    cmd = wheel_command_request(0.1, 0.1, 1)
    sizes = {
        "cb405 poll": len(encode(cb_req)) + len(encode(ReadResponse(cb_req.address, FunctionCode.READ_INPUT, (0,) * cb_req.count))),
        "pic poll": len(encode(pic_req)) + len(encode(ReadResponse(pic_req.address, FunctionCode.READ_INPUT, (0,) * pic_req.count))),
        "command": len(encode(cmd)) + len(encode(WriteMultipleResponse(cmd.address, cmd.start, len(cmd.values)))),
    }
    chars = max(sizes["cb405 poll"], sizes["pic poll"]) + sizes["command"]
    how = ", ".join(f"{k} {v} B" for k, v in sizes.items())
    return chars * BITS_PER_CHAR / BAUD, f"max(polls) + command = {chars} characters ({how})"


def config(period_s: float = 1.0) -> DaemonConfig:
    data: dict[str, Any] = read_toml(DEFAULT_CONFIG)
    data.setdefault("cycle", {})["period_s"] = period_s
    # The PIC's sweep of four rangers takes ~0.26 s: at short periods allow it more cycles.
    data.setdefault("faults", {})["sweep_stall_cycles"] = max(2, int(0.6 / period_s) + 1)
    return config_from_dict(data, DEFAULT_CONFIG)


class GoalLoop:
    """`until` callback of Daemon.run: on arrival, the next goal of the loop; collects the records."""

    def __init__(self, run: emulate.EmulatedRun, keep: bool = True) -> None:
        self.run = run
        self.keep = keep  # False: store nothing per cycle (the memory run measures the stack, not us)
        self.next_goal = 0
        self.legs = 0
        self.latency_ms: list[float] = []
        self.modes: Counter[str] = Counter()
        self.run.daemon.goto(*GOALS[0])

    def __call__(self, record: Any) -> bool:
        self.modes[record.mode] += 1
        if self.keep and record.latency_ms is not None:
            self.latency_ms.append(record.latency_ms)
        if record.mode == "arrived":
            self.legs += 1
            self.next_goal = (self.next_goal + 1) % len(GOALS)
            self.run.daemon.goto(*GOALS[self.next_goal])
        return False


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    if not s:
        return float("nan")
    return s[min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))]


def drive_loop(cfg: DaemonConfig, cycles: int, fast: bool, telemetry_dir: Path, memory: bool = False) -> dict[str, Any]:
    writer = TelemetryWriter(telemetry_dir / f"loop-{'fast' if fast else 'rt'}-{cycles}.jsonl", keep_previous=0)
    run = emulate.EmulatedRun(cfg, LOOP_SCENARIO, fast=fast, telemetry=writer)
    run.begin(goto=False)
    loop = GoalLoop(run, keep=not memory)
    starts: list[tuple[int, float]] = []
    snapshots: list[tuple[int, float, Any]] = []
    original = run.daemon.run_cycle
    count = 0

    def timed_cycle() -> Any:
        nonlocal count
        start = time.perf_counter()
        record = original()
        count += 1
        if not memory:
            starts.append((record.k, start))
        elif count in marks:
            snapshots.append((count, tracemalloc.get_traced_memory()[0] / 1e6, tracemalloc.take_snapshot()))
        return record

    marks = {max(cycles // 10, 1), max(cycles // 2, 1), cycles}
    run.daemon.run_cycle = timed_cycle  # type: ignore[method-assign]
    t0 = time.perf_counter()
    run.daemon.run(until=loop, max_cycles=cycles)
    wall = time.perf_counter() - t0
    emulated = run.emulator.now()
    collided = run.emulator.collided
    overruns = run.daemon.timer.stats.overruns if run.daemon.timer else None
    run.finish()
    writer.close()
    return {
        "wall_s": wall,
        "emulated_s": emulated,
        "cycles": count,
        "starts": starts,
        "latency_ms": loop.latency_ms,
        "legs": loop.legs,
        "modes": dict(loop.modes),
        "collided": collided,
        "overruns": overruns,
        "snapshots": snapshots,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=3600, help="lock-step cycles (default 3600: an hour at T = 1 s)")
    parser.add_argument("--rt-cycles", type=int, default=300, help="real-time cycles for the jitter (default 300)")
    parser.add_argument("--rt-period", type=float, default=0.1, help="real-time period, s (default 0.1, the config minimum)")
    parser.add_argument("--memory-cycles", type=int, default=3600, help="cycles of the tracemalloc run")
    args = parser.parse_args()
    configure_logging("error", sys.stderr)
    floor_s, floor_how = wire_floor_s()
    tmp = Path(tempfile.mkdtemp(prefix="bench-stack-"))
    # Wall-clock figures are only as quiet as the machine: say how busy it was.
    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")

    print(f"1. lock-step throughput, goal loop in the open room, {args.cycles} cycles of T = 1 s, telemetry on")
    fast = drive_loop(config(1.0), args.cycles, True, tmp)
    rate = fast["cycles"] / fast["wall_s"]
    print(f"   {fast['cycles']} cycles ({fast['emulated_s']:.0f} s emulated) in {fast['wall_s']:.2f} s wall: "
          f"{rate:.0f} emulated cycles per wall second; an hour of driving in {3600 / rate:.2f} s")
    print(f"   legs driven {fast['legs']}, modes {fast['modes']}, collided {fast['collided']}")
    for path in PAPER:
        t0 = time.perf_counter()
        with TelemetryWriter(tmp / f"{path.stem}.jsonl", keep_previous=0) as writer:
            outcome = emulate.run_scenario(config(1.0), path, fast=True, telemetry=writer, out=io.StringIO())
        wall = time.perf_counter() - t0
        print(f"   {path.stem:12s} {outcome.result:9s} {outcome.t:6.1f} s emulated in {wall:5.2f} s wall "
              f"({outcome.t / wall:6.0f} x real time)")

    print(f"\n2./3. sense-to-actuate latency; wire floor {floor_s * 1000:.1f} ms: {floor_how} at {BAUD} 8E1")
    lat = fast["latency_ms"]
    print(f"   lock-step (emulated time): p50 {pct(lat, 50):.1f} ms, p99 {pct(lat, 99):.1f} ms; "
          f"ratio to the floor p50 {pct(lat, 50) / (floor_s * 1000):.2f}, p99 {pct(lat, 99) / (floor_s * 1000):.2f}")
    period = args.rt_period
    print(f"   (a 20 ms period is below the wire floor of {floor_s * 1000:.0f} ms a cycle: real time runs at T = {period} s)")
    rt = drive_loop(config(period), args.rt_cycles, False, tmp)
    offset = min(start - k * period for k, start in rt["starts"])
    lateness_ms = [(start - k * period - offset) * 1000 for k, start in rt["starts"]]
    steps = [b - a for (_, a), (_, b) in zip(rt["starts"], rt["starts"][1:])]
    print(f"   real time, T = {period} s, {rt['cycles']} cycles in {rt['wall_s']:.1f} s: cycle start lateness "
          f"p50 {pct(lateness_ms, 50):.2f} ms, p99 {pct(lateness_ms, 99):.2f} ms, max {max(lateness_ms):.2f} ms; "
          f"start-to-start p50 {statistics.median(steps) * 1000:.2f} ms; overruns {rt['overruns']}")
    lat = rt["latency_ms"]
    print(f"   real time latency: p50 {pct(lat, 50):.1f} ms, p99 {pct(lat, 99):.1f} ms; ratio to the floor "
          f"p50 {pct(lat, 50) / (floor_s * 1000):.2f}, p99 {pct(lat, 99) / (floor_s * 1000):.2f}; modes {rt['modes']}")

    print(f"\n4. memory, lock-step {args.memory_cycles} cycles under tracemalloc")
    tracemalloc.start()
    mem = drive_loop(config(1.0), args.memory_cycles, True, tmp, memory=True)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    marks = ", ".join(f"after {k} cycles {mb:.2f} MB" for k, mb, _ in mem["snapshots"])
    print(f"   traced: {marks}; peak {peak / 1e6:.2f} MB")
    if len(mem["snapshots"]) >= 2:
        first, last = mem["snapshots"][0], mem["snapshots"][-1]
        grown = [d for d in last[2].compare_to(first[2], "lineno") if d.size_diff > 0][:4]
        span = last[0] - first[0]
        print(f"   what grew between cycle {first[0]} and {last[0]} (bytes a cycle, where):")
        for d in grown:
            frame = d.traceback[0]
            print(f"     {d.size_diff / span:8.1f} B/cycle  {frame.filename}:{frame.lineno}")
    print(f"   max RSS of the process {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.1f} MB")
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
