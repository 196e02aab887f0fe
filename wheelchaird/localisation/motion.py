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
    """Move every particle (N, 6) in place by one measured wheel step.

    Column by column (a column of the cloud is one operation along the particles; an operation
    across its few columns is numpy's slow case), each step as few operations as the formulas allow."""
    n = len(particles)
    base_l, base_r = v_left_m_s * dt_s, v_right_m_s * dt_s
    travel = 0.5 * (abs(base_l) + abs(base_r))
    walking = travel > 0.0 and params.scale_walk_sd > 0.0
    # the wheels' noise (n, 2) and then the scale factors' walk (n, 3): one draw, the same stream as two
    draws = rng.standard_normal(5 * n if walking else 2 * n)
    noise = draws[: 2 * n]
    sd_l = params.odometry_sd_rel * abs(base_l) + params.odometry_sd_abs_m * (base_l != 0.0)
    sd_r = params.odometry_sd_rel * abs(base_r) + params.odometry_sd_abs_m * (base_r != 0.0)
    # each wheel's travel: its scale factor times the measured step, plus its noise
    dl = np.multiply(particles[:, SL], base_l)
    dr = np.multiply(particles[:, SR], base_r)
    term = np.multiply(noise[0::2], sd_l)
    dl += term
    np.multiply(noise[1::2], sd_r, out=term)
    dr += term
    ds = dl + dr
    ds *= 0.5
    dth = np.subtract(dr, dl, out=dr)
    np.multiply(particles[:, ST], track_m, out=term)
    dth /= term
    mid = np.multiply(dth, 0.5, out=dl)
    mid += particles[:, TH]
    heading = np.cos(mid, out=term)
    heading *= ds
    particles[:, X] += heading
    np.sin(mid, out=heading)
    heading *= ds
    particles[:, Y] += heading
    dth += particles[:, TH]
    dth += np.pi
    np.remainder(dth, 2.0 * np.pi, out=dth)
    np.subtract(dth, np.pi, out=particles[:, TH])
    if walking:
        walk = draws[2 * n:]
        walk *= params.scale_walk_sd * np.sqrt(travel)
        particles[:, SL] += walk[0::3]
        particles[:, SR] += walk[1::3]
        particles[:, ST] += walk[2::3]
