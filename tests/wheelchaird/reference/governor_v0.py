"""The safety governor's checks as they were before they were made fast (commit 7febfd2), for the tests.

Frozen on purpose: `test_governor_equivalence.py` draws random commands, ramp starts,
mounts and points and asserts the governor refuses, slows and passes exactly what
this plain version did, bit for bit. Only the methods that changed are here (the
rest is inherited: it is the same code).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from wheelchaird import governor
from wheelchaird.governor import (
    _ARC_SAMPLES,
    _EPS_SPEED,
    _RAMP_DT_S,
    _RAMP_MAX_STEPS,
    _SCALES,
    _TRAVEL_SAMPLES,
    AHEAD_SLACK_M,
    DEDUP_M,
    Footprint,
    GovernorResult,
    GovernorSettings,
    SonarMount,
)


class SweptRegion(governor.SweptRegion):
    """The swept region as it was: every point tested at every sampled pose."""

    def _inside(self, points: np.ndarray, margin_m: float) -> np.ndarray:
        fp = self.footprint
        half = fp.width / 2.0 + margin_m
        return (
            (points[..., 0] >= fp.back_x)
            & (points[..., 0] <= fp.front_x)
            & (np.abs(points[..., 1]) <= half)
        )

    def fastest_point_m_s(self, left_m_s: float, right_m_s: float) -> float:
        """Speed of the footprint's fastest point (one of its widened corners) for this command."""
        v = (left_m_s + right_m_s) / 2.0
        omega = (right_m_s - left_m_s) / self.track_m
        corners = self.footprint.corners()
        corners[:, 1] = np.sign(corners[:, 1]) * (np.abs(corners[:, 1]) + self.margin_m)
        return float(np.hypot(v - omega * corners[:, 1], omega * corners[:, 0]).max())

    def hits(self, left_m_s: float, right_m_s: float, points: np.ndarray, travel_m: float | None = None) -> np.ndarray:
        """For each point (N x 2, body frame now), whether the motion would reach it within
        `travel_m` of travel of the fastest footprint point (default: the stop distance)."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        v = (left_m_s + right_m_s) / 2.0
        omega = (right_m_s - left_m_s) / self.track_m
        corners = self.footprint.corners()
        corners[:, 1] = np.sign(corners[:, 1]) * (np.abs(corners[:, 1]) + self.margin_m)
        # speed of each corner: |(v - omega*y, omega*x)|; the fastest point of a
        # rectangle on a rigid motion is one of its corners
        speeds = np.hypot(v - omega * corners[:, 1], omega * corners[:, 0])
        fastest = float(speeds.max())
        if fastest < _EPS_SPEED or len(points) == 0:
            return np.zeros(len(points), dtype=bool)
        tau_max = (self.stop_distance_m if travel_m is None else travel_m) / fastest
        taus = np.linspace(0.0, tau_max, _TRAVEL_SAMPLES + 1)
        theta = omega * taus
        if abs(omega) < 1e-9:
            xs = v * taus
            ys = np.zeros_like(taus)
        else:
            radius = v / omega
            xs = radius * np.sin(theta)
            ys = radius * (1.0 - np.cos(theta))
        # p in the future body frame: R(-theta) (p - [x, y])
        dx = points[None, :, 0] - xs[:, None]
        dy = points[None, :, 1] - ys[:, None]
        c = np.cos(theta)[:, None]
        s = np.sin(theta)[:, None]
        future = np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)
        # Two ways to be hit, each by a point that is not already there now:
        # the footprint itself reaches it (a contact within the stop distance,
        # e.g. a corner swinging into a jamb), or the footprint widened by the
        # margin does (the corridor's clearance). A point beside the chair
        # inside the margin band stays beside it going straight: not a hit.
        hit = np.zeros(len(points), dtype=bool)
        for margin in (0.0, self.margin_m):
            now = self._inside(points, margin)
            hit |= self._inside(future, margin).any(axis=0) & ~now
        return hit


def echo_arc(mount: SonarMount, range_m: float, samples: int = _ARC_SAMPLES) -> np.ndarray:
    """The points (body frame) where an echo at range_m could come from: its arc in the beam."""
    angles = mount.theta + np.linspace(-mount.half_angle, mount.half_angle, samples)
    return np.stack([mount.x + range_m * np.cos(angles), mount.y + range_m * np.sin(angles)], axis=-1)


class Governor(governor.Governor):
    """The governor as it was: one check per sensor, the ramp simulated and tested at every point."""

    def __init__(self, settings: GovernorSettings, footprint: Footprint, track_m: float,
                 sonars: Sequence[SonarMount]) -> None:
        super().__init__(settings, footprint, track_m, sonars)
        self.region = SweptRegion(footprint, track_m, settings.stop_distance_m, settings.lateral_margin_m)
        self._relevant_m = self.travel_m(settings.max_wheel_speed_m_s, settings.max_wheel_speed_m_s) + footprint.length + footprint.width

    def ramp_trajectory(self, command: tuple[float, float]) -> np.ndarray:
        """Poses (M x 3, body frame now) the chair really goes through: the wheels ramp at the
        acceleration limit from the previous command (where the board's ramp has taken them by
        now) towards `command` for one period, then brake to a stop."""
        s = self.settings
        a_step = s.max_accel_m_s2 * _RAMP_DT_S
        track = self.region.track_m
        vl, vr = self.previous
        x = y = th = 0.0
        poses = [(0.0, 0.0, 0.0)]
        t = 0.0
        for _ in range(_RAMP_MAX_STEPS):
            target = command if t < s.period_s else (0.0, 0.0)
            if t >= s.period_s and vl == 0.0 and vr == 0.0:
                break
            nl = min(max(target[0], vl - a_step), vl + a_step)
            nr = min(max(target[1], vr - a_step), vr + a_step)
            v = (vl + nl + vr + nr) / 4.0
            w = ((vr + nr) - (vl + nl)) / (2.0 * track)
            mid = th + 0.5 * w * _RAMP_DT_S
            x += v * _RAMP_DT_S * math.cos(mid)
            y += v * _RAMP_DT_S * math.sin(mid)
            th += w * _RAMP_DT_S
            poses.append((x, y, th))
            vl, vr = nl, nr
            t += _RAMP_DT_S
        return np.array(poses)

    def ramp_contact(self, command: tuple[float, float], points: np.ndarray) -> bool:
        """Whether the footprint (widened by the margin) meets any point along `ramp_trajectory`."""
        if not len(points):
            return False
        poses = self.ramp_trajectory(command)
        c = np.cos(poses[:, 2])[:, None]
        sn = np.sin(poses[:, 2])[:, None]
        dx = points[None, :, 0] - poses[:, 0][:, None]
        dy = points[None, :, 1] - poses[:, 1][:, None]
        future = np.stack([c * dx + sn * dy, -sn * dx + c * dy], axis=-1)
        # The margin all round here: the pose the walls are placed by is an estimate.
        for margin in (0.0, self.settings.lateral_margin_m):
            now = self._inside_all_round(points, margin)
            if (self._inside_all_round(future, margin).any(axis=0) & ~now).any():
                return True
        return False

    def _inside_all_round(self, points: np.ndarray, margin_m: float) -> np.ndarray:
        fp = self.region.footprint
        return (
            (points[..., 0] >= fp.back_x - margin_m)
            & (points[..., 0] <= fp.front_x + margin_m)
            & (np.abs(points[..., 1]) <= fp.width / 2.0 + margin_m)
        )

    def obstacle(self, left_m_s: float, right_m_s: float, ranges_m: Sequence[float | None],
                 travel_m: float | None = None, explained: Sequence[bool] | None = None,
                 mounts: Sequence[SonarMount] | None = None) -> int | None:
        """The index of a sensor whose echo lies in the swept region, or None. An echo the map
        `explained` is skipped: the mapped surface it came from is among the remembered points
        (the walls), exactly placed, where the echo's arc spreads across the whole beam."""
        skip = explained if explained is not None else [False] * len(self.sonars)
        sonars = self.sonars if mounts is None else mounts
        for index, (mount, range_m, known) in enumerate(zip(sonars, ranges_m, skip)):
            if range_m is None or range_m > self._relevant_m or known:
                continue
            if self.region.hits(left_m_s, right_m_s, echo_arc(mount, range_m), travel_m).any():
                return index
        return None

    def apply(
        self,
        left_m_s: float,
        right_m_s: float,
        ranges_m: Sequence[float | None],
        remembered: np.ndarray | None = None,
        explained: Sequence[bool] | None = None,
        mounts: Sequence[SonarMount] | None = None,
    ) -> GovernorResult:
        """The command to write this period, given the controller's wish, the latest ranges, the
        remembered echo points (body frame, see `EchoMemory`, with the map's walls) and which
        ranges the map explains (their surfaces are among `remembered`). `mounts`: where each
        sensor was (body frame now) when its reading was fired, if not where it is mounted."""
        s = self.settings
        if not (math.isfinite(left_m_s) and math.isfinite(right_m_s)):
            return self._zero("non-finite command")
        if any(r is not None and not math.isfinite(r) for r in ranges_m):
            return self._zero("non-finite range")
        reason: str | None = None
        biggest = max(abs(left_m_s), abs(right_m_s))
        if biggest > s.max_wheel_speed_m_s:
            scale = s.max_wheel_speed_m_s / biggest
            left_m_s, right_m_s = left_m_s * scale, right_m_s * scale
            reason = "speed limit"
        step = s.max_accel_m_s2 * s.period_s
        prev_left, prev_right = self.previous
        limited_left = min(max(left_m_s, prev_left - step), prev_left + step)
        limited_right = min(max(right_m_s, prev_right - step), prev_right + step)
        if (limited_left, limited_right) != (left_m_s, right_m_s):
            reason = "accel limit"
        left_m_s, right_m_s = limited_left, limited_right
        # The fastest speed, in the commanded direction, at which nothing seen or
        # remembered lies within the travel to the next decision plus braking.
        if max(abs(left_m_s), abs(right_m_s)) >= _EPS_SPEED:
            blocked: int | None = None
            skip = explained if explained is not None else [False] * len(self.sonars)
            sonars = self.sonars if mounts is None else mounts
            known = [echo_arc(m, r) for m, r, e in zip(sonars, ranges_m, skip)
                     if r is not None and r <= self._relevant_m and not e]
            if remembered is not None and len(remembered):
                known.append(np.asarray(remembered, dtype=float).reshape(-1, 2))
            points = np.concatenate(known) if known else np.zeros((0, 2))
            for scale in _SCALES:
                l, r = left_m_s * scale, right_m_s * scale
                travel = self.travel_m(l, r)
                blocked = self.obstacle(l, r, ranges_m, travel, explained, mounts)
                if blocked is None and remembered is not None and len(remembered):
                    if self.region.hits(l, r, remembered, travel).any():
                        blocked = -1
                if blocked is None and self.ramp_contact((l, r), points):
                    blocked = -2
                if blocked is None:
                    if scale < 1.0:
                        reason = f"slowed to {scale:.0%} for an obstacle ahead"
                    left_m_s, right_m_s = l, r
                    break
            if blocked is not None:
                which = {-1: "a remembered echo or wall", -2: "the ramp from the present motion"}.get(
                    blocked, f"sensor {blocked}")
                return self._zero(f"obstacle within the stopping travel ({which})")
        self.previous = (left_m_s, right_m_s)
        return GovernorResult(left_m_s, right_m_s, reason)


