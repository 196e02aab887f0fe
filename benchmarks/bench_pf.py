"""Benchmark the particle filter: one predict, one update (six rangers), one resample, for several cloud sizes (or, with --cycle-only, a cycle's filter work with the shipped parameters).

Run: .venv/bin/python benchmarks/bench_pf.py [--cycles N] [--repeat N] [--cycle-only]

On the bedroom map and on the paper's Fig. 12 hall (cluttered-hall, 19.5 x
20 m, 65 segments), the filter is driven along a path with the ranges the
emulator's own cone model gives at the true pose (sim_hw.geometry), one
predict and one update a step, the cloud held at a fixed size (min = max
particles) so each size is measured as such. Printed: p50 / p99 / max of
predict, of an update without a resample, of a resample, and of the whole
update as the cycle sees it (resample included when the cloud asked for
one), in ms of wall time, and that update in CPU time of the thread (what
it costs when no other process takes the CPU away: the machine is shared); and the map table's build time (no cache) and load time (from
the cache). The issue's target: one update of ~1000-2000 particles by six
rangers at p99 < 10 ms on these 2-core machines.

Then what the daemon's localise stage asks of the filter each cycle, with the
shipped parameters (the cloud KLD-sized between 300 and 2000 particles):
one predict, one update (resample included when due) and the cycle's reads
(confidence, pose and cov twice, suspect, the calibration three times and its
state), along the same path, in thread CPU time; each step's least time over
`--repeat` runs (the runs are the same run, so this takes the other
processes' share out), with some memory traffic between steps as the rest of
the cycle makes. Only the filter's public interface is used, so the file can
time an older tree too (PYTHONPATH=that tree). Figures, not asserts.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from sim_hw.geometry import build_surfaces, cone_echo
from wheelchaird.chairconfig import load_chair
from wheelchaird.localisation.pf import ParticleFilter
from wheelchaird.localisation.pf_settings import PfParams
from wheelchaird.localisation.raytable import BeamGeometry, RayTable
from wheelchaird.mapfile import MapModel, load_map

ROOT = Path(__file__).resolve().parent.parent
MAPS = {"bedroom": ((-6.0, -4.0, 0.0), (0.25, 0.22)), "cluttered-hall": ((-5.0, -5.0, -1.57), (0.25, 0.24))}


def _pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(round(q / 100.0 * (len(s) - 1))))]


def _line(name: str, ms: list[float]) -> str:
    if not ms:
        return f"    {name:22s} (none)"
    return (f"    {name:22s} p50 {statistics.median(ms):7.3f}  p99 {_pct(ms, 99):7.3f}  max {max(ms):7.3f} ms"
            f"  (n={len(ms)})")


def run(building: MapModel, start: tuple[float, float, float], wheels: tuple[float, float], n: int,
        cycles: int, table: RayTable) -> dict[str, list[float]]:
    chair = load_chair(ROOT / "config" / "chair.toml")
    surfaces = build_surfaces([((s[0], s[1]), (s[2], s[3]), "w") for s in building.segments()])
    pf = ParticleFilter(PfParams(min_particles=n, max_particles=n), chair, building, table=table)
    rng = np.random.default_rng(1)
    truth = list(start)
    pf.reset(start, sd_xy_m=0.1, sd_theta_rad=0.05)
    out: dict[str, list[float]] = {"predict": [], "update (no resample)": [], "resample": [], "update as cycled": [],
                                   "update, CPU time": []}
    for k in range(cycles):
        left, right, truth = _step(building, chair, truth, wheels, k)
        sweep = _sweep(surfaces, chair, truth, rng)
        t0 = time.perf_counter()
        pf.predict(left, right, 1.0)
        t1 = time.perf_counter()
        c1 = time.thread_time()
        before = pf._resample
        timing: list[float] = []

        def timed() -> None:
            r0 = time.perf_counter()
            before()
            timing.append(time.perf_counter() - r0)

        pf._resample = timed  # type: ignore[method-assign]
        pf.update(sweep)
        t2 = time.perf_counter()
        out["update, CPU time"].append((time.thread_time() - c1) * 1e3)
        pf._resample = before  # type: ignore[method-assign]
        out["predict"].append((t1 - t0) * 1e3)
        out["update as cycled"].append((t2 - t1) * 1e3)
        if timing:
            out["resample"].append(timing[0] * 1e3)
        else:
            out["update (no resample)"].append((t2 - t1) * 1e3)
    err = math.hypot(pf.pose[0] - truth[0], pf.pose[1] - truth[1])
    out["final error m"] = [err]
    return out


def cycle_costs(building: MapModel, start: tuple[float, float, float], wheels: tuple[float, float], cycles: int,
                repeats: int, table: RayTable) -> tuple[list[float], list[int]]:
    """Each step's least thread CPU time (ms) over `repeats` runs of a cycle's filter work, and the cloud sizes."""
    chair = load_chair(ROOT / "config" / "chair.toml")
    surfaces = build_surfaces([((s[0], s[1]), (s[2], s[3]), "w") for s in building.segments()])
    best: list[float] = []
    counts: list[int] = []
    others = np.ones(300_000)  # the rest of the cycle runs between two localise stages
    for _ in range(repeats):
        pf = ParticleFilter(PfParams(), chair, building, table=table)
        pf.reset(start, sd_xy_m=0.1, sd_theta_rad=0.05)
        rng = np.random.default_rng(1)
        truth = list(start)
        times: list[float] = []
        counts = []
        for k in range(cycles):
            left, right, truth = _step(building, chair, truth, wheels, k)
            sweep = _sweep(surfaces, chair, truth, rng)
            others.sum()
            c0 = time.thread_time()
            pf.predict(left, right, 1.0)
            pf.update(sweep)
            pf.confidence()
            pf.pose, pf.cov, pf.suspect, pf.pose, pf.cov
            pf.calibration, pf.calibration, pf.calibration, getattr(pf, "calibration_state", None)
            times.append((time.thread_time() - c0) * 1e3)
            counts.append(pf.count)
        best = times if not best else [min(a, b) for a, b in zip(best, times)]
    return best, counts


def _step(building: MapModel, chair, truth: list[float], wheels: tuple[float, float],
          k: int) -> tuple[float, float, list[float]]:
    """The path's wheel speeds at step k (a gentle slalom, turning back at walls) and the pose after it."""
    vl, vr = wheels
    turn = 0.05 * math.sin(k / 7.0)
    left, right = vl - turn, vr + turn
    dth = (right - left) / chair.drive.track_m
    ds = 0.5 * (left + right)
    nx = truth[0] + ds * math.cos(truth[2] + dth / 2)
    ny = truth[1] + ds * math.sin(truth[2] + dth / 2)
    if not building.contains_free(nx, ny, 0.6):
        left, right = -0.1, 0.1
        dth = (right - left) / chair.drive.track_m
        nx, ny = truth[0], truth[1]
    return left, right, [nx, ny, truth[2] + dth]


