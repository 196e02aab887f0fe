"""Aggregates, report files and the comparison of two reports."""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import pytest

from wheelchaird.evaluate.cli import main
from wheelchaird.evaluate.metrics import RunMetrics
from wheelchaird.evaluate.report import (
    aggregate,
    bar_failures,
    build_report,
    compare_reports,
    format_side_by_side,
    format_table,
    load_report,
    report_label,
    write_report,
)


def run(scenario: str, seed: int, **figures: object) -> RunMetrics:
    base = RunMetrics(
        scenario=scenario, seed=seed, telemetry=f"{scenario}-{seed}.jsonl", result="arrived", reason="",
        cycles=100, sim_time_s=100.0, time_to_goal_s=100.0, path_source="truth", path_length_m=10.0,
        shortest_path_m=9.0, path_length_ratio=10.0 / 9.0, goal_miss_m=0.1, min_clearance_m=0.3, collisions=0,
        ekf_rmse_m=0.05, ekf_final_error_m=0.06, odom_rmse_m=0.2, odom_final_error_m=0.4, mean_nees=3.0,
        compute_ms_p99=0.2, latency_ms_p50=40.0,
    )
    return replace(base, **figures)  # type: ignore[arg-type]


def test_aggregate_success_medians_and_worst_cases() -> None:
    runs = [
        run("door", 1, time_to_goal_s=100.0, min_clearance_m=0.30, mean_nees=2.9),
        run("door", 2, time_to_goal_s=120.0, min_clearance_m=0.10, mean_nees=9.0),
        run("door", 3, result="timeout", time_to_goal_s=None, min_clearance_m=0.20, mean_nees=0.5, path_length_ratio=1.0,
            goal_miss_m=2.5),
    ]
    agg = aggregate(runs)
    assert agg["runs"] == 3 and agg["arrived"] == 2
    assert agg["success_rate"] == pytest.approx(2 / 3)
    assert agg["median_time_to_goal_s"] == pytest.approx(110.0)  # over the runs that arrived
    assert agg["median_path_length_ratio"] == pytest.approx(10.0 / 9.0)  # the cut-short run's 1.0 left out
    assert agg["worst_goal_miss_m"] == pytest.approx(0.1)  # the timeout's own miss is its failure, not a miss
    assert agg["worst_time_to_goal_s"] == 120.0 and agg["worst_time_to_goal_s_seed"] == 2
    assert agg["worst_min_clearance_m"] == 0.10 and agg["worst_min_clearance_m_seed"] == 2
    # NEES is worst furthest from 3 in ratio: 0.5 (3/6) is worse than 9 (3 x 3).
    assert agg["worst_mean_nees"] == 0.5 and agg["median_mean_nees"] == 2.9
    assert agg["results"] == {"arrived": 2, "timeout": 1}


def test_report_files_hold_every_run_and_aggregate(tmp_path: Path) -> None:
    runs = [run("a", 1), run("a", 2, shortest_path_m=float("inf"), path_length_ratio=None), run("b", 1, result="collision", collisions=1)]
    report = build_report(runs, seeds=2)
    json_path, csv_path = write_report(report, tmp_path / "out")
    data = json.loads(json_path.read_text())  # strict JSON: the infinity became null
    assert data["runs"][1]["shortest_path_m"] is None
    assert data["scenarios"]["b"]["success_rate"] == 0.0
    rows = list(csv.DictReader(csv_path.open()))
    assert [r["kind"] for r in rows].count("run") == 3
    assert {(r["kind"], r["scenario"]) for r in rows if r["kind"] != "run"} == {
        ("median", "a"), ("worst", "a"), ("median", "b"), ("worst", "b")
    }
    assert load_report(json_path)["seeds"] == 2
    table = format_table(report, runs=True)
    assert "collision" in table and "50%" not in table and "100%" in table


