"""The EKF: Jacobians against finite differences, eq. 5 both ways, association, gating, consistency, drift."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from wheelchaird.chairconfig import load_chair
from wheelchaird.localisation.ekf import Ekf, EkfParams, chi2_1dof, motion_model, plane_of_segment, range_model
from wheelchaird.mapfile import MapModel
from wheelchaird.localisation.odometry import wrap_angle

ROOT = Path(__file__).resolve().parents[2]
CHAIR = load_chair(ROOT / "config" / "chair.toml")
L = CHAIR.drive.track_m
ROOM = MapModel(walls=[((0.0, 0.0), (6.0, 0.0)), ((6.0, 0.0), (6.0, 4.0)), ((6.0, 4.0), (0.0, 4.0)), ((0.0, 4.0), (0.0, 0.0))])
MOUNTS = [(s.x, s.y, s.theta) for s in CHAIR.sensors]
HALF = [s.half_angle for s in CHAIR.sensors]


def _fd(f, x0: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """Central finite-difference Jacobian of f: R^n -> R^m."""
    cols = []
    for k in range(len(x0)):
        dx = np.zeros(len(x0))
        dx[k] = eps
        a, b = np.asarray(f(x0 + dx), dtype=float), np.asarray(f(x0 - dx), dtype=float)
        diff = a - b
        if diff.size == 3:  # wrap the heading difference
            diff[2] = wrap_angle(diff[2])
        cols.append(diff / (2 * eps))
    return np.array(cols).T


# -- Jacobians ------------------------------------------------------------------


@pytest.mark.parametrize("integration", ["euler", "midpoint"])
def test_motion_jacobians_A_and_G_match_finite_differences(integration: str) -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        state = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-math.pi, math.pi)])
        vl, vr, dt = rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25), rng.uniform(0.2, 1.5)
        _, (a02, a12), g = motion_model(state, vl, vr, dt, L, integration)  # type: ignore[arg-type]
        A = np.array([[1, 0, a02], [0, 1, a12], [0, 0, 1]])
        A_fd = _fd(lambda s: motion_model(s, vl, vr, dt, L, integration)[0], state)  # type: ignore[arg-type]
        G_fd = _fd(lambda u: motion_model(state, u[0], u[1], dt, L, integration)[0], np.array([vl, vr]))  # type: ignore[arg-type]
        np.testing.assert_allclose(A, A_fd, atol=1e-7)
        np.testing.assert_allclose(np.array(g), G_fd, atol=1e-7)


def test_euler_jacobians_are_the_papers_A_and_G() -> None:
    th, vl, vr, T = 0.7, 0.1, 0.2, 1.0
    _, (a02, a12), g = motion_model((1.0, 2.0, th), vl, vr, T, L, "euler")
    assert (a02, a12) == pytest.approx((-T * (vl + vr) / 2 * math.sin(th), T * (vl + vr) / 2 * math.cos(th)))
    paper_g = [[T / 2 * math.cos(th)] * 2, [T / 2 * math.sin(th)] * 2, [-T / L, T / L]]
    np.testing.assert_allclose(np.array(g), paper_g, atol=1e-15)


def _random_plane(rng: np.random.Generator) -> tuple[float, float, float]:
    return rng.uniform(-math.pi, math.pi), rng.uniform(0, 8), rng.choice([-1.0, 1.0])


def test_every_sonar_row_of_H_matches_finite_differences() -> None:
    rng = np.random.default_rng(2)
    checked_edge = checked_perp = 0
    for _ in range(400):
        state = np.array([rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi)])
        plane = _random_plane(rng)
        for mount, half in zip(MOUNTS, HALF):
            for h_a in (None, half):
                d, H = range_model(state, mount, plane, h_a)
                H_fd = _fd(lambda s: [range_model(s, mount, plane, h_a)[0]], state)[0]
                alpha = wrap_angle((plane[0] if plane[2] > 0 else plane[0] + math.pi) - state[2] - mount[2])
                beta = abs(alpha) - (h_a if h_a is not None else 0.0)
                if h_a is not None and abs(beta) < 1e-4 or (h_a is not None and beta > 1.3):
                    continue  # the kink at the cone edge / near-parallel rays
                np.testing.assert_allclose(H, H_fd, rtol=1e-5, atol=1e-6)
                if h_a is not None and beta > 0:
                    checked_edge += 1
                else:
                    checked_perp += 1
    assert checked_edge > 100 and checked_perp > 100


def test_H_theta_is_the_papers_formula_with_xci_yci() -> None:
    rng = np.random.default_rng(3)
    for _ in range(100):
        state = (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi))
        pn, pr, pv = _random_plane(rng)
        for xb, yb, _tc in MOUNTS:
            xci, yci = -yb, xb  # docs/conventions.md
            _, H = range_model(state, (xb, yb, _tc), (pn, pr, pv))
            th = state[2]
            paper = (-pv * math.cos(pn), -pv * math.sin(pn), -pv * (xci * math.cos(th - pn) - yci * math.sin(th - pn)))
            assert H == pytest.approx(paper, abs=1e-12)


def test_eq5_paper_form_equals_body_form_and_eq6() -> None:
    rng = np.random.default_rng(4)
    for _ in range(100):
        X, Y, th = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi)
        pn, pr, pv = _random_plane(rng)
        for xb, yb, tc in MOUNTS:
            xci, yci = -yb, xb
            xi_paper = X + xci * math.sin(th) + yci * math.cos(th)
            yi_paper = Y - xci * math.cos(th) + yci * math.sin(th)
            xi_body = X + xb * math.cos(th) - yb * math.sin(th)
            yi_body = Y + xb * math.sin(th) + yb * math.cos(th)
            assert (xi_paper, yi_paper) == pytest.approx((xi_body, yi_body), abs=1e-12)
            d6 = pv * (pr - xi_paper * math.cos(pn) - yi_paper * math.sin(pn))
            assert range_model((X, Y, th), (xb, yb, tc), (pn, pr, pv))[0] == pytest.approx(d6, abs=1e-12)


def test_plane_of_segment_is_the_normal_form() -> None:
    rng = np.random.default_rng(5)
    for _ in range(100):
        x1, y1, x2, y2 = rng.uniform(-5, 5, 4)
        pn, pr = plane_of_segment(x1, y1, x2, y2)
        assert pr >= 0
        for t in (0.0, 0.3, 1.0):
            px, py = x1 + t * (x2 - x1), y1 + t * (y2 - y1)
            assert px * math.cos(pn) + py * math.sin(pn) == pytest.approx(pr, abs=1e-9)


def test_chi2_quantiles() -> None:
    assert chi2_1dof(0.99) == pytest.approx(6.6349, abs=1e-3)
    assert chi2_1dof(0.95) == pytest.approx(3.8415, abs=1e-3)


# -- association ---------------------------------------------------------------


def _ray_cast_range(pose, mount, half, max_range, walls: np.ndarray, n_rays: int = 801) -> float | None:
    """Independent sonar: nearest wall hit over many rays of the cone (the test's own truth)."""
    X, Y, th = pose
    xb, yb, tc = mount
    sx, sy = X + xb * math.cos(th) - yb * math.sin(th), Y + xb * math.sin(th) + yb * math.cos(th)
    best = math.inf
    for ang in np.linspace(th + tc - half, th + tc + half, n_rays):
        dx, dy = math.cos(ang), math.sin(ang)
        for x1, y1, x2, y2 in walls:
            ex, ey = x2 - x1, y2 - y1
            den = dx * ey - dy * ex
            if abs(den) < 1e-12:
                continue
            t = ((x1 - sx) * ey - (y1 - sy) * ex) / den
            u = ((x1 - sx) * dy - (y1 - sy) * dx) / den
            if t > 0 and 0 <= u <= 1:
                best = min(best, t)
    return best if best <= max_range else None


def test_association_matches_an_independent_ray_cast_for_used_rows() -> None:
    ekf = Ekf(EkfParams(), CHAIR, ROOM)
    walls = ROOM.segments()
    rng = np.random.default_rng(6)
    used = 0
    for _ in range(60):
        pose = (rng.uniform(1.2, 4.8), rng.uniform(1.2, 2.8), rng.uniform(-math.pi, math.pi))
        ekf.reset(pose)
        for i, (status, _j, _plane, r1) in enumerate(ekf.associate()):
            truth = _ray_cast_range(pose, MOUNTS[i], HALF[i], CHAIR.sensors[i].max_range, walls)
            if status == "used":
                used += 1
                assert truth is not None and r1 == pytest.approx(truth, abs=2e-3)
            if status == "no_surface":
                assert truth is None or truth > CHAIR.sensors[i].max_range - 1e-3
    assert used > 100


def test_association_statuses() -> None:
    ekf = Ekf(EkfParams(), CHAIR, ROOM)
    # Facing the x = 6 wall squarely from 2.2 m (sensor at 0.8 m ahead of the axle).
    ekf.reset((3.0, 2.0, 0.0))
    front = ekf.associate()[1]
    assert front[0] == "used" and front[3] == pytest.approx(2.2)
    # Pointing into the corner (6, 4): two walls at nearly the same range, both oblique.
    ekf.reset((4.0, 2.0, math.atan2(2.0, 2.0)))
    assert ekf.associate()[1][0] in ("ambiguous", "glancing")
    # A shelf 5 cm in front of the wall, both seen square on: which one echoes is a toss-up.
    shelf = Ekf(EkfParams(), CHAIR, MapModel(walls=[((6.0, 0.0), (6.0, 4.0)), ((5.95, 1.9), (5.95, 2.3))]))
    shelf.reset((3.0, 2.0, 0.0))
    assert shelf.associate()[1][0] == "ambiguous"
    # Parallel to a wall at a grazing angle: the front sonar's beam meets it beyond the specular limit.
    ekf.reset((3.0, 3.6, 0.0))
    ekf_far = Ekf(EkfParams(), CHAIR, MapModel(walls=[((0.0, 4.0), (20.0, 4.0))]))
    ekf_far.reset((3.0, 3.0, 0.0))
    assert ekf_far.associate()[1][0] in ("glancing", "no_surface")
    # Nothing within range.
    ekf_far.reset((3.0, -10.0, math.pi / 2 + 1.2))
    assert ekf_far.associate()[1][0] == "no_surface"


def test_endpoint_of_a_short_segment_is_not_a_plane_echo() -> None:
    post = MapModel(walls=[((3.0, -0.1), (3.0, 0.1))])  # a 20 cm post, seen off-centre
    ekf = Ekf(EkfParams(), CHAIR, post)
    ekf.reset((0.0, 0.35, 0.0))
    status = ekf.associate()[1][0]
    assert status == "endpoint"


# -- update ----------------------------------------------------------------------


def _reference_update(x, P, H, z, h, r):
    S = H @ P @ H + r
    W = P @ H / S
    x2 = x + W * (z - h)
    x2[2] = wrap_angle(x2[2])
    K = np.eye(3) - np.outer(W, H)
    return x2, K @ P @ K.T + r * np.outer(W, W)


def test_update_equals_the_textbook_joseph_form_and_keeps_P_spd() -> None:
    ekf = Ekf(EkfParams(gate_probability=0.999999), CHAIR, ROOM)
    rng = np.random.default_rng(7)
    ekf.reset((3.0, 2.0, 0.3), np.diag([0.04, 0.02, 0.01]))
    for _ in range(30):
        ekf.predict(rng.uniform(0, 0.2), rng.uniform(0, 0.2), 1.0)
        if not (0.8 < ekf.pose[0] < 5.2 and 0.8 < ekf.pose[1] < 3.2):
            ekf.reset((3.0, 2.0, rng.uniform(-3, 3)), np.diag([0.04, 0.02, 0.01]))
        assoc = ekf.associate()
        for i, (status, _j, plane, r1) in enumerate(assoc):
            if status != "used":
                continue
            x0, P0 = ekf.pose, ekf.cov
            d, H = range_model(x0, MOUNTS[i], plane, HALF[i])
            z = d + rng.normal(0, 0.03)
            ranges = [None] * len(CHAIR.sensors)
            ranges[i] = z
            rep = ekf.update_ranges(ranges)
            if rep.outcomes[i] != "used":
                continue
            x_ref, P_ref = _reference_update(x0, P0, np.array(H), z, d, 0.03**2)
            np.testing.assert_allclose(ekf.pose, x_ref, atol=1e-9)
            np.testing.assert_allclose(ekf.cov, P_ref, atol=1e-12)
            P = ekf.cov
            assert np.allclose(P, P.T) and np.linalg.eigvalsh(P).min() > 0


def test_a_person_in_front_of_a_wall_is_rejected_by_the_gate() -> None:
    ekf = Ekf(EkfParams(), CHAIR, ROOM)
    ekf.reset((3.0, 2.0, 0.0), np.diag([0.05**2, 0.05**2, 0.03**2]))
    before = ekf.pose
    rep = ekf.update_ranges([None, 1.0] + [None] * (len(CHAIR.sensors) - 2))  # wall expected at 2.2 m, a person at 1.0 m
    assert rep.rejected_gate == [1] and rep.nis[1] is not None and rep.nis[1] > chi2_1dof(0.99)
    np.testing.assert_array_equal(ekf.pose, before)
    rep = ekf.update_ranges([None, 2.23] + [None] * (len(CHAIR.sensors) - 2))  # the wall itself is used
    assert rep.used == [1] and ekf.pose[0] < before[0]


def test_gate_probability_is_configurable() -> None:
    loose = Ekf(EkfParams(gate_probability=0.999999999), CHAIR, ROOM)
    loose.reset((3.0, 2.0, 0.0), np.diag([0.05**2, 0.05**2, 0.03**2]))
    strict = Ekf(EkfParams(gate_probability=0.5), CHAIR, ROOM)
    strict.reset((3.0, 2.0, 0.0), np.diag([0.05**2, 0.05**2, 0.03**2]))
    z = [None, 2.2 + 0.2] + [None] * (len(CHAIR.sensors) - 2)  # about 3.5 sigma
    assert loose.update_ranges(z).used == [1]
    assert strict.update_ranges(z).rejected_gate == [1]


def test_no_echo_and_invalid_readings_give_no_row() -> None:
    ekf = Ekf(EkfParams(), CHAIR, ROOM)
    ekf.reset((3.0, 2.0, 0.0))
    rep = ekf.update_ranges([None, math.nan, -1.0] + [None] * (len(CHAIR.sensors) - 3))
    assert rep.outcomes == ("no_echo", "invalid", "invalid") + ("no_echo",) * (len(CHAIR.sensors) - 3)
    np.testing.assert_array_equal(ekf.pose, [3.0, 2.0, 0.0])


def test_heading_wraps_in_predict_and_update() -> None:
    ekf = Ekf(EkfParams(), CHAIR, ROOM)
    ekf.reset((3.0, 2.0, math.pi - 0.01))
    ekf.predict(-0.1, 0.1, 1.0)
    assert -math.pi < ekf.pose[2] < -math.pi + 0.5


def test_encoder_pose_rows_option() -> None:
    off = Ekf(EkfParams(), CHAIR, ROOM)
    on = Ekf(EkfParams(use_encoder_pose_rows=True), CHAIR, ROOM)
    for e in (off, on):
        e.reset((3.0, 2.0, 0.0))
        e.update_ranges([None] * len(CHAIR.sensors), encoder_pose=(3.05, 2.0, 0.0))
    assert off.pose[0] == 3.0 and on.pose[0] > 3.0
    assert np.trace(on.cov) < np.trace(off.cov)  # the double counting: confidence from re-used data


def test_bad_inputs_are_refused() -> None:
    ekf = Ekf(EkfParams(), CHAIR, ROOM)
    with pytest.raises(ValueError):
        ekf.predict(math.nan, 0.0, 1.0)
    with pytest.raises(ValueError):
        ekf.reset((0.0, 0.0, 0.0), -np.eye(3))
    with pytest.raises(ValueError):
        ekf.update_ranges([1.0])
    with pytest.raises(ValueError):
        Ekf(EkfParams(sigma_range_m=[0.1, 0.1]), CHAIR, ROOM)


# -- consistency and drift (Monte-Carlo) ----------------------------------------

HALL = MapModel(
    walls=[((-1.0, -1.5), (12.0, -1.5)), ((12.0, -1.5), (12.0, 1.5)), ((12.0, 1.5), (-1.0, 1.5)), ((-1.0, 1.5), (-1.0, -1.5))]
)


def _true_ranges(pose, walls, rng, sigma):
    out = []
    for mount, half, s in zip(MOUNTS, HALF, CHAIR.sensors):
        r = _ray_cast_range(pose, mount, half, s.max_range, walls, n_rays=61)
        out.append(None if r is None else r + rng.normal(0.0, sigma))
    return out


def _run(rng, steps, params, radius_error=(0.0, 0.0), uniform_noise=True, walls_map=HALL):
    """Truth on eq. 1 (midpoint) with the true wheel speeds; the EKF gets the measured ones."""
    walls = walls_map.segments()
    ekf = Ekf(params, CHAIR, walls_map)
    p0 = np.array(params.p0)
    truth = np.array([1.0, 0.0, 0.0])
    start = truth + rng.normal(0.0, np.sqrt(p0))
    ekf.reset(start)
    odom = start.copy()
    nees, err_ekf, err_odo = [], [], []
    for k in range(steps):
        # A weave down the hall, steered on the truth (only the path generator
        # sees it): the estimator under test gets nothing but encoders and sonars.
        y_ref = 0.6 * math.sin(0.25 * k)
        w = 0.5 * (y_ref - truth[1]) - 0.8 * truth[2]
        true_l, true_r = 0.2 - w * L / 2, 0.2 + w * L / 2
        if uniform_noise:
            meas_l = true_l + rng.uniform(-params.dv_left_m_s, params.dv_left_m_s)
            meas_r = true_r + rng.uniform(-params.dv_right_m_s, params.dv_right_m_s)
        else:
            meas_l, meas_r = true_l, true_r
        # a wrong wheel radius: the encoders report (1 + e) times the true travel
        meas_l *= 1.0 + radius_error[0]
        meas_r *= 1.0 + radius_error[1]
        truth = np.array(motion_model(truth, true_l, true_r, 1.0, L)[0])
        odom = np.array(motion_model(odom, meas_l, meas_r, 1.0, L)[0])
        ekf.predict(meas_l, meas_r, 1.0)
        sigma = params.sigma_range_m if isinstance(params.sigma_range_m, float) else params.sigma_range_m[0]
        ekf.update_ranges(_true_ranges(truth, walls, rng, sigma))
        nees.append(ekf.nees(truth))
        err_ekf.append(math.hypot(*(ekf.pose[:2] - truth[:2])))
        err_odo.append(math.hypot(*(odom[:2] - truth[:2])))
    return np.array(nees), np.array(err_ekf), np.array(err_odo)


def _chi2_band(dof: int, p: float = 0.95) -> tuple[float, float]:
    """Wilson-Hilferty approximation of the two-sided chi-square interval."""
    from statistics import NormalDist

    z = NormalDist().inv_cdf(0.5 + p / 2)
    f = lambda zz: dof * (1 - 2 / (9 * dof) + zz * math.sqrt(2 / (9 * dof))) ** 3  # noqa: E731
    return f(-z), f(z)


def _nees_check(runs: int, steps: int, seed: int, min_inside: float = 0.85) -> None:
    rng = np.random.default_rng(seed)
    params = EkfParams(dv_left_m_s=0.02, dv_right_m_s=0.02, p0=(0.02**2, 0.02**2, 0.01**2), sigma_range_m=0.02)
    all_nees = np.array([_run(rng, steps, params)[0] for _ in range(runs)])  # runs x steps
    lo, hi = _chi2_band(3 * runs)
    per_step = all_nees.mean(axis=0)
    inside = np.mean((per_step >= lo / runs) & (per_step <= hi / runs))
    assert inside >= min_inside, f"average NEES inside the 95% band only {inside:.0%} of steps: {per_step.round(2)}"
    lo_all, hi_all = _chi2_band(3 * runs * steps, 0.99)
    # The time-averaged NEES: with 3 dof, 3 on average.
    assert lo_all / (runs * steps) * 0.9 <= all_nees.mean() <= hi_all / (runs * steps) * 1.1


def test_monte_carlo_nees_is_inside_its_95_percent_band() -> None:
    _nees_check(runs=50, steps=20, seed=11)


@pytest.mark.slow
def test_monte_carlo_nees_long() -> None:
    # With 200 runs the band is narrow (2.67..3.35) and the filter's slight
    # optimism shows: the time-averaged NEES is about 3.1 (docs/navigation.md).
    _nees_check(runs=200, steps=50, seed=12, min_inside=0.8)


def test_drifting_odometry_with_a_wall_in_view_stays_well_below_odometry() -> None:
    rng = np.random.default_rng(21)
    params = EkfParams(dv_left_m_s=0.02, dv_right_m_s=0.02, p0=(0.02**2, 0.02**2, 0.01**2), sigma_range_m=0.03)
    _, err_ekf, err_odo = _run(rng, 45, params, radius_error=(0.04, -0.03), uniform_noise=False)
    assert err_odo[-1] > 0.3  # the drift is real
    assert err_ekf[-1] < 0.3 * err_odo[-1] and err_ekf.max() < 0.25


def test_a_reading_at_the_edge_of_the_sonars_range_is_not_used() -> None:
    # the front sensor at (3.0 + 0.8, 2.0) faces the east wall 2.2 m away; seen from 0.93 m
    # nearer (a chair far less sure of where it is), the wall reads 2.95 m: with a wide
    # covariance that row would pass the gate, and the widest, weakest echo is not trusted
    ekf = Ekf(EkfParams(), CHAIR, ROOM)
    ekf.reset((3.0, 2.0, 0.0), np.diag([1.0, 1.0, 0.05]))
    far = [None, 2.95] + [None] * (len(CHAIR.sensors) - 2)
    rep = ekf.update_ranges(far)
    assert rep.outcomes[1] == "far" and rep.nis[1] is None
    np.testing.assert_array_equal(ekf.pose, [3.0, 2.0, 0.0])
    ekf = Ekf(EkfParams(max_used_range_m=3.0), CHAIR, ROOM)
    ekf.reset((3.0, 2.0, 0.0), np.diag([1.0, 1.0, 0.05]))
    assert ekf.update_ranges(far).outcomes[1] == "used"
