"""Odometry from encoder counts and TICK_MS, with both counters wrapping."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from wheelchaird.localisation.odometry import Odometry, integrate_pose, wrap_angle

CPM = 4096 / (2 * math.pi * 0.15875)
L = 0.56


def _i32(v: int) -> int:
    return ((v + (1 << 31)) % (1 << 32)) - (1 << 31)


def test_straight_line_speed_and_pose() -> None:
    odo = Odometry(CPM, L)
    odo.reset((1.0, 2.0, math.pi / 2), 0, 0, 1000)
    n = round(0.2 * CPM)
    step = odo.update(n, n, 2000)
    assert step.valid and step.dt_s == pytest.approx(1.0)
    assert step.v_left_m_s == pytest.approx(n / CPM) and step.v_right_m_s == pytest.approx(n / CPM)
    assert step.pose == pytest.approx([1.0, 2.0 + n / CPM, math.pi / 2])


@given(
    st.integers(-(1 << 31), (1 << 31) - 1),
    st.integers(-(1 << 31), (1 << 31) - 1),
    st.integers(0, (1 << 32) - 1),
    st.integers(-1500, 1500),
    st.integers(-1500, 1500),
    st.integers(200, 3000),  # plausible speeds only: <= 1500 counts (0.37 m) in 0.2 s is 1.8 m/s
)
def test_wrap_around_of_counts_and_ticks(l0: int, r0: int, t0: int, dl: int, dr: int, dms: int) -> None:
    odo = Odometry(CPM, L)
    odo.reset((0.0, 0.0, 0.0), l0, r0, t0)
    step = odo.update(_i32(l0 + dl), _i32(r0 + dr), (t0 + dms) % (1 << 32))
    assert step.valid
    assert step.dt_s == pytest.approx(dms / 1000.0)
    assert step.v_left_m_s == pytest.approx(dl / CPM / (dms / 1000.0))
    assert step.v_right_m_s == pytest.approx(dr / CPM / (dms / 1000.0))


def test_explicit_wrap_at_the_i32_and_u32_limits() -> None:
    odo = Odometry(CPM, L)
    odo.reset((0.0, 0.0, 0.0), (1 << 31) - 10, -(1 << 31) + 10, (1 << 32) - 500)
    step = odo.update(-(1 << 31) + 90, (1 << 31) - 90, 500)  # +100 and -100 counts, 1000 ms
    assert step.valid and step.dt_s == pytest.approx(1.0)
    assert step.v_left_m_s == pytest.approx(100 / CPM) and step.v_right_m_s == pytest.approx(-100 / CPM)


def test_turn_on_the_spot() -> None:
    odo = Odometry(CPM, L)
    odo.reset((0.0, 0.0, 0.0), 0, 0, 0)
    n = round(0.25 * CPM)
    step = odo.update(-n, n, 1000)
    assert step.pose[:2] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert step.pose[2] == pytest.approx(2 * (n / CPM) / L)


@pytest.mark.parametrize(
    ("enc", "tick", "why"),
    [((0, 0), 0, "no board time"), ((0, 0), 60_000, "exceeds"), ((100_000, 0), 1000, "implausible")],
)
def test_absurd_steps_are_flagged_not_nan(enc: tuple[int, int], tick: int, why: str) -> None:
    odo = Odometry(CPM, L)
    odo.reset((1.0, 1.0, 0.5), 0, 0, 0)
    step = odo.update(enc[0], enc[1], tick)
    assert not step.valid and why in step.reason
    assert step.v_left_m_s == 0.0 and step.v_right_m_s == 0.0
    assert np.all(np.isfinite(step.pose)) and step.pose == pytest.approx([1.0, 1.0, 0.5])
    # the bad reading becomes the new reference: the next good step is relative to it
    n = round(0.1 * CPM)
    nxt = odo.update(enc[0] + n, enc[1] + n, tick + 1000)
    assert nxt.valid and nxt.v_left_m_s == pytest.approx(n / CPM)


def test_first_update_without_reset_only_takes_a_reference() -> None:
    odo = Odometry(CPM, L)
    assert not odo.update(5, 5, 5).valid
    assert odo.update(5 + 100, 5 + 100, 1005).valid


def test_euler_is_eq1_and_midpoint_is_closer_to_the_arc() -> None:
    # a quarter circle of radius R in 4 steps: v = R*w
    R, w, T = 1.0, math.pi / 8, 1.0
    vl, vr = (R - L / 2) * w, (R + L / 2) * w
    poses = {}
    for mode in ("euler", "midpoint"):
        p = (0.0, 0.0, 0.0)
        for _ in range(4):
            p = integrate_pose(*p, vl * T, vr * T, L, mode)  # type: ignore[arg-type]
        poses[mode] = p
    exact = (R * math.sin(4 * w), R * (1 - math.cos(4 * w)))
    x, y, th = integrate_pose(0.0, 0.0, 0.0, vl, vr, L, "euler")
    assert (x, y, th) == pytest.approx(((vl + vr) / 2, 0.0, (vr - vl) / L))  # eq. 1 literally
    err = {m: math.hypot(poses[m][0] - exact[0], poses[m][1] - exact[1]) for m in poses}
    assert err["midpoint"] < 0.1 * err["euler"]


@given(st.floats(-100, 100))
def test_wrap_angle_range(a: float) -> None:
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9) and math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


def test_wrap_angle_pi_is_pi() -> None:
    assert wrap_angle(math.pi) == pytest.approx(math.pi) and wrap_angle(-math.pi) == pytest.approx(math.pi)
