"""Sonar readings taken AGE_i ago, while the chair moved: where they were taken, and their range now.

The PIC fires its rangers one after another (about 65 ms each for an SRF08),
so with six sensors the latest reading of a channel is up to 0.4 s old when
the daemon reads it. At 0.25 m/s the chair has gone 0.1 m closer to what a
front-facing sensor heard: taken at face value, an old reading says an
obstacle is farther than it is (unsafe), and it places a wall wrongly for
the EKF. Each range is corrected by how far its sensor moved along its own
beam axis in that time, at the wheel speeds just measured:

    r_now = r - age * (v_sensor . u),  v_sensor = (v - omega * y_s, omega * x_s)

(body frame, u the beam axis (cos theta_s, sin theta_s)); the EKF and the
avoidance read these. The safety checks instead draw each echo's arc from
where its sensor *was* when it fired (`fired_from`): a jamb that has since
slipped out of the beam to the chair's side must not be drawn straight
ahead, nor an obstacle being approached farther than it is.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from wheelchaird.governor import SonarMount

# A corrected range is never less than this (m): the transducer's own ring-down floor.
MIN_RANGE_M = 0.03


def to_present(ranges_m: Sequence[float | None], ages_s: Sequence[float], mounts: Sequence[SonarMount],
               v_m_s: float, omega_rad_s: float) -> list[float | None]:
    """Each range as its sensor would read it now (None stays None)."""
    out: list[float | None] = []
    for r, age, m in zip(ranges_m, ages_s, mounts):
        if r is None or not math.isfinite(r) or not (math.isfinite(v_m_s) and math.isfinite(omega_rad_s)):
            out.append(r)
            continue
        closing = (v_m_s - omega_rad_s * m.y) * math.cos(m.theta) + omega_rad_s * m.x * math.sin(m.theta)
        out.append(max(MIN_RANGE_M, r - max(age, 0.0) * closing))
    return out


def fired_from(mounts: Sequence[SonarMount], ages_s: Sequence[float], v_m_s: float,
               omega_rad_s: float) -> list[SonarMount]:
    """Each sensor's pose when its reading was fired, in the chair's body frame *now*.

    Over the age a the chair turned by d = omega * a and moved v * a along the chord at
    half that turn; a point q of the body frame then is R(-d) (q - t) now, with
    t = v a (cos d/2, sin d/2)."""
    out = []
    for m, age in zip(mounts, ages_s):
        a = max(age, 0.0)
        if not (math.isfinite(v_m_s) and math.isfinite(omega_rad_s)) or a == 0.0:
            out.append(m)
            continue
        d = omega_rad_s * a
        tx, ty = v_m_s * a * math.cos(d / 2.0), v_m_s * a * math.sin(d / 2.0)
        qx, qy = m.x - tx, m.y - ty
        c, s = math.cos(d), math.sin(d)
        out.append(SonarMount(c * qx + s * qy, -s * qx + c * qy, m.theta - d, m.half_angle))
    return out
