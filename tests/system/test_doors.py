"""Doors from any approach (issue 13) and a goal with no route (issue 12 item 9), through the whole stack."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.system.harness import MAPS, SCENARIOS, config, cycles, start
from wheelchaird.emulate import EmulatedRun
from wheelchaird.evaluate.runner import Job, run_job
from wheelchaird.telemetry import TelemetryWriter

DOORS = SCENARIOS / "doors"
# Tuned on the 0.9 m door's western starts with seeds 1-3; these are held out (other seeds,
# the 0.85 m door, the eastern starts).
QUICK = [("door085-corner-away-ne", 2001), ("door085-along-partition-s", 2002), ("door090-oblique-ne", 2003)]


def _door_run(tmp_path: Path, name: str, seed: int):
    # with the particle filter, the default estimator (the lead's decision of 07:43); the EKF's
    # door figures are in docs/results.md, not a pass criterion here
    job = Job(DOORS / f"{name}.toml", name, seed, tmp_path / "telemetry" / f"{name}-{seed}.jsonl", method="pf")
    return run_job(job)


def _passes(m) -> bool:
    return (m.result == "arrived" and m.collisions == 0 and m.time_budget_s is not None
            and m.time_to_goal_s is not None and m.time_to_goal_s <= m.time_budget_s)


@pytest.mark.parametrize(("name", "seed"), QUICK, ids=[n for n, _ in QUICK])
def test_a_door_run_passes_the_door_and_arrives_in_time(tmp_path: Path, name: str, seed: int) -> None:
    m = _door_run(tmp_path, name, seed)
    assert m.result == "arrived", (m.result, m.reason)
    assert m.collisions == 0 and m.min_clearance_m is not None and m.min_clearance_m > 0.0
    # the report's time ratio and budget: at most 2.5x the shortest path at full speed + 20 s
    assert m.time_ratio is not None and m.time_budget_s is not None
    assert m.time_to_goal_s is not None and m.time_to_goal_s <= m.time_budget_s, (m.time_to_goal_s, m.time_budget_s)
    # the goal is in the other room: the chair went through the wall x = 0
    end = [json.loads(line) for line in Path(m.telemetry).read_text().splitlines()]
    xs = [r["truth"][0] for r in end if r.get("type") == "cycle"]
    assert xs[0] * xs[-1] < 0.0


@pytest.mark.slow
def test_the_door_family_over_many_seeds(tmp_path: Path) -> None:
    # every door scenario, 10 held-out seeds each (the tuning used seeds 1-3 of the 0.9 m
    # door's western starts): >= 95 % pass the door and arrive in time, none collides
    runs = [_door_run(tmp_path, p.stem, seed) for p in sorted(DOORS.glob("*.toml")) for seed in range(3000, 3010)]
    assert sum(m.collisions for m in runs) == 0
    passed = sum(_passes(m) for m in runs)
    assert passed >= 0.95 * len(runs), [(m.scenario, m.seed, m.result, m.time_to_goal_s) for m in runs if not _passes(m)]


def _across(tmp_path: Path, name: str, map_path: Path, time_limit: float, extra: str = "") -> Path:
    """A scenario from the west room to the east one of a two-room map."""
    scenario = tmp_path / f"{name}.toml"
    scenario.write_text(f"""
name = "{name}"
map = "{map_path}"
start = {{ x = -2.5, y = 0.0, theta = 0.0 }}
goal = {{ x = 2.0, y = 0.0 }}
time_limit = {time_limit}
seed = 5
{extra}""")
    return scenario


def _closed_rooms(tmp_path: Path) -> Path:
    """The two rooms with the door walled up, the goal in the other room."""
    text = (MAPS / "two-rooms.toml").read_text().replace("[[0.0, 0.45], [0.0, 2.0]]", "[[0.0, -0.45], [0.0, 2.0]]")
    closed = tmp_path / "closed.toml"
    closed.write_text(text)
    return _across(tmp_path, "no-route", closed, 3600.0)


def test_a_goal_the_map_cannot_reach_is_refused_and_ends_the_run_stopped(tmp_path: Path) -> None:
    scenario = _closed_rooms(tmp_path)
    out = tmp_path / "no-route.jsonl"
    with TelemetryWriter(out, keep_previous=0) as writer:
        run = EmulatedRun(config(), scenario, fast=True, telemetry=writer)
        try:
            run.begin()
            outcome = run.run()
        finally:
            run.finish()
    # at once, not after an hour of trying
    assert outcome.result == "stopped" and outcome.reason.startswith("no route"), outcome
    assert outcome.t < 5.0
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert lines[-1]["type"] == "end" and lines[-1]["result"] == "stopped"
    assert lines[-1]["reason"].startswith("no route")
    # the same refusal for a goto: the daemon stays as it was
    daemon = run.daemon
    reply = daemon.goto(2.0, 0.0)
    assert not reply["ok"] and reply["error"].startswith("no route")


def test_a_route_the_sonars_find_blocked_is_retried_then_the_chair_stops_with_no_route(tmp_path: Path) -> None:
    # an unmapped cabinet stands in the door: the map's route goes through, the sonars hear it
    scenario = _across(tmp_path, "blocked-door", MAPS / "two-rooms.toml", 600.0, """[[unmapped]]
name = "cabinet"
polygon = [[0.05, -0.6], [0.6, -0.6], [0.6, 0.6], [0.05, 0.6]]
""")
    cfg = config()
    cfg = cfg.model_copy(update={"route": cfg.route.model_copy(update={"no_route_s": 20.0})})
    run = start(scenario, cfg)
    try:
        records = cycles(run, 150)
        modes = [r.mode for r in records]
        assert "stopped" in modes, modes
        first = modes.index("stopped")
        stopped = records[first]
        assert stopped.reason is not None and stopped.reason.startswith("no route"), stopped.reason
        assert not run.emulator.collided
        # not a fault, and it stays stopped (nothing resumes by itself); status says why
        assert all(m == "stopped" for m in modes[first:])
        status = run.daemon.status()
        assert status["mode"] == "stopped" and str(status.get("reason", "")).startswith("no route")
        assert records[-1].cmd == [0.0, 0.0]
        assert stopped.t > 20.0, stopped.t  # it tried for the retry time first
    finally:
        run.finish()