def test_compare_says_what_got_better_and_worse(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = build_report([run("door", 1, time_to_goal_s=200.0, min_clearance_m=0.30), run("gone", 1)])
    b = build_report([run("door", 1, time_to_goal_s=150.0, min_clearance_m=0.10), run("new", 1)])
    comps = {c.scenario: c for c in compare_reports(a, b)}
    door = comps["door"]
    assert [c.figure for c in door.by_verdict("better")] == ["median_time_to_goal_s", "worst_time_to_goal_s"]
    assert {c.figure for c in door.by_verdict("worse")} == {"median_min_clearance_m", "worst_min_clearance_m"}
    assert comps["gone"].status == "only_a" and comps["new"].status == "only_b"
    for name, report in (("A", a), ("B", b)):
        write_report(report, tmp_path / name)
    assert main(["compare", str(tmp_path / "A" / "report.json"), str(tmp_path / "B" / "report.json")]) == 0
    out = capsys.readouterr().out
    assert "better median_time_to_goal_s: 200.000 -> 150.000 (-25.0%)" in out
    assert "worse  median_min_clearance_m" in out
    assert "gone: only in" in out
    args = ["compare", str(tmp_path / "A" / "report.json"), str(tmp_path / "B" / "report.json"), "--strict"]
    assert main(args) == 1  # clearance got worse: a CI gate fails
    assert main([args[0], args[1], args[1], "--strict"]) == 0  # a report against itself: nothing worse


def test_compare_refuses_a_file_that_is_not_a_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "report.json"
    bad.write_text('{"hello": 1}')
    assert main(["compare", str(bad), str(bad)]) == 2
    assert "not a wheelchair-eval report" in capsys.readouterr().err


def test_issue_11_bar_counts_false_arrivals_and_the_ratio_to_odometry() -> None:
    good = [run("room", s, goal_miss_m=0.2, ekf_final_error_m=0.1, odom_final_error_m=1.0, final_error_ratio=0.1)
            for s in range(1, 21)]
    agg = aggregate(good)
    assert agg["false_arrivals"] == 0 and agg["ratio_ok"] == 20 and agg["ratio_ok_share"] == 1.0
    assert bar_failures(agg) == []
    # one false arrival (0.31 m from the goal in truth) is enough to miss the bar
    false = aggregate([*good[:19], replace(good[19], goal_miss_m=0.31)])
    assert false["false_arrivals"] == 1 and bar_failures(false) == ["1 false arrival(s)"]
    # 2 of 20 not arrived (a timeout's miss is not a false arrival) and 2 of 20 worse than 0.3 x odometry
    worse = [*good[:18], replace(good[18], result="timeout", goal_miss_m=3.0, final_error_ratio=0.8),
             replace(good[19], result="fault", final_error_ratio=None)]
    agg = aggregate(worse)
    assert agg["false_arrivals"] == 0 and agg["ratio_ok"] == 18
    assert bar_failures(agg) == ["18 of 20 arrived", "final error <= 0.3 x odometry's in 18 of 20"]
    assert bar_failures(aggregate([*good[:19], replace(good[19], collisions=1)])) == ["1 collision(s)"]


def test_compare_shows_two_methods_side_by_side(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ekf = build_report([run("hall", 1, result="fault", final_error_ratio=0.9, ekf_max_error_m=3.2),
                        run("hall", 2, goal_miss_m=1.6, final_error_ratio=0.5, ekf_max_error_m=1.7)], method="ekf")
    pf = build_report([run("hall", 1, final_error_ratio=0.1, ekf_max_error_m=0.2),
                       run("hall", 2, final_error_ratio=0.2, ekf_max_error_m=0.28)], method="pf", perturb_sonar=0.3)
    text = format_side_by_side(ekf, pf, report_label(ekf, "A"), report_label(pf, "B"))
    assert text.splitlines()[0] == "side by side: ekf | pf, sonar +0.3"
    hall = next(line for line in text.splitlines() if line.startswith("hall"))
    assert "1/2 | 2/2" in hall and "1 | 0" in hall and "0% | 100%" in hall and "3.20 | 0.28" in hall
    assert "ekf: misses issue 11's bar: 1 false arrival(s); 1 of 2 arrived" in text
    assert "pf, sonar +0.3: meets issue 11's bar" in text
    for name, report in (("ekf", ekf), ("pf", pf)):
        write_report(report, tmp_path / name)
    assert main(["compare", str(tmp_path / "ekf" / "report.json"), str(tmp_path / "pf" / "report.json")]) == 0
    out = capsys.readouterr().out
    assert "side by side: ekf | pf, sonar +0.3" in out and "better false_arrivals: 1.000 -> 0.000" in out