class EchoMemory(governor.EchoMemory):
    """The echo memory as it was: one sensor after the other."""

    def _sensor_pose(self, pose: Sequence[float], mount: SonarMount) -> tuple[float, float, float]:
        x, y, th = (float(v) for v in pose)
        c, s = math.cos(th), math.sin(th)
        return (x + c * mount.x - s * mount.y, y + s * mount.x + c * mount.y, th + mount.theta)

    @staticmethod
    def _to_body(pose: Sequence[float], world: np.ndarray) -> np.ndarray:
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        dx, dy = world[:, 0] - x, world[:, 1] - y
        return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)

    def update(self, t_s: float, pose: Sequence[float], ranges_m: Sequence[float | None],
               explained: Sequence[bool] | None = None, mounts: Sequence[SonarMount] | None = None) -> None:
        """Forget what the current beams see through, confirm what they hear again from a new
        place, then remember the current echoes (except those `explained` by the map: the
        governor checks the map's walls anyway). `mounts`: where each sensor was (body frame
        at `pose`) when its reading was fired, if not where it is mounted."""
        sonars = self.sonars if mounts is None else list(mounts)
        if not all(math.isfinite(v) for v in pose):
            self.reset()
            return
        t_s = self._age_clock(t_s, pose)
        # Forget by distance (out of reach), by age (unconfirmed points, and confirmed ones
        # far from the chair) and by evidence (a beam looking through).
        if len(self._points):
            dist = np.hypot(self._points[:, 0] - pose[0], self._points[:, 1] - pose[1])
            keep = (self._times >= t_s - self.memory_s) | (self._confirmed & (dist <= self.hold_within_m))
            self._keep(keep & (dist <= self.forget_beyond_m))
        if len(self._points):
            body = self._to_body(pose, self._points)
            seen_through = np.zeros(len(body), dtype=bool)
            confirm = np.zeros(len(body), dtype=bool)
            for mount, range_m in zip(sonars, ranges_m):
                if range_m is not None and not math.isfinite(range_m):
                    continue
                reach = (self.max_range_m * 2.0 if range_m is None else range_m) - self.clear_margin_m
                dx, dy = body[:, 0] - mount.x, body[:, 1] - mount.y
                rho = np.hypot(dx, dy)
                off = np.abs(np.remainder(np.arctan2(dy, dx) - mount.theta + math.pi, math.tau) - math.pi)
                sx, sy, sth = self._sensor_pose(pose, mount)
                # A beam that hears nothing at a point clears it only when it looks at it from
                # about where it was heard: a face that echoed back along one line of sight
                # reflects a beam from far off that line away (specular), so silence from
                # there is no evidence that the point is empty.
                ox = self._points[:, 0] - self._origins[:, 0]
                oy = self._points[:, 1] - self._origins[:, 1]
                nx, ny = self._points[:, 0] - sx, self._points[:, 1] - sy
                cos_view = (ox * nx + oy * ny) / np.maximum(np.hypot(ox, oy) * np.hypot(nx, ny), 1e-9)
                similar = cos_view >= self._cos_same_view
                seen_through |= (off <= 0.8 * mount.half_angle) & (rho < reach) & similar
                if range_m is not None and range_m <= self.max_range_m:
                    moved = (np.hypot(self._origins[:, 0] - sx, self._origins[:, 1] - sy) > self.new_view_m) | (
                        np.abs(np.remainder(self._origins[:, 2] - sth + math.pi, math.tau) - math.pi)
                        > self.new_view_rad)
                    confirm |= (off <= mount.half_angle) & (np.abs(rho - range_m) <= self.confirm_m) & moved
            self._confirmed = self._confirmed | (confirm & ~seen_through)
            self._keep(~seen_through)
        skip = explained if explained is not None else [False] * len(self.sonars)
        new = [(i, m, echo_arc(m, r)) for i, (m, r, known) in enumerate(zip(sonars, ranges_m, skip))
               if r is not None and math.isfinite(r) and r <= self.max_range_m and not known]
        if new:
            arcs = np.concatenate([arc for _, _, arc in new])
            origins = np.concatenate([np.tile(self._sensor_pose(pose, m), (len(arc), 1)) for _, m, arc in new])
            self._source = np.concatenate([self._source] + [np.full(len(arc), i) for i, _, arc in new])
            self._points = np.concatenate([self._points, self._to_world(pose, arcs)])
            self._times = np.concatenate([self._times, np.full(len(arcs), t_s)])
            self._confirmed = np.concatenate([self._confirmed, np.zeros(len(arcs), dtype=bool)])
            self._origins = np.concatenate([self._origins, origins])
            # A parked chair hears the same arcs every cycle: keep one point (the newest)
            # per DEDUP_M cell, so the memory (and every check over it) stays bounded; the
            # cell stays confirmed when any point merged into it was.
            keys = np.floor(self._points / DEDUP_M).astype(np.int64)
            flat = keys[:, 0] * 1_000_003 + keys[:, 1]
            cells, last, inverse = np.unique(flat[::-1], return_index=True, return_inverse=True)
            any_confirmed = np.zeros(len(cells), dtype=bool)
            np.logical_or.at(any_confirmed, inverse, self._confirmed[::-1])
            order = np.argsort(len(flat) - 1 - last)
            keep_idx = (len(flat) - 1 - last)[order]
            self._keep(keep_idx)
            self._confirmed = any_confirmed[order]

    def sector_ranges(self, pose: Sequence[float], sectors: Sequence[int], front_half_angle_rad: float = 0.35,
                      ) -> list[float | None]:
        """For the left, front, right sensors (indices): the nearest remembered point of each sector.

        A point belongs to the front sector when its bearing from the front
        sensor is within +/- front_half_angle_rad, else to the left or the
        right one; its range is its distance from that sector's sensor.
        """
        out: list[float | None] = [None] * len(sectors)
        body = self.points_body(pose)
        if not len(body):
            return out
        # only what these sensors heard: the paper's avoidance reads its own three sensors
        # (a corner ranger's echo of a door jamb would turn the chair inside the door)
        body = body[np.isin(self._source, list(sectors))]
        left, front, right = (self.sonars[i] for i in sectors)
        ahead = body[:, 0] > front.x - AHEAD_SLACK_M  # points beside the chair do not steer it
        bearing = np.arctan2(body[:, 1] - front.y, body[:, 0] - front.x)
        for slot, mount, mask in (
            (0, left, ahead & (bearing > front_half_angle_rad)),
            (1, front, ahead & (np.abs(bearing) <= front_half_angle_rad)),
            (2, right, ahead & (bearing < -front_half_angle_rad)),
        ):
            if mask.any():
                out[slot] = float(np.hypot(body[mask, 0] - mount.x, body[mask, 1] - mount.y).min())
        return out
