"""How far off the estimate places the chair's corners and heading, and how near the map that is: the map-wall margin's gap.

    .venv/bin/wheelchair-eval run config/scenarios/doors/*.toml config/scenarios/drift/*.toml \
        config/scenarios/paper-*.toml --first-seed 5000 --seeds 5 --out /tmp/ev   # docs/safety.md's 155 runs
    .venv/bin/python benchmarks/corner_error.py /tmp/ev/telemetry [--margin M]

The governor checks the chair's blind sides and corners against the map's
walls placed by the estimate, widened by a fixed margin
(`governor.lateral_margin_m`, 5 cm). Where the estimate puts a corner
further from its true place than that margin, the map's walls alone do not
keep that corner clear: the live beams and the remembered echoes must.
This reads evaluation telemetry (each cycle's `pose`, `cov` and the
emulator's `truth`), and prints, per scenario family (the file name before
`-seed`, grouped as doors / drift / paper / other), the distribution of the
worst corner's displacement (estimated corner to true corner, in metres),
the share of cycles over the margin, and that displacement over the
estimate's own figure sd_xy + reach * sd_theta (how far the covariance
under-states the error).

Then where it matters: the cycles in which the true footprint is within
`--near` (10 cm) of a mapped surface (the map's walls and known furniture,
as the map file the run names), and among them those in which the estimate
over-states that clearance by more than the margin (the footprint placed by
the estimate is farther from the map than the true one by more than 5 cm):
there a motion the map-wall check passes can bring the true footprint into
that surface unless a beam or a remembered echo holds it.

Last, the heading alone: the cycles whose heading error exceeds `--heading`
(0.1 rad) and 3 of the estimate's own heading SDs (a sure estimate that is
wrong, the blind corners' worst case), and in how many runs. The record's
`truth` is taken when the cycle is recorded, about `latency_ms` after the
boards were read, while the estimate is of the instant they were read: in a
fast turn that alone is up to 0.05 rad. So the table counts them twice:
as recorded, and with the truth's heading taken back by the turn rate
(the odometry's, over the next cycle) times the latency. Figures to read,
not asserts.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from wheelchaird.evaluate.geometry import Box, Scene, footprint_clearance
from wheelchaird.evaluate.scene import scene_from_files
from wheelchaird.governor import Footprint, GovernorSettings


def corners_of(footprint: dict) -> np.ndarray:
    """The four corners (x forward, y left) of a telemetry start record's footprint, axle frame."""
    return Footprint(float(footprint["length"]), float(footprint["width"]), float(footprint["axle_to_back"])).corners()


