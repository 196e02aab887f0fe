"""The true chair of the emulated world: its pose on a differential drive, its wheels and encoders.

The CB405 drives each wheel at an angular rate it believes gives the
commanded speed: ω = v / r_configured. The ground moves under the *true*
wheel (r_true = r_cfg·(1 + wheel_radius_error)) and the chair turns about its
*true* track (L_true = L_cfg·(1 + track_error)), so dead reckoning from the
encoders drifts the way a real chair's does. Each `step` integrates the pose
exactly for wheel speeds constant over the step (an arc of a circle), and
the encoders count wheel angle: counts_per_rev / 2π per radian, floored from
the accumulated count so that nothing is lost over time.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from sim_hw.scenario import ChairSpec

TWO_PI = 2.0 * math.pi


class Pose(NamedTuple):
    """A pose in the world frame: metres, radians counter-clockwise, θ in (-π, π]."""

    x: float
    y: float
    theta: float


# Pose(x, y, theta) without the Python-level __new__ a NamedTuple has (the same tuple): for the physics steps.
_new_pose = tuple.__new__


def wrap_angle(theta: float) -> float:
    """θ wrapped to (-π, π]."""
    wrapped = math.remainder(theta, TWO_PI)
    return math.pi if wrapped == -math.pi else wrapped


def arc_step(pose: Pose, dt: float, v_m_s: float, omega_rad_s: float) -> Pose:
    """The exact pose after `dt` at constant body speed v and turn rate ω (a circular arc).

    Written as the arc's chord, 2R·sin(dθ/2) = v·dt·sin(h)/h with h = dθ/2,
    along the mid heading θ + h: exact, and well conditioned down to a
    straight line (no R = v/ω to blow up, no difference of nearly equal sines).
    """
    x, y, theta = pose
    half = 0.5 * omega_rad_s * dt
    chord = v_m_s * dt * (math.sin(half) / half if half != 0.0 else 1.0)
    mid = theta + half
    heading = math.remainder(theta + 2.0 * half, TWO_PI)  # wrap_angle, inline: this runs every physics step
    return _new_pose(Pose, (x + chord * math.cos(mid), y + chord * math.sin(mid), math.pi if heading == -math.pi else heading))


class Chair:
    """The true chair: pose, true wheel radii and track, cumulative encoder counts."""

    def __init__(
        self,
        spec: ChairSpec,
        pose: Pose,
        wheel_radius_error: tuple[float, float] = (0.0, 0.0),
        track_error: float = 0.0,
    ) -> None:
        drive = spec.drive
        self.radius_cfg_m = drive.wheel_radius_m
        self.radius_true_m = (
            drive.wheel_radius_m * (1.0 + wheel_radius_error[0]),
            drive.wheel_radius_m * (1.0 + wheel_radius_error[1]),
        )
        self.track_true_m = drive.track_m * (1.0 + track_error)
        self._counts_per_rad = drive.encoder_counts_per_rev / TWO_PI
        self._pose = Pose(float(pose[0]), float(pose[1]), wrap_angle(float(pose[2])))
        self._count_left = 0.0  # accumulated, unquantised
        self._count_right = 0.0
        self.wheel_m_s = (0.0, 0.0)  # last commanded (configured-terms) wheel speeds

    @property
    def pose(self) -> Pose:
        """The true pose now."""
        return self._pose

    def place(self, pose: Pose) -> None:
        """Put the chair at `pose` (tests, scenario start); the encoders keep counting from where they are."""
        self._pose = Pose(float(pose[0]), float(pose[1]), wrap_angle(float(pose[2])))

    def step(self, dt: float, left_m_s: float, right_m_s: float) -> Pose:
        """Drive for `dt` s with the wheels at these speeds in the board's configured terms; the new pose.

        The speeds are what the CB405 believes (ω = v / r_configured); use the
        mean speed over the step when it ramps (exact for the wheel angles,
        second-order for the pose: see docs/chair-and-world.md).
        """
        if dt < 0.0:
            raise ValueError(f"dt must be >= 0, got {dt}")
        if not (math.isfinite(left_m_s) and math.isfinite(right_m_s)):
            raise ValueError(f"wheel speeds must be finite, got ({left_m_s}, {right_m_s})")
        self.wheel_m_s = (left_m_s, right_m_s)
        if dt == 0.0 or (left_m_s == 0.0 and right_m_s == 0.0):
            return self._pose
        omega_l = left_m_s / self.radius_cfg_m
        omega_r = right_m_s / self.radius_cfg_m
        self._count_left += omega_l * dt * self._counts_per_rad
        self._count_right += omega_r * dt * self._counts_per_rad
        v_l = omega_l * self.radius_true_m[0]
        v_r = omega_r * self.radius_true_m[1]
        self._pose = arc_step(self._pose, dt, 0.5 * (v_l + v_r), (v_r - v_l) / self.track_true_m)
        return self._pose

    def encoder_counts(self) -> tuple[int, int]:
        """Cumulative (left, right) counts, unbounded ints, forward positive."""
        return math.floor(self._count_left), math.floor(self._count_right)
