"""benchmarks/corner_error.py: the corner displacement it reports is the geometry's, read from real telemetry lines."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.benchmark_module import load_benchmark

FOOTPRINT = {"length": 1.1, "width": 0.65, "axle_to_back": 0.3}


def _write(path: Path, pose: list[float], truth: list[float]) -> None:
    start = {"type": "start", "footprint": FOOTPRINT}
    cov = [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-4]]
    cycle = {"type": "cycle", "k": 0, "pose": pose, "truth": truth, "cov": cov}
    path.write_text(json.dumps(start) + "\n" + json.dumps(cycle) + "\n")


def test_a_shift_moves_every_corner_by_the_shift(tmp_path: Path) -> None:
    bench = load_benchmark("corner_error")
    _write(tmp_path / "door090-x-seed1.jsonl", [1.03, 2.04, 0.7], [1.0, 2.0, 0.7])
    (err, own), = bench.read(tmp_path)["doors"]
    assert err == pytest.approx(0.05)
    assert own == pytest.approx(0.01 + math.hypot(0.8, 0.325) * 0.01)


def test_a_heading_error_moves_the_front_corners_most(tmp_path: Path) -> None:
    bench = load_benchmark("corner_error")
    _write(tmp_path / "drift-a-seed1.jsonl", [0.0, 0.0, 0.1], [0.0, 0.0, 0.0])
    (err, _), = bench.read(tmp_path)["drift"]
    reach = math.hypot(0.8, 0.325)  # the front corner, 0.8 m ahead of the axle
    assert err == pytest.approx(2 * reach * math.sin(0.05))
    corners = bench.corners_of(FOOTPRINT)
    assert np.allclose(bench.placed(np.array([0.0, 0.0, math.pi / 2]), corners)[0], [-0.325, 0.8])


def test_the_map_clearances_are_the_footprints_to_the_named_map(tmp_path: Path) -> None:
    # the chair facing east with its back 0.2 m from the west wall (x = -4): the truth 4 cm nearer
    # than the estimate, so the estimate over-states the clearance by 4 cm
    bench = load_benchmark("corner_error")
    root = Path(__file__).resolve().parents[1]
    start = {"type": "start", "footprint": FOOTPRINT, "map": str(root / "config" / "maps" / "two-rooms-085.toml")}
    cycles = [{"type": "cycle", "k": 0, "pose": [-3.5, 0.0, 0.0], "truth": [-3.54, 0.0, 0.0], "cov": None},
              {"type": "cycle", "k": 1, "pose": [-2.0, 0.0, 0.0], "truth": [-2.0, 0.0, 0.0]}]
    (tmp_path / "door085-x-seed1.jsonl").write_text("\n".join(json.dumps(r) for r in [start, *cycles]) + "\n")
    rows = bench.map_clearances(tmp_path)["doors"]
    assert rows.shape == (2, 2)
    assert rows[0] == pytest.approx([0.16, 0.20])  # back edge 0.3 m behind the axle
    jamb = math.hypot(1.2, 0.425 - 0.325)  # front-left corner at x = -1.2 to the door's jamb (0, 0.425)
    assert rows[1] == pytest.approx([jamb, jamb])


def test_the_heading_errors_are_wrapped_and_paired_with_their_sd(tmp_path: Path) -> None:
    bench = load_benchmark("corner_error")
    start = {"type": "start", "footprint": FOOTPRINT}
    sd = 0.02
    cov = [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, sd * sd]]
    # turning at 0.5 rad/s (the odometry's heading over the next second), the truth taken 100 ms late
    cycles = [{"type": "cycle", "k": 0, "t": 0.0, "pose": [0.0, 0.0, math.pi - 0.05], "truth": [0.0, 0.0, -math.pi + 0.1],
               "cov": cov, "odom": [0.0, 0.0, 3.0], "latency_ms": 100.0},
              {"type": "cycle", "k": 1, "t": 1.0, "pose": [0.0, 0.0, 0.0], "truth": [0.0, 0.0, 0.01], "cov": cov,
               "odom": [0.0, 0.0, 3.5 - 2 * math.pi]}]
    (tmp_path / "paper-x-seed1.jsonl").write_text("\n".join(json.dumps(r) for r in [start, *cycles]) + "\n")
    (run,) = bench.heading_errors(tmp_path)["paper"]
    assert run[:, 0] == pytest.approx([0.15, 0.01])  # across the +-pi seam: 0.15 rad, not 2 pi - 0.15
    assert run[:, 1] == pytest.approx([sd, sd])
    # the truth 0.05 rad further round than at the poll: 0.10 rad off there; the last cycle has no rate
    assert run[:, 2] == pytest.approx([0.10, 0.01])