def _sweep(surfaces, chair, truth: list[float], rng: np.random.Generator) -> list[float | None]:
    """The ranges the emulator's cone model gives at the true pose, with 0.03 m of noise."""
    sweep: list[float | None] = []
    c, s = math.cos(truth[2]), math.sin(truth[2])
    for m in chair.sensors:
        echo = cone_echo(surfaces, truth[0] + m.x * c - m.y * s, truth[1] + m.x * s + m.y * c,
                         truth[2] + m.theta, m.half_angle, m.max_range, 0.5, True)
        sweep.append(None if echo is None else echo.range_m + 0.03 * float(rng.standard_normal()))
    return sweep


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=300)
    parser.add_argument("--repeat", type=int, default=3, help="runs of the cycle's work, each step's least time kept")
    parser.add_argument("--cycle-only", action="store_true", help="only the cycle's work with the shipped parameters")
    args = parser.parse_args()
    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    chair = load_chair(ROOT / "config" / "chair.toml")
    for name, (start, wheels) in MAPS.items():
        building = load_map(ROOT / "config" / "maps" / f"{name}.toml")
        polygons = [np.asarray(p.points, dtype=float) for p in building.polygons]
        geometry = BeamGeometry(max(s.half_angle for s in chair.sensors), PfParams().specular_rad,
                                max(s.max_range for s in chair.sensors), PfParams().table_cell_m)
        with tempfile.TemporaryDirectory(prefix="bench-pf-") as cache:
            t0 = time.perf_counter()
            table = RayTable.load_or_build(building.segments(), polygons, geometry, Path(cache))
            t1 = time.perf_counter()
            RayTable.load_or_build(building.segments(), polygons, geometry, Path(cache))
            t2 = time.perf_counter()
        cells = table.nx * table.ny
        print(f"\n{name}: {len(building.segments())} segments, table {table.nx} x {table.ny} cells x 72 bearings "
              f"({table.ranges_mm.nbytes / 1e6:.1f} MB): built in {t1 - t0:.2f} s, loaded from the cache in "
              f"{(t2 - t1) * 1e3:.0f} ms ({cells} cells)")
        per, counts = cycle_costs(building, start, wheels, args.cycles, args.repeat, table)
        print(f"  a cycle's filter work, shipped parameters (cloud median {statistics.median(counts):.0f}, "
              f"max {max(counts)} particles), thread CPU, each step's least of {args.repeat} runs:")
        print(_line("predict+update+reads", per))
        print(f"    {'mean':22s} {statistics.mean(per):7.3f} ms")
        for n in () if args.cycle_only else (300, 1000, 2000):
            res = run(building, start, wheels, n, args.cycles, table)
            print(f"  {n} particles x {len(chair.sensors)} rangers, {args.cycles} steps "
                  f"(final error {res.pop('final error m')[0]:.3f} m):")
            for key, ms in res.items():
                print(_line(key, ms))
    print(f"\nload average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
