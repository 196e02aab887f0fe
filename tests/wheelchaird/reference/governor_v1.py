"""The governor's ramp check as it was at 7c28927 (the command's delay held, then the ramp; each ramp
simulated and tested on its own), before it was made fast, for the tests.

Frozen on purpose: `test_governor_equivalence.py` asserts the present ramp gives the same poses and the
same contacts, bit for bit, with and without a command delay. Only the methods that changed are here.
"""

from __future__ import annotations

import math

import numpy as np

from wheelchaird import governor
from wheelchaird.governor import _RAMP_DT_S, _RAMP_MAX_STEPS, _Path


class Governor(governor.Governor):
    """The ramp simulated step by step for each of the two ramps, each tested on its own."""

    def ramp_trajectory(self, command: tuple[float, float], hold_steps: int | None = None) -> np.ndarray:
        """Poses (M x 3, body frame now) the chair really goes through: the wheels ramp at the
        acceleration limit from the previous command (where the board's ramp has taken them by
        now) towards `command` for one period, then brake to a stop; before that, for
        `command_delay_s` (in whole 50 ms steps), they hold the previous command: the command
        reaches the board that much after the poll the points are placed by."""
        s = self.settings
        a_step = s.max_accel_m_s2 * _RAMP_DT_S
        track = self.region.track_m
        period, dt = s.period_s, _RAMP_DT_S
        cos, sin = math.cos, math.sin
        cl, cr = command
        vl, vr = self.previous
        x = y = th = 0.0
        xs, ys, ths = [0.0], [0.0], [0.0]
        if vl != 0.0 or vr != 0.0:
            # the command is still on its way: the wheels hold the previous one
            for _ in range(self._delay_steps() if hold_steps is None else hold_steps):
                v = (vl + vr) / 2.0
                w = (vr - vl) / track
                mid = th + 0.5 * w * dt
                x += v * dt * cos(mid)
                y += v * dt * sin(mid)
                th += w * dt
                xs.append(x)
                ys.append(y)
                ths.append(th)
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
            v = (vl + nl + vr + nr) / 4.0
            w = ((vr + nr) - (vl + nl)) / (2.0 * track)
            mid = th + 0.5 * w * dt
            x += v * dt * cos(mid)
            y += v * dt * sin(mid)
            th += w * dt
            xs.append(x)
            ys.append(y)
            ths.append(th)
            vl, vr = nl, nr
            t += dt
        return np.array([xs, ys, ths]).T

    def ramp_contact(self, command: tuple[float, float], points: np.ndarray) -> bool:
        """Whether the footprint (widened by the margin) meets any point along `ramp_trajectory`,
        or, while the chair moves with a command delay, along the ramp without the delay too."""
        if not len(points):
            return False
        fp = self.region.footprint
        widest = self.settings.lateral_margin_m
        # The margin all round here: the pose the walls are placed by is an estimate.
        reach = math.hypot(max(abs(fp.front_x + widest), abs(fp.back_x - widest)), fp.width / 2.0 + widest)
        # (the live governor's skip of points beyond the ramp's reach is left out here: the
        # comparison then checks that skip too)
        ramps = [self.ramp_trajectory(command)]
        if self._delay_steps() and self.previous != (0.0, 0.0):
            # the delay is the last cycle's measure: the command may reach the board sooner, so the
            # ramp without it must be clear too
            ramps.append(self.ramp_trajectory(command, hold_steps=0))
        return any(self._ramp_meets(poses, points, reach) for poses in ramps)

    def _ramp_meets(self, poses: np.ndarray, points: np.ndarray, reach: float) -> bool:
        """Whether the footprint (widened by the margin) meets any point along `poses` (M x 3)."""
        fp = self.region.footprint
        widest = self.settings.lateral_margin_m
        track = _Path(poses[:, 0], poses[:, 1], np.cos(poses[:, 2]), np.sin(poses[:, 2]))
        near = track.near_path(points, reach)
        if not near.any():
            return False
        px, py = points[near, 0], points[near, 1]
        c = track.c[:, None]
        sn = track.s[:, None]
        dx = px[None, :] - track.xs[:, None]
        dy = py[None, :] - track.ys[:, None]
        fx = c * dx + sn * dy
        fy = np.abs(-sn * dx + c * dy)
        ay = np.abs(py)
        for margin in (0.0, widest):
            back, front, half = fp.back_x - margin, fp.front_x + margin, fp.width / 2.0 + margin
            now = (px >= back) & (px <= front) & (ay <= half)
            if (((fx >= back) & (fx <= front) & (fy <= half)).any(axis=0) & ~now).any():
                return True
        return False
