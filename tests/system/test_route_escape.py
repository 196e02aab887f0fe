"""Intermediate target points and the governor-checked escape, through the whole stack."""

from __future__ import annotations

import re
from pathlib import Path

from tests.system.harness import SCENARIOS, config
from wheelchaird.emulate import EmulatedRun


def _exp1(tmp_path: Path, seed: int) -> Path:
    source = SCENARIOS / "paper-exp1.toml"
    text = source.read_text()
    map_rel = re.search(r'^map = "([^"]+)"', text, re.M)
    assert map_rel is not None
    text = text.replace(map_rel.group(0), f'map = "{(source.parent / map_rel.group(1)).resolve()}"')
    path = tmp_path / f"exp1-{seed}.toml"
    path.write_text(re.sub(r"^seed = \d+", f"seed = {seed}", text, flags=re.M))
    return path


def _run(scenario: Path, **route: bool) -> EmulatedRun:
    cfg = config()
    cfg = cfg.model_copy(update={"route": cfg.route.model_copy(update=route)})
    run = EmulatedRun(cfg, scenario, fast=True)
    try:
        run.begin()
        run.run()
    finally:
        run.finish()
    return run


def test_the_route_and_the_escape_take_exp1_past_the_carton(tmp_path: Path) -> None:
    # seed 3 of paper experiment 1: the purely reactive chair parks in front of the
    # unmapped carton (every command refused) and times out; with the route round
    # what it heard, and the escape when parked, it arrives, and touches nothing
    scenario = _exp1(tmp_path, 3)
    reactive = _run(scenario, enabled=False, escape=False)
    assert reactive.outcome is not None and reactive.outcome.result == "timeout", reactive.summary()
    assert not reactive.emulator.collided
    routed = _run(scenario)
    assert routed.outcome is not None and routed.outcome.result == "arrived", routed.summary()
    assert not routed.emulator.collided
    assert routed.emulator.min_clearance() > 0.0


def test_exp1_seeds_that_once_collided_beside_the_carton_arrive_untouched(tmp_path: Path) -> None:
    # seeds 108 and 115 collided while every remembered point aged: the chair dithered
    # in an escape beside the carton for more than memory_s, forgot it, and swept its
    # front-left corner over it turning towards the goal. The carton's confirmed points
    # now stay while the chair is near them.
    for seed in (108, 115):
        run = _run(_exp1(tmp_path, seed))
        assert not run.emulator.collided, run.summary()
        assert run.outcome is not None and run.outcome.result == "arrived", run.summary()
        assert run.emulator.min_clearance() > 0.0
