"""Benchmark one cycle of the navigation core: both controllers, the hysteresis switch, EKF predict + 4 sonar rows.

Run: .venv/bin/python benchmarks/bench_core.py [--cycles N]
Prints p50 / p99 / max in milliseconds for a 4-wall room and for a ~50-segment
map, plus the share of each stage. Target: p99 < 0.25 ms.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import time
from pathlib import Path

import numpy as np

from wheelchaird.chairconfig import load_chair
from wheelchaird.controllers import AvoidController, SeekController, goal_polar
from wheelchaird.localisation.ekf import Ekf, EkfParams
from wheelchaird.mapfile import MapModel
from wheelchaird.switch import HysteresisSwitch

ROOT = Path(__file__).resolve().parent.parent


def _room(n_boxes: int) -> MapModel:
    walls = [((0.0, 0.0), (6.0, 0.0)), ((6.0, 0.0), (6.0, 4.0)), ((6.0, 4.0), (0.0, 4.0)), ((0.0, 4.0), (0.0, 0.0))]
    rng = np.random.default_rng(0)
    polys = []
    for k in range(n_boxes):  # furniture in the corners behind the benchmark pose, out of the beams
        x0 = 0.2 + 1.6 * rng.random()
        y0 = 3.3 if k % 2 else 0.2
        polys.append({"name": f"box{k}", "points": [(x0, y0), (x0 + 0.3, y0), (x0 + 0.3, y0 + 0.4), (x0, y0 + 0.4)]})
    return MapModel(walls=walls, polygons=polys)


def bench(chair_map: MapModel, cycles: int) -> dict[str, list[float]]:
    chair = load_chair(ROOT / "config" / "chair.toml")
    avoid = AvoidController.from_config()
    seek = SeekController.from_config(goal_tolerance_m=0.25)
    switch = HysteresisSwitch(0.45, 0.55)
    ekf = Ekf(EkfParams(gate_probability=0.9999), chair, chair_map)
    pose0 = (3.0, 2.0, 0.0)
    ekf.reset(pose0)
    probe = ekf.associate()
    ranges = [r1 if status == "used" else None for status, _, _, r1 in probe]
    goal = (5.0, 3.0)
    rng = np.random.default_rng(1)
    noise = rng.normal(0.0, 0.01, size=(cycles, len(ranges)))
    times: dict[str, list[float]] = {"total": [], "total_cpu": [], "controllers+switch": [], "predict": [], "update": []}
    used = 0
    for k in range(cycles):
        if k % 50 == 0:
            ekf.reset(pose0)  # stay where four rows are visible
        z = [None if r is None else r + noise[k, i] for i, r in enumerate(ranges)]
        c0 = time.thread_time_ns()
        t0 = time.perf_counter()
        mode = switch.update(z[:3])
        d, phi = goal_polar(tuple(ekf.pose), goal)
        cmd_seek = seek.command(d, phi)
        cmd_avoid = avoid.command(z[0], z[1], z[2])
        cmd = cmd_seek if mode == "seek" else cmd_avoid
        t1 = time.perf_counter()
        ekf.predict(0.0, 0.0, 1.0)
        t2 = time.perf_counter()
        rep = ekf.update_ranges(z)
        t3 = time.perf_counter()
        c3 = time.thread_time_ns()
        used += len(rep.used)
        times["total_cpu"].append((c3 - c0) * 1e-6)
        assert math.isfinite(cmd[0])
        times["total"].append((t3 - t0) * 1e3)
        times["controllers+switch"].append((t1 - t0) * 1e3)
        times["predict"].append((t2 - t1) * 1e3)
        times["update"].append((t3 - t2) * 1e3)
    times["rows_per_cycle"] = [used / cycles]
    return times


def _pct(xs: list[float], p: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(p / 100.0 * len(s)))]


TARGET_P99_MS = 0.25


def target_verdict(p99_ms: float, target_ms: float = TARGET_P99_MS) -> str:
    """The target beside the figure, and whether it was met: a missed target says so."""
    if p99_ms < target_ms:
        return f"target total p99 < {target_ms:g} ms: met ({p99_ms:.4f} ms)"
    return f"target total p99 < {target_ms:g} ms: MISSED ({p99_ms:.4f} ms, {p99_ms / target_ms:.1f} x the target)"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=20000)
    args = ap.parse_args()
    load1, _, _ = os.getloadavg()
    print(f"{os.cpu_count()} CPUs, load average {load1:.2f} (p99 is sensitive to other work on the machine)")
    for label, m in (("room, 4 segments", _room(0)), ("room + 12 boxes, 52 segments", _room(12))):
        bench(m, 500)  # warm-up
        t = bench(m, args.cycles)
        print(f"{label}: {len(m.segments())} segments, {t['rows_per_cycle'][0]:.2f} sonar rows used per cycle")
        for stage in ("total", "total_cpu", "controllers+switch", "predict", "update"):
            xs = t[stage]
            print(
                f"  {stage:<20} p50 {statistics.median(xs):.4f} ms  p99 {_pct(xs, 99):.4f} ms  max {max(xs):.3f} ms"
            )
        print(f"  {target_verdict(_pct(t['total'], 99))}")
    print("total = wall time; total_cpu = this thread's CPU time (immune to preemption by other processes)")


if __name__ == "__main__":
    main()
