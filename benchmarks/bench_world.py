"""Cost of one emulated control period of the world: 1 s of physics plus a full 4-sonar sweep.

Run: .venv/bin/python benchmarks/bench_world.py [--periods N]
Map: config/maps/cluttered-hall.toml (the paper's Fig. 12, 65 surfaces).
Physics is stepped as the emulator loop steps it while the CB405 ramps:
20 ms steps at the mean wheel speed of each step. Prints p50 / p99 in µs
(wall time; the period also in thread CPU time, which a loaded machine
disturbs less).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from pathlib import Path

from sim_hw.chair import Pose
from sim_hw.geometry import footprint_clearance
from sim_hw.scenario import load_chair, load_scenario
from sim_hw.world import World

ROOT = Path(__file__).resolve().parent.parent


def percentiles(samples_s: list[float]) -> str:
    ordered = sorted(samples_s)
    p50 = statistics.median(ordered) * 1e6
    p99 = ordered[min(len(ordered) - 1, math.ceil(0.99 * len(ordered)) - 1)] * 1e6
    return f"p50 {p50:8.1f} µs   p99 {p99:8.1f} µs"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=2000)
    args = parser.parse_args()
    chair = load_chair(ROOT / "config" / "chair.toml")
    scenario = load_scenario(ROOT / "config" / "scenarios" / "paper-fig12.toml", chair)
    world = World.from_scenario(scenario, chair)
    print(f"map {scenario.map.name}: {world.surfaces.count} surfaces, {len(world.surfaces.edge_points)} edge points")

    physics, sweep, period, ranging, clearance, cpu = [], [], [], [], [], []
    for k in range(args.periods):
        # A gentle weave so the chair turns, ramps and stays in the hall.
        phase = 2 * math.pi * (k % 40) / 40
        target = (0.15 + 0.08 * math.sin(phase), 0.15 - 0.08 * math.sin(phase))
        if k % 40 == 0:
            world.place(Pose(-5.0, -5.0, 0.8))  # back to the start: 40 s of weaving stays clear
        start = world.chair.wheel_m_s
        c0 = time.thread_time()
        t0 = time.perf_counter()
        for i in range(50):
            a, b = i / 50, (i + 1) / 50
            mean = tuple(s + (e - s) * (a + b) / 2 for s, e in zip(start, target))
            world.step(0.02, mean)
        t1 = time.perf_counter()
        for channel in range(4):
            r0 = time.perf_counter()
            world.sonar_range(channel, 3.0)
            ranging.append(time.perf_counter() - r0)
        t2 = time.perf_counter()
        cpu.append(time.thread_time() - c0)
        footprint_clearance(world.surfaces, world.footprint, world.pose)
        t3 = time.perf_counter()
        physics.append(t1 - t0)
        sweep.append(t2 - t1)
        period.append(t2 - t0)
        clearance.append(t3 - t2)

    print(f"physics, 1 s in 50 steps : {percentiles(physics)}")
    print(f"one ranging              : {percentiles(ranging)}")
    print(f"sweep of 4 sonars        : {percentiles(sweep)}")
    print(f"exact footprint clearance: {percentiles(clearance)}")
    print(f"control period (1 s)     : {percentiles(period)}")
    print(f"  same, CPU time (thread): {percentiles(cpu)}  (less disturbed by a busy machine)")
    # The PIC fires ~15 rangings a second, but a ranging's cone query runs only when RANGE_i is read
    # (sim_hw.sonar.Ranging): at the daemon's 1 s period that is the 4 latest, once a second.
    per_s = statistics.median(physics) + 4 * statistics.median(ranging)
    print(f"with the 4 rangings a 1 s cycle reads (of ~15 fired): {per_s * 1e6:.0f} µs per simulated second")
    print(f"collision latched: {world.collided}")


if __name__ == "__main__":
    main()
