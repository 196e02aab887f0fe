"""The paper's scenarios through the whole stack (real bytes, lock-step): every one arrives, none collides."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from tests.system.harness import SCENARIOS, config, with_method
from wheelchaird.emulate import EmulatedRun
from wheelchaird.telemetry import TelemetryWriter, read_telemetry

PAPER = ["paper-exp1", "paper-exp2", "paper-fig11", "paper-fig12", "bench-straight"]


# The default estimator (the particle filter) on every scenario, and the paper's reproduction as the
# paper built it, with its EKF.
@pytest.mark.parametrize(("method", "name"), [("pf", n) for n in PAPER] + [("ekf", n) for n in PAPER[:4]])
def test_scenario_arrives_without_collision(method: str, name: str, tmp_path: Path) -> None:
    path = tmp_path / f"{name}.jsonl"
    writer = TelemetryWriter(path, keep_previous=0)
    run = EmulatedRun(with_method(config(), method), SCENARIOS / f"{name}.toml", fast=True, telemetry=writer)
    try:
        run.begin()
        outcome = run.run()
    finally:
        run.finish()
        writer.close()
    assert outcome.result == "arrived", run.summary()
    assert not run.emulator.collided
    assert run.emulator.min_clearance() > 0.0
    spec = run.emulator.scenario.spec
    assert outcome.t <= spec.time_limit
    # arrived by the estimate; the truth is near the goal too (EKF error + tolerance)
    x, y, _ = run.emulator.true_pose()
    assert math.hypot(x - spec.goal.x, y - spec.goal.y) < spec.goal_tolerance + 0.05, run.summary()
    # the telemetry says the same, cycle by cycle
    tele = read_telemetry(path)
    assert tele.header["method"] == method
    assert tele.end is not None and tele.end["result"] == "arrived"
    assert [c["k"] for c in tele.cycles] == list(range(len(tele.cycles)))
    assert all(c["mode"] in ("seek", "avoid", "arrived") for c in tele.cycles)
    assert all(c["truth"] is not None for c in tele.cycles)
    # the governor's limits held on every command
    for c in tele.cycles:
        if c["cmd"] is not None:
            assert max(abs(c["cmd"][0]), abs(c["cmd"][1])) <= 0.25 + 1e-9


# With the EKF: Fig. 12 crosses a 20 x 20 m hall whose walls are mostly beyond the sonars' 3 m: the EKF's
# position SD grows to 1-2.4 m on the way, and in about one seed in four a wrong wall match
# then carries the estimate 0.5-2.5 m off: the daemon mostly notices (the map keeps
# contradicting the sonars: the "localisation lost" fault), else the chair times out short of
# the goal or stops where it believes the goal is. Never a collision (docs/safety.md). Every
# miss there must be the estimate's (the lost fault, or the EKF more than 0.4 m off at the
# end), and at least 5 of the 8 must arrive. The other scenarios must all arrive.
# With the particle filter (the default) every seed must arrive within 0.30 m in truth (issue 11).
MAY_MISS = {("ekf", "paper-fig12"): 3}
# How far from the goal, in truth, beyond the tolerance the estimate arrived within: the
# estimate's own error at the end (Fig. 12's 400 mm sonar noise leaves up to 0.1 m more).
TRUTH_SLACK_M = {("ekf", "paper-fig12"): 0.15}


@pytest.mark.slow
@pytest.mark.parametrize("method", ["pf", "ekf"])
@pytest.mark.parametrize("name", PAPER[:4])
def test_every_seed_arrives_without_collision(name: str, method: str, tmp_path: Path) -> None:
    """The same scenario with seeds 1..8 (noise, dropouts): none collides, and every one arrives
    with the true chair within the goal tolerance + TRUTH_SLACK_M, but for at most MAY_MISS."""
    import re

    source = SCENARIOS / f"{name}.toml"
    text = source.read_text()
    map_rel = re.search(r'^map = "([^"]+)"', text, re.M)
    assert map_rel is not None
    text = text.replace(map_rel.group(0), f'map = "{(source.parent / map_rel.group(1)).resolve()}"')
    missed = []
    for seed in range(1, 9):
        path = tmp_path / f"{name}-{seed}.toml"
        path.write_text(re.sub(r"^seed = \d+", f"seed = {seed}", text, flags=re.M))
        run = EmulatedRun(with_method(config(), method), path, fast=True)
        try:
            run.begin()
            outcome = run.run()
        finally:
            run.finish()
        assert outcome.result != "collision", run.summary()
        assert not run.emulator.collided, run.summary()
        spec = run.emulator.scenario.spec
        x, y, _ = run.emulator.true_pose()
        near = math.hypot(x - spec.goal.x, y - spec.goal.y) <= spec.goal_tolerance + TRUTH_SLACK_M.get((method, name), 0.05)
        if not (outcome.result == "arrived" and near):
            missed.append(f"seed {seed}: {run.summary()}")
            estimate = run.daemon.localiser.pose
            lost = outcome.result == "fault" and outcome.reason.startswith("localisation lost")
            assert lost or math.hypot(estimate[0] - x, estimate[1] - y) > 0.4, f"not the estimate's miss: {missed[-1]}"
    assert len(missed) <= MAY_MISS.get((method, name), 0), missed
