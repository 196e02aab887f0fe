"""The paper's scenarios through the whole stack (real bytes, lock-step): every one arrives, none collides."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from tests.system.harness import SCENARIOS, config
from wheelchaird.emulate import EmulatedRun
from wheelchaird.telemetry import TelemetryWriter, read_telemetry

PAPER = ["paper-exp1", "paper-exp2", "paper-fig11", "paper-fig12", "bench-straight"]


@pytest.mark.parametrize("name", PAPER)
def test_scenario_arrives_without_collision(name: str, tmp_path: Path) -> None:
    path = tmp_path / f"{name}.jsonl"
    writer = TelemetryWriter(path, keep_previous=0)
    run = EmulatedRun(config(), SCENARIOS / f"{name}.toml", fast=True, telemetry=writer)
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
    assert tele.end is not None and tele.end["result"] == "arrived"
    assert [c["k"] for c in tele.cycles] == list(range(len(tele.cycles)))
    assert all(c["mode"] in ("seek", "avoid", "arrived") for c in tele.cycles)
    assert all(c["truth"] is not None for c in tele.cycles)
    # the governor's limits held on every command
    for c in tele.cycles:
        if c["cmd"] is not None:
            assert max(abs(c["cmd"][0]), abs(c["cmd"][1])) <= 0.25 + 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("name", PAPER[:4])
def test_every_seed_arrives_without_collision(name: str, tmp_path: Path) -> None:
    """The same scenario with seeds 1..8 (noise, dropouts): every one arrives, in truth within the
    goal tolerance + 0.05 m (two fig12 seeds end at 0.27 m), and none collides (docs/safety.md)."""
    import re

    source = SCENARIOS / f"{name}.toml"
    text = source.read_text()
    map_rel = re.search(r'^map = "([^"]+)"', text, re.M)
    assert map_rel is not None
    text = text.replace(map_rel.group(0), f'map = "{(source.parent / map_rel.group(1)).resolve()}"')
    for seed in range(1, 9):
        path = tmp_path / f"{name}-{seed}.toml"
        path.write_text(re.sub(r"^seed = \d+", f"seed = {seed}", text, flags=re.M))
        run = EmulatedRun(config(), path, fast=True)
        try:
            run.begin()
            outcome = run.run()
        finally:
            run.finish()
        assert outcome.result != "collision", run.summary()
        assert not run.emulator.collided, run.summary()
        assert outcome.result == "arrived", f"seed {seed}: {run.summary()}"
        spec = run.emulator.scenario.spec
        x, y, _ = run.emulator.true_pose()
        assert math.hypot(x - spec.goal.x, y - spec.goal.y) <= spec.goal_tolerance + 0.05, f"seed {seed}: {run.summary()}"
