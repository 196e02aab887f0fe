"""Metrics on hand-made telemetry whose answers are known."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from wheelchaird.evaluate.metrics import mean_nees, metrics_from_file, wrap_angle
from tests.evaluate.handmade import room_walls, straight, write_map, write_scenario, write_telemetry


def test_straight_path_in_free_space_has_ratio_one(tmp_path: Path, big_room: Path) -> None:
    truth = straight(-5.0, 0.0, 5.0, 0.0, 41)
    path = write_telemetry(tmp_path / "run.jsonl", truth, scenario=str(big_room))
    m = metrics_from_file(path)
    assert m.result == "arrived"
    assert m.path_source == "truth"
    assert m.path_length_m == pytest.approx(10.0)
    assert m.shortest_path_m == pytest.approx(10.0, abs=0.05)
    assert m.path_length_ratio == pytest.approx(1.0, abs=0.005)
    assert m.collisions == 0
    assert m.min_clearance_m == pytest.approx(10.0 - 5.8)  # the nose, 0.8 m ahead of x = 5, to the wall at 10
    assert m.time_to_goal_s == pytest.approx(40.0)
    assert m.goal_miss_m == pytest.approx(0.0)  # the hand-made goal is the last true point
    assert m.ekf_rmse_m == 0.0 and m.odom_final_error_m == 0.0


def test_detour_has_ratio_above_one(tmp_path: Path, big_room: Path) -> None:
    out = straight(-5.0, 0.0, 0.0, 3.0, 30)
    back = straight(0.0, 3.0, 5.0, 0.0, 30)
    truth = np.vstack([out, back[1:]])
    m = metrics_from_file(write_telemetry(tmp_path / "run.jsonl", truth, scenario=str(big_room)))
    assert m.path_length_ratio == pytest.approx(2 * math.hypot(5.0, 3.0) / 10.0, rel=0.01)


def test_touching_a_wall_is_clearance_zero_and_a_collision(tmp_path: Path) -> None:
    write_map(tmp_path / "box.toml", room_walls(-2, -2, 2, 2))
    scenario = write_scenario(tmp_path / "s.toml", "box.toml", (0.0, 0.0, 0.0), (1.2, 0.0))
    # Driving +x until the front (0.8 m ahead of the axle) meets the wall at x = 2.
    truth = straight(0.0, 0.0, 1.2, 0.0, 13)
    m = metrics_from_file(write_telemetry(tmp_path / "run.jsonl", truth, scenario=str(scenario), result="timeout"))
    assert m.min_clearance_m == pytest.approx(0.0, abs=1e-9)
    assert m.collisions == 1
    # One cycle short of the wall: 10 cm clear, no collision.
    m2 = metrics_from_file(write_telemetry(tmp_path / "run2.jsonl", truth[:-1], scenario=str(scenario)))
    assert m2.min_clearance_m == pytest.approx(0.1)
    assert m2.collisions == 0


def test_contact_between_samples_is_found(tmp_path: Path) -> None:
    # A 2 cm post the chair passes over between two recorded poses 2 m apart.
    write_map(tmp_path / "m.toml", room_walls(-10, -10, 10, 10) + [[[0.0, -0.01], [0.0, 0.01]]])
    scenario = write_scenario(tmp_path / "s.toml", "m.toml", (-2.0, 0.0, 0.0), (2.0, 0.0))
    truth = np.array([[-2.0, 0.0, 0.0], [0.0 - 1.5, 0.0, 0.0], [1.5, 0.0, 0.0]])
    m = metrics_from_file(write_telemetry(tmp_path / "run.jsonl", truth, scenario=str(scenario)))
    assert m.min_clearance_m == 0.0
    assert m.collisions == 1


def test_collision_result_counts_even_without_contact(tmp_path: Path, big_room: Path) -> None:
    truth = straight(-5.0, 0.0, -4.0, 0.0, 5)
    m = metrics_from_file(write_telemetry(tmp_path / "run.jsonl", truth, scenario=str(big_room), result="collision"))
    assert m.result == "collision" and m.collisions == 1 and m.time_to_goal_s is None


def test_rmse_and_final_error_of_known_offsets(tmp_path: Path, big_room: Path) -> None:
    truth = straight(-5.0, 0.0, 5.0, 0.0, 21)
    pose = truth + np.array([0.3, 0.4, 0.0])  # 0.5 m off, all the way
    odom = truth.copy()
    odom[:, 0] += np.linspace(0.0, 1.0, 21)  # drifting to 1 m at the end
    m = metrics_from_file(write_telemetry(tmp_path / "run.jsonl", truth, pose=pose, odom=odom, scenario=str(big_room)))
    assert m.ekf_rmse_m == pytest.approx(0.5)
    assert m.ekf_final_error_m == pytest.approx(0.5)
    assert m.goal_miss_m == pytest.approx(0.0)  # measured from the truth, not from the offset EKF
    assert m.odom_rmse_m == pytest.approx(math.sqrt(np.mean(np.linspace(0.0, 1.0, 21) ** 2)))
    assert m.odom_final_error_m == pytest.approx(1.0)
    assert m.final_error_ratio == pytest.approx(0.5)  # 0.5 m against odometry's 1 m
    assert m.ekf_max_error_m == pytest.approx(0.5)


def test_the_max_error_is_the_worst_cycle_not_the_last(tmp_path: Path, big_room: Path) -> None:
    truth = straight(-5.0, 0.0, 5.0, 0.0, 21)
    pose = truth.copy()
    pose[10, 1] += 1.2  # one cycle 1.2 m off, back on track after
    m = metrics_from_file(write_telemetry(tmp_path / "run.jsonl", truth, pose=pose, odom=truth, scenario=str(big_room)))
    assert m.ekf_max_error_m == pytest.approx(1.2) and m.ekf_final_error_m == pytest.approx(0.0)
    assert m.final_error_ratio is None  # odometry ended exact: no ratio to divide by


def test_nees_of_a_known_covariance_with_the_heading_wrapped() -> None:
    n = 10
    truth = np.zeros((n, 3))
    truth[:, 2] = math.pi - 0.01
    pose = truth.copy()
    pose[:, 0] += 0.2  # 2 sigma in x
    pose[:, 2] = -math.pi + 0.01  # 0.02 rad off across the wrap, 1 sigma
    cov = np.tile(np.diag([0.1**2, 0.5**2, 0.02**2]), (n, 1, 1))
    assert mean_nees(pose, cov, truth) == pytest.approx(4.0 + 1.0)
    # A covariance that is not positive definite gives no NEES rather than a wrong one.
    assert mean_nees(pose, np.zeros((n, 3, 3)), truth) is None


def test_wrap_angle_range() -> None:
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-3.0) == pytest.approx(-3.0)


def test_without_truth_the_ekf_path_is_used_and_truth_metrics_are_missing(tmp_path: Path, big_room: Path) -> None:
    truth = straight(-5.0, 0.0, 5.0, 0.0, 11)
    m = metrics_from_file(write_telemetry(tmp_path / "run.jsonl", truth, scenario=str(big_room), with_truth=False))
    assert m.path_source == "ekf"
    assert m.path_length_m == pytest.approx(10.0)
    assert m.min_clearance_m is None and m.ekf_rmse_m is None and m.mean_nees is None
    assert "no truth" in m.note


def test_a_run_without_end_line_is_incomplete(tmp_path: Path, big_room: Path) -> None:
    truth = straight(-5.0, 0.0, 0.0, 0.0, 6)
    m = metrics_from_file(write_telemetry(tmp_path / "run.jsonl", truth, scenario=str(big_room), result=None))
    assert m.result == "incomplete" and m.time_to_goal_s is None and m.sim_time_s == 5.0


def test_bad_telemetry_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.jsonl"
    path.write_text('{"type": "start", "version": 1, "period": 1.0}\n')
    with pytest.raises(ValueError, match="bad.jsonl.*footprint"):
        metrics_from_file(path)


def test_metrics_command_prints_the_table_and_json(tmp_path: Path, big_room: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from wheelchaird.evaluate.cli import main

    path = write_telemetry(tmp_path / "run.jsonl", straight(-5.0, 0.0, 5.0, 0.0, 11), scenario=str(big_room))
    assert main(["metrics", str(path)]) == 0
    out = capsys.readouterr().out
    assert "arrived" in out and "10.00" in out  # the result and the length, in the per-run table
    assert main(["metrics", "--json", str(path)]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["path_length_m"] == pytest.approx(10.0) and rows[0]["result"] == "arrived"
    assert main(["metrics", str(tmp_path / "nowhere.jsonl")]) == 2
    assert "nowhere.jsonl" in capsys.readouterr().err
