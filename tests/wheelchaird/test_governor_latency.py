"""The governor's ramp starts when the command reaches the board, not at the poll it was judged by.

The state is drift-hall-b seed 186's at t = 349.52 s (on c2408b3 with the filter of c0fde9e^):
parked with the front-right corner by the south-east corner of the mapped pillar "pillar
north-west", the escape turning left, the wheels at (-0.075, 0.075) m/s; the daemon measured
67 ms from the poll to the command on the wire. The true motion is the emulator's plant
(`sim_hw.world.World`, the scenario's wheel and track errors) driven by the CB405's ramp.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sim_hw.mapfile import load_map
from sim_hw.scenario import NoiseSpec, WheelRadiusError, load_chair
from sim_hw.world import World
from tests.wheelchaird.default_chair import FOOTPRINT, SONARS, TRACK
from wheelchaird.governor import Governor, GovernorSettings
from wheelchaird.mapwalls import sample_walls, to_body

ROOT = Path(__file__).resolve().parents[2]
LATENCY_S = 0.067
MOVING = (-0.075, 0.075)
TURN = (-0.03, 0.03)  # the escape's left turn slowed to 30 %, as sent at 349.52 s
ESTIMATE = (0.5804904348414224, 2.990273035063437, 2.1981329591283787)
TRUTH = (0.5431602294522266, 3.0178427828659435, 2.2223639051505875)
PILLAR = np.array([[-0.2, 3.8, 0.2, 3.8], [0.2, 3.8, 0.2, 4.2], [0.2, 4.2, -0.2, 4.2], [-0.2, 4.2, -0.2, 3.8]])


def _toward(v: float, target: float, step: float) -> float:
    return min(max(target, v - step), v + step)


def true_motion(start: tuple[float, float, float], command: tuple[float, float], latency_s: float = LATENCY_S,
                dt: float = 0.001) -> World:
    """The emulated chair from `start`: the wheels at MOVING until the command arrives `latency_s`
    after the poll, then ramping at the chair's ACCEL_LIMIT to it for a period, then to rest."""
    chair = load_chair(ROOT / "config" / "chair.toml")
    noise = NoiseSpec(wheel_radius_error=WheelRadiusError(left=-0.01, right=0.02), track_error=-0.02)
    world = World(load_map(ROOT / "config" / "maps" / "cluttered-hall.toml"), chair, noise, start_pose=start)
    step = chair.limits.accel_limit_m_s2 * dt
    left, right = MOVING
    t = 0.0
    while t < latency_s + 1.0 or left != 0.0 or right != 0.0:
        target = MOVING if t < latency_s else command if t < latency_s + 1.0 else (0.0, 0.0)
        new_left, new_right = _toward(left, target[0], step), _toward(right, target[1], step)
        world.step(dt, ((left + new_left) / 2.0, (right + new_right) / 2.0))
        left, right, t = new_left, new_right, t + dt
    return world


def _governor(delay_s: float) -> Governor:
    governor = Governor(GovernorSettings(), FOOTPRINT, TRACK, SONARS)
    governor.command_delay_s = delay_s
    governor.reset(*MOVING)
    return governor


def test_the_ramp_turns_at_least_as_far_as_the_wheels_do_after_the_latency() -> None:
    world = true_motion((0.0, 0.0, 0.0), TURN)
    turned = world.pose.theta
    # the plant turns 2 % more than the governor's nominal track says (the scenario's track error)
    assert _governor(LATENCY_S).ramp_trajectory(TURN)[-1, 2] * 1.02 >= turned > 0.14
    # judged from the poll, as if the command were on the wheels at once, the ramp falls short
    assert _governor(0.0).ramp_trajectory(TURN)[-1, 2] * 1.02 < turned


def test_the_escape_turn_that_met_the_pillar_is_refused_once_the_latency_is_counted() -> None:
    walls = to_body(ESTIMATE, sample_walls(PILLAR, 0.02))
    # the turn judged from the poll passes, and the real chair, 67 ms late, touches the pillar
    passed = _governor(0.0).apply(*TURN, [None] * len(SONARS), walls)
    assert not passed.stopped and (passed.left_m_s, passed.right_m_s) == TURN
    assert true_motion(TRUTH, TURN).collided == "pillar north-west"
    # counting the latency the governor sends less of it (or nothing), and that does not touch it
    result = _governor(LATENCY_S).apply(*TURN, [None] * len(SONARS), walls)
    assert (result.left_m_s, result.right_m_s) != TURN
    assert true_motion(TRUTH, (result.left_m_s, result.right_m_s)).collided is None


def test_no_delay_is_held_from_rest_nor_for_a_delay_that_is_not_a_number() -> None:
    late, prompt = _governor(LATENCY_S), _governor(0.0)
    late.reset(0.0, 0.0)
    prompt.reset(0.0, 0.0)
    assert np.array_equal(late.ramp_trajectory(TURN), prompt.ramp_trajectory(TURN))
    for bad in (math.nan, -1.0):
        assert np.array_equal(_governor(bad).ramp_trajectory(TURN), _governor(0.0).ramp_trajectory(TURN))
    # an absurd delay holds the previous command for a period at most
    assert np.array_equal(_governor(math.inf).ramp_trajectory(TURN), _governor(1.0).ramp_trajectory(TURN))


def test_with_a_delay_the_ramp_without_it_must_be_clear_too() -> None:
    """The delay is the last cycle's measure: a point only the undelayed ramp meets is refused."""
    governor = Governor(GovernorSettings(), FOOTPRINT, TRACK, SONARS)
    governor.command_delay_s = 0.2
    governor.previous = (0.2, 0.2)  # driving straight on; the command is a hard left turn
    command = (-0.2, 0.2)
    delayed = governor.ramp_trajectory(command)
    undelayed = governor.ramp_trajectory(command, hold_steps=0)
    reach = math.hypot(FOOTPRINT.front_x + 0.1, FOOTPRINT.width / 2.0 + 0.1)
    grid = np.array([(x, y) for x in np.arange(-1.0, 1.6, 0.02) for y in np.arange(-1.2, 1.2, 0.02)])
    only_undelayed = [p for p in grid if governor._ramp_meets(undelayed, p[None, :], reach)
                      and not governor._ramp_meets(delayed, p[None, :], reach)]
    assert only_undelayed  # the two ramps do differ here
    assert all(governor.ramp_contact(command, p[None, :]) for p in only_undelayed[:: max(1, len(only_undelayed) // 25)])