def placed(pose: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """The corners in the world frame for a pose (x, y, theta)."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return pose[:2] + corners @ np.array([[c, s], [-s, c]])


def family(name: str) -> str:
    stem = name.split("-seed")[0]
    for prefix, label in (("door", "doors"), ("drift", "drift"), ("paper", "paper")):
        if stem.startswith(prefix):
            return label
    return "other"


def read(folder: Path) -> dict[str, list[tuple[float, float]]]:
    """Per family: (worst corner displacement, sd_xy + reach * sd_theta) of every cycle with a truth."""
    out: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for path in sorted(folder.glob("*.jsonl")):
        corners = None
        with path.open() as fh:
            for line in fh:
                rec = json.loads(line)
                if rec.get("type") == "start":
                    corners = corners_of(rec["footprint"])
                    reach = float(np.hypot(corners[:, 0], corners[:, 1]).max())
                if rec.get("type") != "cycle" or "truth" not in rec or corners is None or rec.get("cov") is None:
                    continue
                pose, truth, cov = np.array(rec["pose"]), np.array(rec["truth"]), np.array(rec["cov"])
                if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(cov))):
                    continue
                err = float(np.linalg.norm(placed(pose, corners) - placed(truth, corners), axis=1).max())
                own = math.sqrt(max(cov[0][0], cov[1][1], 0.0)) + reach * math.sqrt(max(cov[2][2], 0.0))
                out[family(path.name)].append((err, own))
    return out


def heading_errors(folder: Path) -> dict[str, list[np.ndarray]]:
    """Per family, one array per run: (|heading error| as recorded, the estimate's heading SD,
    |heading error| with the truth taken back to the poll: its heading less the turn rate times
    `latency_ms`) of each cycle. The turn rate is the odometry's over the next cycle (0 for the last)."""
    out: dict[str, list[np.ndarray]] = defaultdict(list)
    for path in sorted(folder.glob("*.jsonl")):
        cycles = []
        with path.open() as fh:
            for line in fh:
                rec = json.loads(line)
                if rec.get("type") == "cycle":
                    cycles.append(rec)
        rows = []
        for i, rec in enumerate(cycles):
            if "truth" not in rec or rec.get("cov") is None or rec.get("pose") is None:
                continue
            pose, cov = rec["pose"], rec["cov"]
            if not (all(math.isfinite(v) for v in pose) and math.isfinite(cov[2][2])):
                continue
            rate = 0.0
            nxt = cycles[i + 1] if i + 1 < len(cycles) else None
            if nxt is not None and rec.get("odom") and nxt.get("odom") and nxt["t"] > rec["t"]:
                rate = math.remainder(nxt["odom"][2] - rec["odom"][2], math.tau) / (nxt["t"] - rec["t"])
            lag = (rec.get("latency_ms") or 0.0) / 1000.0
            error = math.remainder(pose[2] - rec["truth"][2], math.tau)
            rows.append((abs(error), math.sqrt(max(cov[2][2], 0.0)), abs(math.remainder(error + rate * lag, math.tau))))
        if rows:
            out[family(path.name)].append(np.array(rows))
    return out


def map_clearances(folder: Path) -> dict[str, np.ndarray]:
    """Per family: (true, estimated) clearance of the footprint to the mapped surfaces (the map the
    run's start record names: walls and known polygons, no unmapped obstacle), one row a cycle."""
    out: dict[str, list[np.ndarray]] = defaultdict(list)
    scenes: dict[str, Scene] = {}
    for path in sorted(folder.glob("*.jsonl")):
        box, map_path, poses, truths = None, None, [], []
        with path.open() as fh:
            for line in fh:
                rec = json.loads(line)
                if rec.get("type") == "start":
                    fp = rec["footprint"]
                    box = Box.from_footprint(float(fp["length"]), float(fp["width"]), float(fp["axle_to_back"]))
                    map_path = rec.get("map")
                elif rec.get("type") == "cycle" and "truth" in rec and rec.get("pose") is not None:
                    pose = np.array(rec["pose"], dtype=float)
                    if np.all(np.isfinite(pose)):
                        poses.append(pose)
                        truths.append(np.array(rec["truth"], dtype=float))
        if box is None or not map_path or not poses or not Path(map_path).is_file():
            continue
        if map_path not in scenes:
            whole = scene_from_files(map_path=map_path)
            scenes[map_path] = Scene(walls=whole.walls, polygons=whole.polygons)
        scene = scenes[map_path]
        true = footprint_clearance(scene, box, np.array(truths))
        est = footprint_clearance(scene, box, np.array(poses))
        out[family(path.name)].append(np.column_stack([true, est]))
    return {name: np.concatenate(rows) for name, rows in out.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("telemetry", type=Path, help="a folder of telemetry .jsonl files (wheelchair-eval's OUT/telemetry)")
    margin = GovernorSettings().lateral_margin_m
    parser.add_argument("--margin", type=float, default=margin,
                        help=f"the governor's map-wall margin, m (default its lateral_margin_m, {margin})")
    parser.add_argument("--heading", type=float, default=0.10,
                        help="heading error (rad) above which a cycle counts, if also above 3 SDs (default 0.10)")
    parser.add_argument("--near", type=float, default=0.10,
                        help="true clearance to the map (m) under which a cycle counts as near it (default 0.10)")
    args = parser.parse_args()
    data = read(args.telemetry)
    if not data:
        raise SystemExit(f"corner_error: no cycle with pose, cov and truth in {args.telemetry}")
    print(f"worst corner displacement, estimate to truth (m); margin {args.margin:.3f} m")
    print(f"{'family':8} {'cycles':>7} {'p50':>7} {'p90':>7} {'p99':>7} {'max':>7} {'>margin':>8} {'>2x':>6}  err/own p50  p99")
    for name in sorted(data):
        arr = np.array(data[name])
        err, own = arr[:, 0], arr[:, 1]
        ratio = err / np.maximum(own, 1e-9)
        p = np.percentile(err, [50, 90, 99, 100])
        print(f"{name:8} {len(err):7d} {p[0]:7.3f} {p[1]:7.3f} {p[2]:7.3f} {p[3]:7.3f} {np.mean(err > args.margin):8.1%}"
              f" {np.mean(err > 2 * args.margin):6.1%}  {np.percentile(ratio, 50):11.2f} {np.percentile(ratio, 99):4.2f}")
    near = map_clearances(args.telemetry)
    print(f"\ncycles with the true footprint within {args.near:.2f} m of a mapped surface; of those, the estimate "
          f"farther from the map than the truth by more than the margin")
    print(f"{'family':8} {'cycles':>7} {'near':>6} {'over':>5} {'share':>6}  least true  worst over-statement (m)")
    for name in sorted(near):
        true, est = near[name][:, 0], near[name][:, 1]
        close = true < args.near
        over = close & (est - true > args.margin)
        worst = float((est - true)[close].max()) if close.any() else float("nan")
        print(f"{name:8} {len(true):7d} {int(close.sum()):6d} {int(over.sum()):5d} {over.sum() / max(close.sum(), 1):6.1%}"
              f"  {float(true.min()):10.3f}  {worst:8.3f}")
    headings = heading_errors(args.telemetry)
    print(f"\ncycles whose heading error exceeds {args.heading:.2f} rad and 3 of the estimate's own SDs: as recorded, "
          f"and with the truth taken back to the poll (turn rate x latency)")
    print(f"{'family':8} {'runs':>5} {'cycles':>7} {'over':>5} {'in runs':>8} {'at poll':>8} {'in runs':>8}"
          f"  worst at the poll (rad) at SD")
    for name in sorted(headings):
        runs = headings[name]
        flags = [(run[:, 0] > args.heading) & (run[:, 0] > 3.0 * run[:, 1]) for run in runs]
        polled = [(run[:, 2] > args.heading) & (run[:, 2] > 3.0 * run[:, 1]) for run in runs]
        every = np.concatenate(runs)
        worst = int(np.argmax(every[:, 2]))
        print(f"{name:8} {len(runs):5d} {len(every):7d} {int(sum(f.sum() for f in flags)):5d} {sum(bool(f.any()) for f in flags):8d}"
              f" {int(sum(f.sum() for f in polled)):8d} {sum(bool(f.any()) for f in polled):8d}"
              f"  {every[worst, 2]:.3f} at {every[worst, 1]:.3f}")


if __name__ == "__main__":
    main()
