"""The controllers: Table 1 reproduced at every term peak, and the goal seeker converging from everywhere."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wheelchaird.controllers import AvoidController, SeekController, goal_polar
from wheelchaird.localisation.odometry import integrate_pose

# Table 1 of the paper (READING.md): dl, df, dr -> Vd (right), Vg (left).
TABLE_1 = """
W W W Z M
W W I Z H
W W T Z VH
W I W Z M
W I I Z H
W I T Z VH
W T W Z M
W T I Z H
W T T Z VH
I W W M Z
I W I M Z
I W T Z H
I I W H Z
I I I H L
I I T L VH
I T W H Z
I T I VH M
I T T M VH
T W W M Z
T W I H Z
T W T VH Z
T I W M Z
T I I H L
T I T VH M
T T W H Z
T T I H M
T T T VH VH
"""
SPEED_MM_S = {"Z": 0.0, "L": 50.0, "M": 150.0, "H": 200.0, "VH": 250.0}
# Term peaks of config/fuzzy/avoid.toml; T is also what "no echo" means.
PEAK_M = {"W": 0.25, "I": 0.75, "T": None}

ROWS = [line.split() for line in TABLE_1.strip().splitlines()]


@pytest.fixture(scope="module")
def avoid() -> AvoidController:
    return AvoidController.from_config()


@pytest.fixture(scope="module")
def seek() -> SeekController:
    return SeekController.from_config(goal_tolerance_m=0.25)


def test_table_has_27_distinct_rows() -> None:
    assert len(ROWS) == 27 and len({tuple(r[:3]) for r in ROWS}) == 27


@pytest.mark.parametrize("row", ROWS, ids=["rule%d" % (i + 1) for i in range(27)])
def test_avoid_equals_table_1_at_the_term_peaks(avoid: AvoidController, row: list[str]) -> None:
    dl, df, dr, vd, vg = row
    left, right = avoid.command(PEAK_M[dl], PEAK_M[df], PEAK_M[dr])
    assert right == pytest.approx(SPEED_MM_S[vd] / 1000.0, abs=1e-12)
    assert left == pytest.approx(SPEED_MM_S[vg] / 1000.0, abs=1e-12)


def test_avoid_peaks_hold_beyond_the_shoulders(avoid: AvoidController) -> None:
    # Closer than the stop distance is still fully "weak"; 2.9 m is fully "tall".
    assert avoid.command(0.05, 2.9, 2.9) == avoid.command(0.25, None, None)


def test_avoid_turns_away_from_a_wall_ahead(avoid: AvoidController) -> None:
    left, right = avoid.command(None, 0.4, None)
    assert right > left >= 0.0  # turns left (counter-clockwise), never reverses


def test_avoid_nan_is_a_stop(avoid: AvoidController) -> None:
    assert avoid.command(math.nan, 1.0, 1.0) == (0.0, 0.0)


def test_seek_stops_inside_the_tolerance(seek: SeekController) -> None:
    assert seek.arrived(0.2) and not seek.arrived(0.3)
    assert seek.command(0.2, 2.0) == (0.0, 0.0)
    assert seek.command(math.nan, 0.0) == (0.0, 0.0)


def test_seek_drives_fast_and_straight_when_far_and_aligned(seek: SeekController) -> None:
    left, right = seek.command(5.0, 0.0)
    assert left == pytest.approx(0.25) and right == pytest.approx(0.25)


def test_seek_turns_on_the_spot_when_the_goal_is_behind(seek: SeekController) -> None:
    for phi, sign in [(math.pi, 1.0), (-math.pi + 1e-6, -1.0), (2.5, 1.0), (-2.5, -1.0)]:
        left, right = seek.command(5.0, phi)
        assert sign * (right - left) > 0.3  # turning towards the goal
        assert abs(left + right) < 0.05  # (nearly) on the spot


def test_seek_slows_near_the_goal(seek: SeekController) -> None:
    distances = (3.0, 1.0, 0.6, 0.4, 0.3)
    speeds = [sum(seek.command(d, 0.0)) / 2 for d in distances]
    assert speeds == sorted(speeds, reverse=True)
    # One 1 s period never covers more than half the remaining distance near the goal.
    assert all(v * 1.0 <= d / 2 for v, d in zip(speeds, distances) if d <= 1.0)


def test_seek_is_antisymmetric_in_phi(seek: SeekController) -> None:
    for d in (0.4, 1.0, 3.0):
        for phi in (0.2, 0.8, 2.0):
            left, right = seek.command(d, phi)
            assert seek.command(d, -phi) == pytest.approx((right, left))


def _drive(seek: SeekController, start: tuple[float, float, float], goal: tuple[float, float], accel: float = 0.25):
    """Eq. 1 with T = 1 s and the board's wheel ramp (each wheel changes at most accel*T a period)."""
    T, L = 1.0, 0.56
    vl = vr = 0.0
    pose = start
    trace = []
    for k in range(300):
        d, phi = goal_polar(pose, goal)
        trace.append((d, phi))
        if seek.arrived(d):
            return k, trace
        cl, cr = seek.command(d, phi)
        vl += float(np.clip(cl - vl, -accel * T, accel * T))
        vr += float(np.clip(cr - vr, -accel * T, accel * T))
        pose = integrate_pose(*pose, vl * T, vr * T, L, "euler")
    return None, trace


@pytest.mark.parametrize("tolerance", [0.25, 0.1])
def test_seek_converges_from_a_grid_of_positions_and_headings(tolerance: float) -> None:
    seek = SeekController.from_config(goal_tolerance_m=tolerance)
    goal = (1.0, -2.0)
    for r in (0.35, 0.7, 1.5, 4.0, 9.0):
        for a in range(12):
            ang = 2 * math.pi * a / 12
            for h in range(12):
                theta = -math.pi + 2 * math.pi * (h + 1) / 12  # includes +pi and 0
                start = (goal[0] + r * math.cos(ang), goal[1] + r * math.sin(ang), theta)
                k, trace = _drive(seek, start, goal)
                assert k is not None, f"no arrival from {start}"
                # Straight-line distance at top speed plus a half turn bounds the time.
                assert k <= r / 0.25 + 12, f"slow from {start}: {k} periods"
                # No orbit and no oscillation: once the bearing is small it stays
                # on one side, and the distance never grows after the first turn.
                phis = [phi for _, phi in trace]
                flips = sum(1 for p, q in zip(phis, phis[1:]) if p * q < 0 and min(abs(p), abs(q)) > 0.05)
                assert flips == 0, f"bearing oscillates from {start}"
                ds = [d for d, _ in trace]
                assert max(ds) <= ds[0] + 0.6, f"wanders away from {start}"
