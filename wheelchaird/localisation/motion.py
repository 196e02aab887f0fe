"""Each particle's own odometry: the differential-drive step with its wheel and track scale factors, sampled.

A particle carries (x, y, theta, s_left, s_right, s_track). One encoder step
of measured wheel speeds (v_left, v_right) over dt moves it by eq. 1 (heading
at mid-step) with its own wheels: left travel v_left*dt*s_left, right
v_right*dt*s_right, track track_m*s_track, each wheel's travel perturbed by a
random error (`odometry_sd_rel` of it plus `odometry_sd_abs_m`). The scale
factors random-walk slowly, by `scale_walk_sd` per square root of a metre
travelled, so the cloud keeps exploring calibrations after resampling.
"""

from __future__ import annotations

import numpy as np

from wheelchaird.localisation.pf_settings import PfParams

# Columns of the particle array.
X, Y, TH, SL, SR, ST = range(6)


def sample_motion(particles: np.ndarray, v_left_m_s: float, v_right_m_s: float, dt_s: float, track_m: float,
                  params: PfParams, rng: np.random.Generator) -> None:
    """Move every particle (N, 6) in place by one measured wheel step."""
    n = len(particles)
    base_l, base_r = v_left_m_s * dt_s, v_right_m_s * dt_s
    noise = rng.standard_normal((n, 2))
    sd_l = params.odometry_sd_rel * abs(base_l) + params.odometry_sd_abs_m * (base_l != 0.0)
    sd_r = params.odometry_sd_rel * abs(base_r) + params.odometry_sd_abs_m * (base_r != 0.0)
    # both wheels at once: column 0 the left wheel's travel, column 1 the right's
    wheels = particles[:, SL:SR + 1] * np.array([base_l, base_r])
    noise *= np.array([sd_l, sd_r])
    wheels += noise
    dl, dr = wheels[:, 0], wheels[:, 1]
    ds = dl + dr
    ds *= 0.5
    dth = np.subtract(dr, dl)
    dth /= track_m * particles[:, ST]
    mid = 0.5 * dth
    mid += particles[:, TH]
    heading = np.cos(mid)
    heading *= ds
    particles[:, X] += heading
    np.sin(mid, out=heading)
    heading *= ds
    particles[:, Y] += heading
    dth += particles[:, TH]
    dth += np.pi
    np.remainder(dth, 2.0 * np.pi, out=dth)
    dth -= np.pi
    particles[:, TH] = dth
    travel = 0.5 * (abs(base_l) + abs(base_r))
    if travel > 0.0 and params.scale_walk_sd > 0.0:
        walk = rng.standard_normal((n, 3))
        walk *= params.scale_walk_sd * np.sqrt(travel)
        particles[:, SL:ST + 1] += walk
