"""Dead reckoning from the CB405's encoder counts and TICK_MS: wheel speeds and the pose by eq. 1."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = ["Odometry", "OdometryStep", "integrate_pose", "wrap_angle", "Integration"]

Integration = Literal["euler", "midpoint"]

_I32 = 1 << 32
_U32 = 1 << 32


def wrap_angle(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


def _delta_i32(new: int, old: int) -> int:
    """Signed difference of two i32 counters that may have wrapped."""
    return ((int(new) - int(old) + (1 << 31)) % _I32) - (1 << 31)


def _delta_u32(new: int, old: int) -> int:
    return (int(new) - int(old)) % _U32


def integrate_pose(
    x: float, y: float, theta: float, ds_left: float, ds_right: float, track_m: float, integration: Integration = "midpoint"
) -> tuple[float, float, float]:
    """One step of eq. 1 with wheel travels ds = V*T (m).

    "euler" is the paper's eq. 1 exactly (heading at the start of the step);
    "midpoint" evaluates the heading halfway through the turn, which is exact
    to third order for a constant-curvature step (docs/navigation.md).
    """
    ds = 0.5 * (ds_left + ds_right)
    dth = (ds_right - ds_left) / track_m
    th = theta + 0.5 * dth if integration == "midpoint" else theta
    return x + ds * math.cos(th), y + ds * math.sin(th), wrap_angle(theta + dth)


@dataclass(frozen=True)
class OdometryStep:
    """What one encoder reading gave: measured wheel speeds over the measured dt, and the pose."""

    v_left_m_s: float
    v_right_m_s: float
    dt_s: float
    pose: np.ndarray
    valid: bool
    reason: str = ""


class Odometry:
    """Wheel speeds from count deltas over the board's TICK_MS delta, and the dead-reckoned pose.

    Both counters wrap (i32 counts, u32 ms); deltas are taken modulo 2^32. A
    step with dt == 0, dt > max_dt_s, or a wheel speed beyond
    max_plausible_m_s (a board reset, a corrupted read) is flagged
    `valid=False`: speeds are reported as 0, the pose does not move, and the
    reading becomes the new reference. Never NaN.
    """

    def __init__(
        self,
        counts_per_m: float,
        track_m: float,
        *,
        max_dt_s: float = 5.0,
        max_plausible_m_s: float = 2.0,
        integration: Integration = "midpoint",
    ) -> None:
        if not (counts_per_m > 0 and track_m > 0):
            raise ValueError("counts_per_m and track_m must be positive")
        self.counts_per_m = float(counts_per_m)
        self.track_m = float(track_m)
        self.max_dt_s = max_dt_s
        self.max_plausible_m_s = max_plausible_m_s
        self.integration: Integration = integration
        self._pose = (0.0, 0.0, 0.0)
        self._ref: tuple[int, int, int] | None = None

    @property
    def pose(self) -> np.ndarray:
        return np.array(self._pose)

    def reset(self, pose: Sequence[float], enc_left: int, enc_right: int, tick_ms: int) -> None:
        """Set the pose and take this reading as the reference for the next delta."""
        x, y, th = (float(v) for v in pose)
        if not all(math.isfinite(v) for v in (x, y, th)):
            raise ValueError(f"pose {tuple(pose)} is not finite")
        self._pose = (x, y, wrap_angle(th))
        self._ref = (int(enc_left), int(enc_right), int(tick_ms))

    def update(self, enc_left: int, enc_right: int, tick_ms: int) -> OdometryStep:
        """Take a new reading; returns the speeds over the elapsed board time and the new pose."""
        if self._ref is None:
            self._ref = (int(enc_left), int(enc_right), int(tick_ms))
            return OdometryStep(0.0, 0.0, 0.0, self.pose, False, "first reading: reference taken")
        l0, r0, t0 = self._ref
        self._ref = (int(enc_left), int(enc_right), int(tick_ms))
        dt = _delta_u32(tick_ms, t0) / 1000.0
        dl = _delta_i32(enc_left, l0) / self.counts_per_m
        dr = _delta_i32(enc_right, r0) / self.counts_per_m
        if dt <= 0.0:
            return OdometryStep(0.0, 0.0, 0.0, self.pose, False, "no board time elapsed")
        if dt > self.max_dt_s:
            return OdometryStep(0.0, 0.0, dt, self.pose, False, f"dt {dt:.3f} s exceeds {self.max_dt_s} s")
        vl, vr = dl / dt, dr / dt
        if abs(vl) > self.max_plausible_m_s or abs(vr) > self.max_plausible_m_s:
            return OdometryStep(0.0, 0.0, dt, self.pose, False, f"implausible wheel speeds ({vl:.3f}, {vr:.3f}) m/s")
        self._pose = integrate_pose(*self._pose, dl, dr, self.track_m, self.integration)
        return OdometryStep(vl, vr, dt, self.pose, True)
