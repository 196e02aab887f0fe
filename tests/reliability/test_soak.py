"""The soak, short: one simulated hour of random goals and random faults in lock-step (the full 24 h
is benchmarks/soak.py). No crash, one telemetry record per cycle, every fault answered, no wrong
command, no collision, memory flat."""

from __future__ import annotations

from tests.reliability.soak import soak

RSS_GROWTH_LIMIT_MB = 30.0  # generous: an hour of a leak of one record per cycle would show far more


def test_one_simulated_hour_of_random_goals_and_faults() -> None:
    report = soak(hours=1.0, seed=2)
    print("\n".join(report.lines()))
    assert report.crashed is None, report.crashed
    assert report.cycles == 3600 and report.telemetry_records == report.cycles
    assert report.faults_injected >= 8 and len(report.faults_by_kind) >= 5, report.faults_by_kind
    assert report.faults_detected > 0
    assert report.faults_answered_in_time == report.faults_detected
    assert report.faults_missed == 0
    assert report.holds_without_fault == 0
    assert report.commands_applied > 1000 and report.wrong_commands_applied == 0
    assert report.collisions == 0
    # random goals: the chair drove (arrivals depend on the controller: a chair parked by the governor
    # next to furniture gets a new goal after soak.STUCK_S, see docs/reliability.md)
    assert report.goals >= 3 and report.travelled_m > 20.0, (report.goals, report.travelled_m)
    # goals given up are judged against the reachable ones (every soak goal has 0.9 m of room)
    assert 0 < report.goals_reachable <= report.goals
    assert report.goals_abandoned_reachable <= min(report.goals_abandoned, report.goals_reachable)
    assert f"{report.goals_abandoned_reachable} of {report.goals_reachable} reachable goals" in "\n".join(report.lines())
    assert report.cycle_errors == 0
    assert not report.problems, report.problems
    assert report.rss_mb_end - report.rss_mb_start < RSS_GROWTH_LIMIT_MB
