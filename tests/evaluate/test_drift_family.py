"""The drift family (config/scenarios/drift/): inside issue 11's bounds, every goal reachable and parkable."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sim_hw.geometry import footprint_clearance
from sim_hw.scenario import ChairSpec, load_chair, load_scenario
from sim_hw.world import World, world_surfaces
from wheelchaird.config import load_config
from wheelchaird.evaluate.planner import GridPlanner
from wheelchaird.evaluate.scene import scene_from_files

ROOT = Path(__file__).resolve().parents[2]
DRIFT = sorted((ROOT / "config" / "scenarios" / "drift").glob("*.toml"))


@pytest.fixture(scope="module")
def chair() -> ChairSpec:
    return load_chair(ROOT / "config" / "chair.toml")


def test_the_family_has_a_room_a_corridor_and_a_hall_with_several_pairs_each(chair: ChairSpec) -> None:
    by_map: dict[str, set[tuple[float, ...]]] = {}
    for path in DRIFT:
        spec = load_scenario(path, chair).spec
        by_map.setdefault(Path(spec.map).stem, set()).add((spec.start.x, spec.start.y, spec.goal.x, spec.goal.y))
    assert {"drift-room", "drift-corridor", "cluttered-hall"} <= set(by_map)
    assert all(len(pairs) >= 3 for pairs in by_map.values())


@pytest.mark.parametrize("path", DRIFT, ids=lambda p: p.stem)
def test_the_noise_is_inside_the_issue_bounds(path: Path, chair: ChairSpec) -> None:
    noise = load_scenario(path, chair).spec.noise
    wheels = noise.wheel_radius_error
    assert max(abs(wheels.left), abs(wheels.right)) <= 0.03 + 1e-12
    assert wheels.left != wheels.right, "unequal tyres: the odometry must drift in heading"
    assert abs(noise.track_error) <= 0.05 + 1e-12
    pose = noise.initial_pose_error
    assert math.hypot(pose.x, pose.y) <= 0.3 * math.sqrt(2) and max(abs(pose.x), abs(pose.y)) <= 0.3
    assert abs(pose.theta) <= 0.1 + 1e-12
    # the defaults: the emulated sonars are what the daemon is told (the perturbed runs change this)
    assert noise.sonar_beam_scale == noise.sonar_specular_scale == noise.sonar_sigma_scale == 1.0


def test_the_family_spans_the_bounds(chair: ChairSpec) -> None:
    noises = [load_scenario(p, chair).spec.noise for p in DRIFT]
    assert max(max(abs(n.wheel_radius_error.left), abs(n.wheel_radius_error.right)) for n in noises) == 0.03
    assert any(n.wheel_radius_error.left * n.wheel_radius_error.right < 0 for n in noises), "opposite signs"
    assert any(n.wheel_radius_error.left * n.wheel_radius_error.right > 0 for n in noises), "same sign, unequal"
    assert max(abs(n.track_error) for n in noises) == 0.05
    assert max(max(abs(n.initial_pose_error.x), abs(n.initial_pose_error.y)) for n in noises) == 0.3
    assert max(abs(n.initial_pose_error.theta) for n in noises) == 0.1


@pytest.mark.parametrize("path", DRIFT, ids=lambda p: p.stem)
def test_every_goal_is_reachable_and_the_chair_can_park_there(path: Path, chair: ChairSpec) -> None:
    scenario = load_scenario(path, chair)
    spec = scenario.spec
    world = World.from_scenario(scenario, chair)  # raises if the chair starts touching something
    assert world.min_clearance() > 0.5, "room to turn on the spot at the start"
    # Reachable: a disc of the route planner's hard clearance passes from start to goal.
    hard = load_config().route.hard_m
    plan = GridPlanner(scene_from_files(scenario_path=path), hard).shortest_path(
        (spec.start.x, spec.start.y), (spec.goal.x, spec.goal.y)
    )
    assert plan.found, plan.reason
    # Parked facing along the route's last leg: the footprint is free and the front sonar reads
    # beyond the 0.55 m switch band (the chair would otherwise avoid on arrival).
    (ax, ay), (bx, by) = plan.points[-2], plan.points[-1]
    heading = math.atan2(by - ay, bx - ax)
    clearance, name = footprint_clearance(
        world_surfaces(scenario.map, spec.unmapped), world.footprint, (spec.goal.x, spec.goal.y, heading)
    )
    assert clearance > 0.15, f"goal {name!r} too close"
    parked = World(scenario.map, chair, spec.noise, spec.unmapped, (spec.goal.x, spec.goal.y, heading), 0)
    front = parked.true_range(1)
    assert front is None or front > 0.55
