"""The drift family driven for real with the default localisation method: issue 11's criteria.

Short (CI): the first scenario of each map with one held-out seed (101; the particle filter was tuned
on seeds 1..10): no collision and no false arrival (an `arrived` more than 0.30 m from the goal in
truth). A stop (fault, timeout) is safe and allowed here; the slow test holds the whole bar.

Slow (`pytest -m slow`): the whole family, seeds 101..120 (20 a scenario, as docs/results.md
reports): every arrival within 0.30 m, at least 95 % arrive, the final error at most 0.3 x
odometry's in at least 95 % of the runs, no collision (`report.bar_failures`).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from wheelchaird.evaluate.report import FALSE_ARRIVAL_M, aggregate, bar_failures
from wheelchaird.evaluate.runner import plan_jobs, run_jobs

ROOT = Path(__file__).resolve().parents[2]
DRIFT = ROOT / "config" / "scenarios" / "drift"
HELD_OUT = 101  # the first seed nobody tuned on (the particle filter's tuning seeds were 1..10)


def test_short_drift_runs_neither_collide_nor_arrive_falsely(tmp_path: Path) -> None:
    scenarios = [DRIFT / f"drift-{name}-a.toml" for name in ("room", "corridor", "hall")]
    runs = run_jobs(plan_jobs(scenarios, seeds=1, out_dir=tmp_path, first_seed=HELD_OUT), workers=1)
    for m in runs:
        assert m.result != "error", m.reason
        assert m.collisions == 0, f"{m.scenario} seed {m.seed}: collided ({m.reason})"
        if m.result == "arrived":
            assert m.goal_miss_m is not None and m.goal_miss_m <= FALSE_ARRIVAL_M, (
                f"{m.scenario} seed {m.seed}: arrived {m.goal_miss_m:.2f} m from the goal in truth"
            )


@pytest.mark.slow
def test_the_drift_family_meets_issue_11s_bar(tmp_path: Path) -> None:
    scenarios = sorted(DRIFT.glob("*.toml"))
    runs = run_jobs(plan_jobs(scenarios, seeds=20, out_dir=tmp_path, first_seed=HELD_OUT), workers=2)
    assert not [m for m in runs if m.result == "error"]
    failures = bar_failures(aggregate(runs))
    by_scenario = {}
    for m in runs:
        by_scenario.setdefault(m.scenario, []).append(m)
    detail = {name: bar_failures(aggregate(group)) for name, group in by_scenario.items()}
    assert not failures, (failures, {k: v for k, v in detail.items() if v})
