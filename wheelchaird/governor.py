"""The safety governor: the last stage before the wire, whatever the controller said.

Order of the checks, each on the pair (left, right) in m/s:
1. anything non-finite (NaN, inf) in the command or in a range that is used: zero;
2. wheel speed limit: each wheel clipped to +/- max_wheel_speed_m_s, keeping the
   ratio of the two (so a clipped turn stays the same turn, only slower);
3. acceleration limit per wheel: the change from the previous command is at
   most max_accel_m_s2 * period_s, the ramp the CB405 applies itself (its
   ACCEL_LIMIT), so a command is always one the wheels can follow in a period;
4. the obstacle check: the command is scaled down (75 ... 15 %) to the fastest
   speed at which no point that may be an obstacle lies where the footprint
   goes, and zeroed when none is clear. "Where the footprint goes": swept along
   the commanded motion over its stopping travel (stop_distance_m + a period
   + braking, `SweptRegion`), and along the ramp the wheels really follow
   from the previous command (`Governor.ramp_trajectory`). "Points": every
   echo's arc across its beam, the arcs of recent echoes kept in the odometry
   frame (`EchoMemory`, aged only while the chair moves), and the map's walls
   at the estimated pose (given by the daemon with the remembered points).
   The daemon's escape motions (slow turns, reversals) go through `apply` too
   (its `moving`: judged from the motion the wheels are really in).

A zero command is sent as zero at once: the board ramps the wheels down at
its ACCEL_LIMIT, and waiting a period to ask for the stop would only add a
period of travel. docs/safety.md has the reasoning and the figures.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Footprint:
    """The chair's rectangle in the body frame (x forward, y left, origin mid-axle)."""

    length: float
    width: float
    axle_to_back: float

    @property
    def front_x(self) -> float:
        return self.length - self.axle_to_back

    @property
    def back_x(self) -> float:
        return -self.axle_to_back

    def corners(self) -> np.ndarray:
        half = self.width / 2.0
        return np.array(
            [[self.front_x, half], [self.front_x, -half], [self.back_x, half], [self.back_x, -half]]
        )


@dataclass(frozen=True)
class SonarMount:
    """One ranger's pose in the body frame and its beam half-angle (rad)."""

    x: float
    y: float
    theta: float
    half_angle: float


@dataclass(frozen=True)
class GovernorSettings:
    """The governor's limits (SI units)."""

    max_wheel_speed_m_s: float = 0.25
    max_accel_m_s2: float = 0.25
    stop_distance_m: float = 0.25
    lateral_margin_m: float = 0.05
    period_s: float = 1.0


@dataclass(frozen=True)
class GovernorResult:
    """What goes on the wire, and why it differs from what was asked (if it does)."""

    left_m_s: float
    right_m_s: float
    reason: str | None = None  # "non-finite", "obstacle sensor <i>", "speed limit", "accel limit"
    stopped: bool = False


# Samples along the beam's arc and along the travel; the arc of a 15 degree
# half-angle beam at 0.3 m is 16 cm long, so 9 samples are < 2 cm apart, and
# the swept footprint is tested every stop_distance/16 (< 2 cm) of travel.
_ARC_SAMPLES = 9
_TRAVEL_SAMPLES = 16
_EPS_SPEED = 1e-4
# Step and length of the simulated ramp (`Governor.ramp_trajectory`): 50 ms, at most 4 s.
_RAMP_DT_S = 0.05
_RAMP_MAX_STEPS = 80
# Fractions of the commanded speed tried, fastest first, before the governor gives up and stops.
_SCALES = (1.0, 0.75, 0.5, 0.3, 0.15)
# Motions kept for the next check of the same command, and the slack of the "near the
# path" test (m): far above any rounding of body-frame coordinates, far below any clearance.
_PATHS_KEPT = 64
_REACH_SLACK_M = 1e-6


class SweptRegion:
    """The part of the plane the footprint would cover over the next stop distance.

    For a command (v, omega) the chair moves on a circle (or a line). A point p
    (body frame, now) is hit if, for some time tau in [0, tau_max], p seen from
    the chair's future pose lies inside the footprint widened sideways by the
    margin. tau_max is the time in which the fastest point of the footprint
    travels stop_distance_m. This one rule gives the three cases of the design:
    straight ahead it is the corridor |y| <= width/2 + margin, front edge <= x <=
    front edge + stop distance; straight back the same behind the chair; on the
    spot, the arcs that the corners sweep.

    Computed once per command and travel (`path`, kept for the cycle's few
    commands), and only for the points near enough to the path to be reached:
    a point farther than the footprint's half-diagonal from every sampled pose
    cannot lie inside it (`near_path`), whatever the rounding.
    """

    def __init__(self, footprint: Footprint, track_m: float, stop_distance_m: float, margin_m: float) -> None:
        self.footprint = footprint
        self.track_m = track_m
        self.stop_distance_m = stop_distance_m
        self.margin_m = margin_m
        self._shape: tuple[object, ...] = ()
        self._paths: dict[tuple[float, float, float | None], _Path | None] = {}
        self._fastest: dict[tuple[float, float], float] = {}  # (a signed zero gives the same speed)

    def _geometry(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The corners widened sideways by the margin (x, y) and the widened half-diagonal;
        rebuilt when the footprint, the track, the stop distance or the margin changed."""
        shape = self._shape
        if not shape or shape[0] is not self.footprint or shape[1:] != (self.track_m, self.stop_distance_m, self.margin_m):
            shape = (self.footprint, self.track_m, self.stop_distance_m, self.margin_m)
            corners = self.footprint.corners()
            corners[:, 1] = np.sign(corners[:, 1]) * (np.abs(corners[:, 1]) + self.margin_m)
            fp = self.footprint
            reach = math.hypot(max(abs(fp.front_x), abs(fp.back_x)), fp.width / 2.0 + self.margin_m)
            self._corners = (corners[:, 0].copy(), corners[:, 1].copy(), reach)
            self._paths = {}
            self._fastest = {}
            self._shape = shape
        return self._corners

    def fastest_point_m_s(self, left_m_s: float, right_m_s: float) -> float:
        """Speed of the footprint's fastest point (one of its widened corners) for this command
        (kept for the cycle's few commands: `travel_m` and `path` both ask it of each)."""
        cx, cy, _ = self._geometry()  # (a changed shape forgets the kept speeds with the paths)
        key = (left_m_s, right_m_s)
        fastest = self._fastest.get(key)
        if fastest is None:
            v = (left_m_s + right_m_s) / 2.0
            omega = (right_m_s - left_m_s) / self.track_m
            # speed of each corner: |(v - omega*y, omega*x)|; the fastest point of a
            # rectangle on a rigid motion is one of its corners
            fastest = float(np.hypot(v - omega * cy, omega * cx).max())
            if len(self._fastest) >= _PATHS_KEPT:
                self._fastest.clear()
            self._fastest[key] = fastest
        return fastest

    def path(self, left_m_s: float, right_m_s: float, travel_m: float | None = None) -> _Path | None:
        """The sampled future poses of this motion over `travel_m` (default: the stop distance) of
        travel of the fastest footprint point; None when the footprint does not move."""
        self._geometry()
        key = (left_m_s, right_m_s, travel_m)
        if key in self._paths:
            return self._paths[key]
        fastest = self.fastest_point_m_s(left_m_s, right_m_s)
        found: _Path | None = None
        if not fastest < _EPS_SPEED:
            v = (left_m_s + right_m_s) / 2.0
            omega = (right_m_s - left_m_s) / self.track_m
            tau_max = (self.stop_distance_m if travel_m is None else travel_m) / fastest
            taus = _linspace_from_zero(tau_max)
            theta = omega * taus
            if abs(omega) < 1e-9:
                xs = v * taus
                ys = np.zeros_like(taus)
            else:
                radius = v / omega
                xs = radius * np.sin(theta)
                ys = radius * (1.0 - np.cos(theta))
            found = _Path(xs, ys, np.cos(theta), np.sin(theta))
        if len(self._paths) >= _PATHS_KEPT:
            self._paths.clear()
        self._paths[key] = found
        return found

    def hits(self, left_m_s: float, right_m_s: float, points: np.ndarray, travel_m: float | None = None) -> np.ndarray:
        """For each point (N x 2, body frame now), whether the motion would reach it within
        `travel_m` of travel of the fastest footprint point (default: the stop distance)."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        hit = np.zeros(len(points), dtype=bool)
        if not len(points):
            return hit
        found = self.path(left_m_s, right_m_s, travel_m)
        if found is None:
            return hit
        fp = self.footprint
        near = found.near_path(points, self._geometry()[2])
        if not near.any():
            return hit
        # Two ways to be hit, each by a point that is not already there now:
        # the footprint itself reaches it (a contact within the stop distance,
        # e.g. a corner swinging into a jamb), or the footprint widened by the
        # margin (sideways only) does (the corridor's clearance). A point beside
        # the chair inside the margin band stays beside it going straight: not a hit.
        boxes = [(fp.back_x, fp.front_x, fp.width / 2.0 + margin) for margin in (0.0, self.margin_m)]
        hit[near] = found.meets(points[near, 0], points[near, 1], boxes)
        return hit


class _Path:
    """Sampled poses of a motion (body frame now): positions, the cosine and sine of the heading,
    and the box round the positions."""

    def __init__(self, xs: np.ndarray, ys: np.ndarray, c: np.ndarray, s: np.ndarray) -> None:
        self.xs, self.ys, self.c, self.s = xs, ys, c, s
        self.box = (float(xs.min()), float(xs.max()), float(ys.min()), float(ys.max()))

    def near_path(self, points: np.ndarray, reach_m: float) -> np.ndarray:
        """Which points lie within the box of the sampled positions widened by `reach_m` (+ 1 um for
        the rounding): the others are farther than `reach_m` from every pose, so outside a footprint
        whose half-diagonal that is, at every pose (comparisons with NaN are false: not near)."""
        r = reach_m + _REACH_SLACK_M
        x0, x1, y0, y1 = self.box
        x, y = points[:, 0], points[:, 1]
        return (x >= x0 - r) & (x <= x1 + r) & (y >= y0 - r) & (y <= y1 + r)

    def meets(self, px: np.ndarray, py: np.ndarray, boxes: Sequence[tuple[float, float, float]]) -> np.ndarray:
        """For each point (px, py; body frame now), whether some sampled pose puts it inside one of
        `boxes` (back x, front x, half width: rectangles in the body frame) that is not round it
        now: a box already round a point at the start does not meet it."""
        # p in the future body frame: R(-theta) (p - [x, y])
        dx = px[None, :] - self.xs[:, None]
        dy = py[None, :] - self.ys[:, None]
        c = self.c[:, None]
        s = self.s[:, None]
        fx = c * dx + s * dy
        fy = np.abs(-s * dx + c * dy)
        ay = np.abs(py)
        met = np.zeros(len(px), dtype=bool)
        for back, front, half in boxes:
            now = (px >= back) & (px <= front) & (ay <= half)
            met |= ((fx >= back) & (fx <= front) & (fy <= half)).any(axis=0) & ~now
        return met


_STEPS = np.arange(0, _TRAVEL_SAMPLES + 1, dtype=float)
_STEPS.flags.writeable = False


def _linspace_from_zero(stop: float) -> np.ndarray:
    """`np.linspace(0.0, stop, _TRAVEL_SAMPLES + 1)`, its very floats, without its generic set-up."""
    step = stop / _TRAVEL_SAMPLES
    y = (_STEPS / _TRAVEL_SAMPLES) * stop if step == 0 else _STEPS * step  # numpy's denormal case
    y += 0.0
    y[-1] = stop
    return y


def echo_arc(mount: SonarMount, range_m: float, samples: int = _ARC_SAMPLES) -> np.ndarray:
    """The points (body frame) where an echo at range_m could come from: its arc in the beam."""
    return echo_arcs([mount], [range_m], samples)


def _spread(half_angle: float, samples: int) -> np.ndarray:
    key = (half_angle, samples)
    spread = _SPREADS.get(key)
    if spread is None:
        if len(_SPREADS) >= 64:
            _SPREADS.clear()
        spread = _SPREADS[key] = np.linspace(-half_angle, half_angle, samples)
    return spread


_SPREADS: dict[tuple[float, int], np.ndarray] = {}


def echo_arcs(mounts: Sequence[SonarMount], ranges_m: Sequence[float], samples: int = _ARC_SAMPLES) -> np.ndarray:
    """`echo_arc` of each (mount, range) pair, one after the other ((len x samples) x 2)."""
    if not len(mounts):
        return np.zeros((0, 2))
    angles = np.array([m.theta for m in mounts])[:, None] + np.array([_spread(m.half_angle, samples) for m in mounts])
    r = np.array(ranges_m, dtype=float)[:, None]
    out = np.empty((angles.size, 2))
    out[:, 0] = (np.array([m.x for m in mounts])[:, None] + r * np.cos(angles)).ravel()
    out[:, 1] = (np.array([m.y for m in mounts])[:, None] + r * np.sin(angles)).ravel()
    return out


class Governor:
    """Stateful (it remembers the previous command for the acceleration limit)."""

    def __init__(
        self,
        settings: GovernorSettings,
        footprint: Footprint,
        track_m: float,
        sonars: Sequence[SonarMount],
    ) -> None:
        self.settings = settings
        self.sonars = list(sonars)
        self.region = SweptRegion(footprint, track_m, settings.stop_distance_m, settings.lateral_margin_m)
        self.previous = (0.0, 0.0)
        # Seconds from the poll the checks are placed by until the command reaches the board (the
        # daemon sets the cycle's measured latency): the wheels go on at `previous` meanwhile.
        self.command_delay_s = 0.0
        # An echo farther than this from its sensor cannot reach the swept region.
        self._relevant_m = self.travel_m(settings.max_wheel_speed_m_s, settings.max_wheel_speed_m_s) + footprint.length + footprint.width

    def reset(self, left_m_s: float = 0.0, right_m_s: float = 0.0) -> None:
        """Forget the ramp (after a stop, a fault or manual driving: start from what the wheels do)."""
        left = left_m_s if math.isfinite(left_m_s) else 0.0
        right = right_m_s if math.isfinite(right_m_s) else 0.0
        self.previous = (left, right)

    def _zero(self, reason: str) -> GovernorResult:
        self.previous = (0.0, 0.0)
        return GovernorResult(0.0, 0.0, reason, stopped=True)

    def ramp_trajectory(self, command: tuple[float, float], hold_steps: int | None = None) -> np.ndarray:
        """Poses (M x 3, body frame now) the chair really goes through: the wheels ramp at the
        acceleration limit from the previous command (where the board's ramp has taken them by
        now) towards `command` for one period, then brake to a stop; before that, for
        `command_delay_s` (in whole 50 ms steps), they hold the previous command: the command
        reaches the board that much after the poll the points are placed by."""
        return self._poses(self._ramp_steps(command), self._delay_steps() if hold_steps is None else hold_steps)

    def _ramp_steps(self, command: tuple[float, float]) -> list[tuple[float, float, float]]:
        """Each 50 ms step of the ramp from the previous command towards `command` (for one period),
        then to rest, as (v dt, w dt / 2, w dt): what `_poses` adds up, the products as the step by
        step simulation had them ((v * dt) * cos, (0.5 * w) * dt, w * dt)."""
        s = self.settings
        a_step = s.max_accel_m_s2 * _RAMP_DT_S
        two_track = 2.0 * self.region.track_m
        period, dt = s.period_s, _RAMP_DT_S
        cl, cr = command
        vl, vr = self.previous
        steps = []
        t = 0.0
        for _ in range(_RAMP_MAX_STEPS):
            # the target: the command for one period, then rest; each wheel moves towards it by
            # at most a_step: min(max(target, lo), hi) written out (the same floats, signed zeros too)
            if t < period:
                tl, tr = cl, cr
            else:
                if vl == 0.0 and vr == 0.0:
                    break
                tl = tr = 0.0
            lo = vl - a_step
            m = lo if lo > tl else tl
            hi = vl + a_step
            nl = hi if hi < m else m
            lo = vr - a_step
            m = lo if lo > tr else tr
            hi = vr + a_step
            nr = hi if hi < m else m
            w = ((vr + nr) - (vl + nl)) / two_track
            steps.append(((vl + nl + vr + nr) / 4.0 * dt, 0.5 * w * dt, w * dt))
            vl, vr = nl, nr
            t += dt
        return steps

    def _poses(self, steps: list[tuple[float, float, float]], hold_steps: int) -> np.ndarray:
        """The poses (M x 3) from rest at the origin through `hold_steps` steps at the previous command
        (none when that is a standstill), then `steps` (`_ramp_steps`): midpoint heading, step by step."""
        cos, sin = math.cos, math.sin
        dt = _RAMP_DT_S
        vl, vr = self.previous
        x = y = th = 0.0
        xs, ys, ths = [0.0], [0.0], [0.0]
        if vl != 0.0 or vr != 0.0:
            # the command is still on its way: the wheels hold the previous one
            v = (vl + vr) / 2.0
            w = (vr - vl) / self.region.track_m
            held = [(v * dt, 0.5 * w * dt, w * dt)] * hold_steps
            steps = held + steps
        for v_dt, half_w_dt, w_dt in steps:
            mid = th + half_w_dt
            x += v_dt * cos(mid)
            y += v_dt * sin(mid)
            th += w_dt
            xs.append(x)
            ys.append(y)
            ths.append(th)
        return np.array([xs, ys, ths]).T

    def _delay_steps(self) -> int:
        """`command_delay_s` in whole ramp steps, rounded up (the latency varies a little from cycle
        to cycle), at most a period's; 0 for anything not a positive number."""
        delay = self.command_delay_s
        if not delay > 0.0:  # NaN too
            return 0
        return math.ceil(min(delay, self.settings.period_s) / _RAMP_DT_S)

    def _ramp_reach_m(self, command: tuple[float, float]) -> float:
        """How far from where it is now the axle's middle can get along `ramp_trajectory` (with a
        positive acceleration limit): no wheel is faster than the fastest of the ramp's start and
        its command, for the steps of one period (one more for the rounding of the time) and of
        braking from that speed (one more, and one for the rounding of the speed), at most 80
        (and the rounding of the sum of the steps' travel: far below 1e-9 of it). NaN when a speed
        is NaN: then no pose of the ramp is a number either. The steps holding the previous
        command while it is on its way come on top."""
        s = self.settings
        fastest = max(abs(self.previous[0]), abs(self.previous[1]), abs(command[0]), abs(command[1]))
        a_step = s.max_accel_m_s2 * _RAMP_DT_S
        steps = _RAMP_MAX_STEPS
        if math.isfinite(fastest) and math.isfinite(s.period_s) and a_step > 0.0:
            steps = min(steps, math.ceil(s.period_s / _RAMP_DT_S) + 1 + math.ceil(fastest / a_step) + 2)
        return fastest * _RAMP_DT_S * (steps + self._delay_steps()) * (1.0 + 1e-9)

    def ramp_contact(self, command: tuple[float, float], points: np.ndarray) -> bool:
        """Whether the footprint (widened by the margin) meets any point along `ramp_trajectory`,
        or, while the chair moves with a command delay, along the ramp without the delay too."""
        if not len(points):
            return False
        fp = self.region.footprint
        widest = self.settings.lateral_margin_m
        # The margin all round here: the pose the walls are placed by is an estimate.
        reach = math.hypot(max(abs(fp.front_x + widest), abs(fp.back_x - widest)), fp.width / 2.0 + widest)
        # only points the footprint can reach at all are worth the ramp (NaN is not near)
        if self.settings.max_accel_m_s2 > 0.0:
            bound = self._ramp_reach_m(command) + reach + _REACH_SLACK_M
            if not ((np.abs(points[:, 0]) <= bound) & (np.abs(points[:, 1]) <= bound)).any():
                return False
        steps = self._ramp_steps(command)
        hold = self._delay_steps()
        poses = self._poses(steps, hold)
        if hold and self.previous != (0.0, 0.0):
            # the delay is the last cycle's measure: the command may reach the board sooner, so the
            # ramp without it must be clear too; one test over both ramps' poses (a point is met
            # along either exactly when it is met along both together)
            poses = np.concatenate([poses, self._poses(steps, 0)])
        return self._ramp_meets(poses, points, reach)

    def _ramp_meets(self, poses: np.ndarray, points: np.ndarray, reach: float) -> bool:
        """Whether the footprint (widened by the margin) meets any point along `poses` (M x 3)."""
        fp = self.region.footprint
        widest = self.settings.lateral_margin_m
        track = _Path(poses[:, 0], poses[:, 1], np.cos(poses[:, 2]), np.sin(poses[:, 2]))
        near = track.near_path(points, reach)
        if not near.any():
            return False
        # the footprint itself, then widened by the margin all round
        boxes = [(fp.back_x - margin, fp.front_x + margin, fp.width / 2.0 + margin) for margin in (0.0, widest)]
        return bool(track.meets(points[near, 0], points[near, 1], boxes).any())

    def travel_m(self, left_m_s: float, right_m_s: float) -> float:
        """How far the fastest footprint point may go before the chair can have stopped:
        a period at this speed, then braking at the acceleration limit, plus the stop distance."""
        s = self.settings
        v = self.region.fastest_point_m_s(left_m_s, right_m_s)
        return s.stop_distance_m + v * s.period_s + v * v / (2.0 * s.max_accel_m_s2)

    def _echoes(self, ranges_m: Sequence[float | None], explained: Sequence[bool] | None,
                mounts: Sequence[SonarMount] | None) -> tuple[list[int], np.ndarray]:
        """The sensors whose echo may lie in a swept region (read, near enough, not explained by the
        map), and their arcs one after the other (`_ARC_SAMPLES` rows each)."""
        skip = explained if explained is not None else [False] * len(self.sonars)
        sonars = self.sonars if mounts is None else mounts
        used = [(i, m, r) for i, (m, r, known) in enumerate(zip(sonars, ranges_m, skip))
                if r is not None and not r > self._relevant_m and not known]
        return [i for i, _, _ in used], echo_arcs([m for _, m, _ in used], [r for _, _, r in used])  # type: ignore[misc]

    def obstacle(self, left_m_s: float, right_m_s: float, ranges_m: Sequence[float | None],
                 travel_m: float | None = None, explained: Sequence[bool] | None = None,
                 mounts: Sequence[SonarMount] | None = None) -> int | None:
        """The index of a sensor whose echo lies in the swept region, or None. An echo the map
        `explained` is skipped: the mapped surface it came from is among the remembered points
        (the walls), exactly placed, where the echo's arc spreads across the whole beam."""
        used, arcs = self._echoes(ranges_m, explained, mounts)
        return self._first_hit(used, self.region.hits(left_m_s, right_m_s, arcs, travel_m))

    @staticmethod
    def _first_hit(used: Sequence[int], hit: np.ndarray) -> int | None:
        """The first of the sensors `used` one of whose arc's points is hit (arcs first in `hit`)."""
        if not len(used):
            return None
        per = hit[: len(used) * _ARC_SAMPLES].reshape(len(used), _ARC_SAMPLES).any(axis=1)
        return used[int(np.argmax(per))] if per.any() else None

    def apply(
        self,
        left_m_s: float,
        right_m_s: float,
        ranges_m: Sequence[float | None],
        remembered: np.ndarray | None = None,
        explained: Sequence[bool] | None = None,
        mounts: Sequence[SonarMount] | None = None,
        moving: tuple[float, float] | None = None,
    ) -> GovernorResult:
        """The command to write this period, given the controller's wish, the latest ranges, the
        remembered echo points (body frame, see `EchoMemory`, with the map's walls) and which
        ranges the map explains (their surfaces are among `remembered`). `mounts`: where each
        sensor was (body frame now) when its reading was fired, if not where it is mounted.

        `moving`: the command the wheels are ramping to, when it is not the previous one this
        governor passed (a non-finite speed: rest, as `reset`). For a motion tried after a refusal
        (the escape's moves, the gather turn): the refusal's zero reset the ramp to rest while the
        board still ramps the wheels to the command sent before, so each trial is judged from
        that real motion. Either way the result is the previous command of the next call."""
        if moving is not None:
            self.reset(*moving)
        s = self.settings
        if not (math.isfinite(left_m_s) and math.isfinite(right_m_s)):
            return self._zero("non-finite command")
        if any(r is not None and not math.isfinite(r) for r in ranges_m):
            return self._zero("non-finite range")
        # a NaN point or sensor pose is "not near" every test below: it must stop the chair instead
        if remembered is not None and len(remembered) and not np.isfinite(remembered).all():
            return self._zero("non-finite remembered point")
        if mounts is not None and not all(
                math.isfinite(m.x) and math.isfinite(m.y) and math.isfinite(m.theta) and math.isfinite(m.half_angle)
                for m in mounts):
            return self._zero("non-finite sensor pose")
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
            used, arcs = self._echoes(ranges_m, explained, mounts)
            known = [arcs]
            has_memory = remembered is not None and len(remembered) > 0
            if has_memory:
                known.append(np.asarray(remembered, dtype=float).reshape(-1, 2))
            # the live echoes' arcs first, then the remembered points: each check over all at once
            points = np.concatenate(known) if has_memory else arcs
            for scale in _SCALES:
                l, r = left_m_s * scale, right_m_s * scale
                hit = self.region.hits(l, r, points, self.travel_m(l, r))
                blocked = self._first_hit(used, hit)
                if blocked is None and has_memory and hit[len(arcs):].any():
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


# A cycle in which the chair moved less than this did not age the remembered echoes.
MOVED_M = 0.01
MOVED_RAD = 0.01
# Remembered points closer together than this are one point (m).
DEDUP_M = 0.02
# A remembered point steers the switch and the avoidance only when it lies ahead of the
# front edge less this (m): one beside the chair is where no beam of the paper's layout
# looks, and steering away from it turns the chair into whatever is on its other side
# (the governor already keeps the chair from turning into it).
AHEAD_SLACK_M = 0.1


class EchoMemory:
    """Recent echoes kept in the odometry frame, so an obstacle that left every beam is not forgotten.

    The sonars are sparse: a carton seen ahead at 0.9 m leaves the narrow
    front beam as the chair closes in, and nothing sees the chair's front
    corners up close. So each echo's arc (where it could have come from) is
    remembered in the odometry frame (dead reckoning is exact enough over a
    few metres), and forgotten point by point as soon as a later beam looks
    through it (the sensor reads farther than the point: that part of the arc
    was empty). What is left is checked by the governor like a live echo, and
    fed to the switch and the avoidance controller as the range of the sector
    it lies in.

    An arc is where the echo *may* have come from: one point of it is the
    obstacle, the rest is usually empty air. A point that a second echo, heard
    from another place, puts at the same spot (within `confirm_m`) is
    *confirmed*: two views agree that something is there (triangulation of
    sonar arcs). Confirmed points near the chair (within `hold_within_m`) never
    age: only a beam looking through them clears them, so a real obstacle in a
    blind sector beside the chair cannot be forgotten while the chair
    manoeuvres next to it (paper-exp1 seed 108 collided that way when every
    point aged). Unconfirmed points, the arcs' empty spread, age out after
    `memory_s` seconds of motion, as do points far from the chair, so one
    echo's spread cannot block a route for good.
    """

    def __init__(self, sonars: Sequence[SonarMount], memory_s: float = 30.0, max_range_m: float = 1.5,
                 clear_margin_m: float = 0.05, hold_within_m: float = 1.6, confirm_m: float = 0.06,
                 new_view_m: float = 0.1, new_view_rad: float = 0.15, same_view_rad: float = 0.35) -> None:
        self.sonars = list(sonars)
        self.memory_s = memory_s
        self.max_range_m = max_range_m
        self.clear_margin_m = clear_margin_m
        self.hold_within_m = hold_within_m
        self.confirm_m = confirm_m
        # A second echo confirms a point only when heard from a sensor pose this different
        # from the one that put it there: the same view again says nothing new about where
        # on its arc the obstacle is.
        self.new_view_m = new_view_m
        self.new_view_rad = new_view_rad
        self.forget_beyond_m = 4.0
        self._cos_same_view = math.cos(same_view_rad)
        self.reset()
        # The age clock runs only while the chair moves: a parked chair keeps what it
        # heard (an obstacle next to it does not vanish because the chair waited).
        self._clock_s = 0.0

    def __len__(self) -> int:
        return len(self._points)

    @property
    def confirmed(self) -> np.ndarray:
        """Which points (in the order of `points_body`) two views agree on."""
        return self._confirmed.copy()

    def reset(self) -> None:
        self._points = np.zeros((0, 2))
        self._times = np.zeros(0)
        self._confirmed = np.zeros(0, dtype=bool)
        self._origins = np.zeros((0, 3))  # the sensor's pose (odometry frame) that heard each point
        self._source = np.zeros(0, dtype=np.int64)  # the index of the sensor that heard it
        self._last: tuple[float, tuple[float, float, float]] | None = None

    def _age_clock(self, t_s: float, pose: Sequence[float]) -> float:
        """Seconds of motion so far: time passes for the memory only in cycles the chair moved."""
        here = (float(pose[0]), float(pose[1]), float(pose[2]))
        if self._last is not None:
            t0, p0 = self._last
            moved = math.hypot(here[0] - p0[0], here[1] - p0[1]) > MOVED_M or abs(
                math.remainder(here[2] - p0[2], math.tau)) > MOVED_RAD
            if moved:
                self._clock_s += max(t_s - t0, 0.0)
        self._last = (t_s, here)
        return self._clock_s

    @staticmethod
    def _to_world(pose: Sequence[float], body: np.ndarray) -> np.ndarray:
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        bx, by = body[:, 0], body[:, 1]
        world = np.empty((len(body), 2))
        world[:, 0] = x + c * bx - s * by
        world[:, 1] = y + s * bx + c * by
        return world

    @staticmethod
    def _to_body(pose: Sequence[float], world: np.ndarray) -> np.ndarray:
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        dx, dy = world[:, 0] - x, world[:, 1] - y
        body = np.empty((len(world), 2))
        body[:, 0] = c * dx + s * dy
        body[:, 1] = -s * dx + c * dy
        return body

    def _keep(self, mask: np.ndarray) -> None:
        self._points, self._times = self._points[mask], self._times[mask]
        self._confirmed, self._origins = self._confirmed[mask], self._origins[mask]
        self._source = self._source[mask]

    @staticmethod
    def _sensor_poses(pose: Sequence[float], mounts: Sequence[SonarMount]) -> list[tuple[float, float, float]]:
        """Each mount's pose in the frame `pose` is given in (the heading's cosine and sine taken once)."""
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(th), math.sin(th)
        return [(x + c * m.x - s * m.y, y + s * m.x + c * m.y, th + m.theta) for m in mounts]

    def update(self, t_s: float, pose: Sequence[float], ranges_m: Sequence[float | None],
               explained: Sequence[bool] | None = None, mounts: Sequence[SonarMount] | None = None) -> None:
        """Forget what the current beams see through, confirm what they hear again from a new
        place, then remember the current echoes (except those `explained` by the map: the
        governor checks the map's walls anyway). `mounts`: where each sensor was (body frame
        at `pose`) when its reading was fired, if not where it is mounted.

        Every sensor's test is one row of the same arrays (sensor x point): the same floats
        and the same verdicts as one sensor after the other, in a tenth of the calls."""
        sonars = self.sonars if mounts is None else list(mounts)
        if not all(math.isfinite(v) for v in pose):
            self.reset()
            return
        t_s = self._age_clock(t_s, pose)
        # Forget by distance (out of reach), by age (unconfirmed points, and confirmed ones
        # far from the chair) and by evidence (a beam looking through): one mask for all three
        # (what a beam does to a point does not depend on the others).
        if len(self._points):
            dist = np.hypot(self._points[:, 0] - pose[0], self._points[:, 1] - pose[1])
            keep = ((self._times >= t_s - self.memory_s) | (self._confirmed & (dist <= self.hold_within_m))) & (
                dist <= self.forget_beyond_m)
            looked = self._look(pose, sonars, ranges_m)
            if looked is not None:
                seen_through, confirm = looked
                self._confirmed = self._confirmed | (confirm & ~seen_through)
                keep &= ~seen_through
            self._keep(keep)
        skip = explained if explained is not None else [False] * len(self.sonars)
        new = [(i, m, r) for i, (m, r, known) in enumerate(zip(sonars, ranges_m, skip))
               if r is not None and math.isfinite(r) and r <= self.max_range_m and not known]
        if new:
            arcs = echo_arcs([m for _, m, _ in new], [r for _, _, r in new])  # type: ignore[misc]
            origins = np.repeat(np.array(self._sensor_poses(pose, [m for _, m, _ in new])), _ARC_SAMPLES, axis=0)
            self._source = np.concatenate([self._source, np.repeat(np.array([i for i, _, _ in new]), _ARC_SAMPLES)])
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
            any_confirmed[inverse[self._confirmed[::-1]]] = True
            order = np.argsort(len(flat) - 1 - last)
            keep_idx = (len(flat) - 1 - last)[order]
            self._keep(keep_idx)
            self._confirmed = any_confirmed[order]

    def _look(self, pose: Sequence[float], sonars: Sequence[SonarMount], ranges_m: Sequence[float | None],
              ) -> tuple[np.ndarray, np.ndarray] | None:
        """Which points a beam looks through (from about where they were heard), and which a beam
        hears again from a new place; one row per sensor with a usable reading (None: none has)."""
        used = [(m, r) for m, r in zip(sonars, ranges_m) if r is None or math.isfinite(r)]
        if not used:
            return None
        rows = []
        for (m, r), at in zip(used, self._sensor_poses(pose, [m for m, _ in used])):
            # what the beam reaches: its range less the margin, or twice the range limit when silent;
            # the range an echo confirms points at (NaN: none, the beam heard nothing near enough)
            reach = (self.max_range_m * 2.0 if r is None else r) - self.clear_margin_m
            echo = r if r is not None and r <= self.max_range_m else math.nan
            rows.append((m.x, m.y, m.theta, m.half_angle, reach, echo, *at))
        # one column (sensors x 1) per quantity
        mx, my, mth, half, reach, echo, sx, sy, sth = np.array(rows).T[:, :, None]
        body = self._to_body(pose, self._points)
        px, py = self._points[:, 0], self._points[:, 1]
        ox, oy = self._origins[:, 0], self._origins[:, 1]
        dx, dy = body[:, 0] - mx, body[:, 1] - my
        rho = np.hypot(dx, dy)
        off = np.abs(np.remainder(np.arctan2(dy, dx) - mth + math.pi, math.tau) - math.pi)
        # A beam that hears nothing at a point clears it only when it looks at it from
        # about where it was heard: a face that echoed back along one line of sight
        # reflects a beam from far off that line away (specular), so silence from
        # there is no evidence that the point is empty.
        # (each view test only where a beam could clear or confirm at all)
        through = (off <= 0.8 * half) & (rho < reach)
        if through.any():
            heard_x, heard_y = px - ox, py - oy
            nx, ny = px - sx, py - sy
            cos_view = (heard_x * nx + heard_y * ny) / np.maximum(np.hypot(heard_x, heard_y) * np.hypot(nx, ny), 1e-9)
            seen_through = (through & (cos_view >= self._cos_same_view)).any(axis=0)
        else:
            seen_through = np.zeros(len(px), dtype=bool)
        again = (off <= half) & (np.abs(rho - echo) <= self.confirm_m)
        if again.any():
            moved = (np.hypot(ox - sx, oy - sy) > self.new_view_m) | (
                np.abs(np.remainder(self._origins[:, 2] - sth + math.pi, math.tau) - math.pi) > self.new_view_rad)
            confirm = (again & moved).any(axis=0)
        else:
            confirm = np.zeros(len(px), dtype=bool)
        return seen_through, confirm

    def points_body(self, pose: Sequence[float]) -> np.ndarray:
        """The remembered points in the body frame at `pose`."""
        if not len(self._points) or not all(math.isfinite(v) for v in pose):
            return np.zeros((0, 2))
        return self._to_body(pose, self._points)

    def sector_ranges(self, pose: Sequence[float], sectors: Sequence[int], front_half_angle_rad: float = 0.35,
                      body: np.ndarray | None = None) -> list[float | None]:
        """For the left, front, right sensors (indices): the nearest remembered point of each sector.

        A point belongs to the front sector when its bearing from the front
        sensor is within +/- front_half_angle_rad, else to the left or the
        right one; its range is its distance from that sector's sensor.
        `body`: `points_body(pose)`, if the caller has it already.
        """
        out: list[float | None] = [None] * len(sectors)
        if body is None:
            body = self.points_body(pose)
        if not len(body):
            return out
        # only what these sensors heard: the paper's avoidance reads its own three sensors
        # (a corner ranger's echo of a door jamb would turn the chair inside the door)
        heard_by = self._source == sectors[0]
        for index in sectors[1:]:
            heard_by |= self._source == index
        left, front, right = (self.sonars[i] for i in sectors)
        # points beside the chair do not steer it
        body = body[heard_by & (body[:, 0] > front.x - AHEAD_SLACK_M)]
        if not len(body):
            return out
        bearing = np.arctan2(body[:, 1] - front.y, body[:, 0] - front.x)
        for slot, mount, mask in (
            (0, left, bearing > front_half_angle_rad),
            (1, front, np.abs(bearing) <= front_half_angle_rad),
            (2, right, bearing < -front_half_angle_rad),
        ):
            if mask.any():
                out[slot] = float(np.hypot(body[mask, 0] - mount.x, body[mask, 1] - mount.y).min())
        return out
