"""The particle filter's parts: motion model statistics, the map table against the emulator's cone, the mixture,
resampling, the calibration file, and the filter itself on a known room."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
from structlog.testing import capture_logs

from sim_hw.geometry import build_surfaces, cone_echo
from wheelchaird.chairconfig import load_chair
from wheelchaird.config import load_config
from wheelchaird.localisation import LocalisationSettings, make_estimator
from wheelchaird.localisation.base import Calibration
from wheelchaird.localisation.beam import BeamModel
from wheelchaird.localisation.calibration import FILE_NAME, load_calibration, save_calibration
from wheelchaird.localisation.motion import SL, SR, ST, TH, X, Y, sample_motion
from wheelchaird.localisation.pf import MIN_EXPLAINED, ParticleFilter, kld_count, low_variance_indices
from wheelchaird.localisation.pf_settings import PfParams
from wheelchaird.localisation.raytable import BeamGeometry, RayTable, edge_points
from wheelchaird.mapfile import MapModel, load_map

ROOT = Path(__file__).resolve().parents[2]
CHAIR = load_chair(ROOT / "config" / "chair.toml")
ROOM = MapModel(walls=[((0.0, 0.0), (6.0, 0.0)), ((6.0, 0.0), (6.0, 4.0)), ((6.0, 4.0), (0.0, 4.0)),
                       ((0.0, 4.0), (0.0, 0.0))],
                polygons=[{"name": "table", "points": [(3.5, 2.5), (4.5, 2.5), (4.5, 3.2), (3.5, 3.2)]}])


def _table(building: MapModel, half: float = 0.26, specular: float = 0.5) -> RayTable:
    polygons = [np.asarray(p.points, dtype=float) for p in building.polygons]
    return RayTable.build(building.segments(), polygons, BeamGeometry(half, specular, 3.0))


@pytest.fixture(scope="module")
def room_table() -> RayTable:
    return _table(ROOM)


# -- motion model ------------------------------------------------------------------------------


def test_the_motion_model_moves_each_particle_by_its_own_wheels_with_the_configured_spread() -> None:
    params = PfParams(scale_walk_sd=0.0)
    n = 40000
    p = np.zeros((n, 6))
    p[:, SL:] = (1.03, 0.98, 1.0)  # the tyres: +3 % left, -2 % right
    sample_motion(p, 0.2, 0.2, 1.0, 0.56, params, np.random.default_rng(1))
    sd_wheel = params.odometry_sd_rel * 0.2 + params.odometry_sd_abs_m
    ds = 0.2 * (1.03 + 0.98) / 2.0
    dth = 0.2 * (0.98 - 1.03) / 0.56  # the left wheel runs further: the chair turns right
    assert np.mean(p[:, TH]) == pytest.approx(dth, abs=4 * sd_wheel * math.sqrt(2) / 0.56 / math.sqrt(n))
    assert np.std(p[:, TH]) == pytest.approx(sd_wheel * math.sqrt(2) / 0.56, rel=0.03)
    travel = np.hypot(p[:, X], p[:, Y])
    assert np.mean(travel) == pytest.approx(ds, abs=1e-3)
    assert np.std(p[:, X]) == pytest.approx(sd_wheel / math.sqrt(2), rel=0.05)
    # the heading at mid-step: the lateral offset is half the turn times the travel
    assert np.mean(p[:, Y]) == pytest.approx(ds * math.sin(dth / 2.0), abs=2e-4)


def test_the_scale_factors_random_walk_only_while_the_chair_moves() -> None:
    params = PfParams(scale_walk_sd=0.01)
    p = np.zeros((5000, 6))
    p[:, SL:] = 1.0
    rng = np.random.default_rng(2)
    sample_motion(p, 0.0, 0.0, 1.0, 0.56, params, rng)
    assert np.all(p[:, SL:] == 1.0) and np.all(p[:, :3] == 0.0)
    sample_motion(p, 0.25, 0.25, 4.0, 0.56, params, rng)  # 1 m: one SD of walk
    assert np.std(p[:, SL:], axis=0) == pytest.approx([0.01] * 3, rel=0.06)


# -- the map table and the beam model ------------------------------------------------------------


def test_the_table_agrees_with_the_emulators_cone_on_random_poses() -> None:
    """Same beam (half-angle, cut-off) as the emulator: nearly every range within 0.1 m of its cone echo."""
    building = load_map(ROOT / "config" / "maps" / "lab-room.toml")
    table = _table(building)
    surfaces = build_surfaces([((s[0], s[1]), (s[2], s[3]), "w") for s in building.segments()])
    rng = np.random.default_rng(3)
    box = building.bounds()
    assert box is not None
    agree = both = 0
    tried = 0
    while tried < 1500:
        x, y = rng.uniform(box[0], box[2]), rng.uniform(box[1], box[3])
        if not building.contains_free(x, y, 0.1):
            continue
        tried += 1
        th = rng.uniform(-math.pi, math.pi)
        echo = cone_echo(surfaces, x, y, th, 0.26, 3.0, 0.5, True)
        got = float(table.expected(np.array([x]), np.array([y]), np.array([th]))[0])
        if echo is None and not math.isfinite(got):
            agree += 1
        elif echo is not None and math.isfinite(got):
            both += 1
            agree += abs(got - echo.range_m) < 0.1
    assert both > 300  # the test saw many echoes, not only empty beams
    assert agree / tried > 0.95


def test_the_table_hears_walls_head_on_not_at_glancing_incidence_and_corners_from_anywhere(room_table: RayTable) -> None:
    one = np.array([1.0])
    # from (3, 1) facing the south wall (1 m away): heard head on
    assert room_table.expected(3 * one, one, -math.pi / 2 * one)[0] == pytest.approx(1.0, abs=0.02)
    # along the south wall, 0.3 m from it, facing east: the wall is met at glancing incidence (silent),
    # the beam reaches the east wall's corner region beyond 3 m: nothing
    assert not math.isfinite(room_table.expected(1.0 * one, 0.3 * one, 0.0 * one)[0])
    # from (5.2, 0.8) facing the south-east corner: both walls are met at 30 degrees or more (silent),
    # the corner echoes
    assert room_table.expected(5.2 * one, 0.8 * one, -math.pi / 4 * one)[0] == pytest.approx(0.8 * math.sqrt(2), abs=0.03)
    # a wall hides what lies behind it: facing the table's south face from (4, 1.5), the face at 1 m
    assert room_table.expected(4.0 * one, 1.5 * one, math.pi / 2 * one)[0] == pytest.approx(1.0, abs=0.02)
    # inside the table nobody stands
    assert not room_table.is_free(4.0 * one, 2.8 * one)[0] and room_table.is_free(4.0 * one, 1.5 * one)[0]
    assert len(edge_points(ROOM.segments())) == 8  # four room corners, four table corners


def test_the_mixture_peaks_at_the_maps_range_and_never_kills_a_particle_for_one_short_echo() -> None:
    params = PfParams()
    beam = BeamModel(params, np.array([3.0]))
    predicted = np.array([[1.5, 1.0, np.inf]])  # one sensor (a row), three particles
    right = beam.evaluate(np.array([1.5]), predicted)
    assert right.log_p[0] > right.log_p[1] and right.log_p[0] > right.log_p[2]
    assert list(right.explained) == [1, 0, 0] and right.echoes == 1
    person = beam.evaluate(np.array([0.6]), predicted)  # someone stands between the sensor and the wall
    assert np.all(np.isfinite(person.log_p))
    assert person.log_p[0] - person.log_p[1] < 1.0  # the short echo says little about which is right
    lost = beam.evaluate(np.array([np.nan]), predicted)  # no echo: the map that predicts none is likelier
    assert lost.log_p[2] > lost.log_p[0] == lost.log_p[1] and lost.echoes == 0


# -- resampling --------------------------------------------------------------------------------


def test_low_variance_resampling_keeps_the_weights_law() -> None:
    rng = np.random.default_rng(4)
    w = rng.random(50) ** 3
    w /= w.sum()
    m = 1000
    counts = np.bincount(low_variance_indices(w, m, rng), minlength=50)
    # systematic sampling: every particle is drawn floor(m w) or ceil(m w) times
    assert np.all(np.abs(counts - m * w) < 1.0 + 1e-9)
    assert counts.sum() == m


def test_the_systematic_draw_is_each_pointers_first_particle_past_it() -> None:
    """The draw searched from the particles' side picks, for every pointer, what searching the pointer would."""
    for seed in range(200):
        rng = np.random.default_rng(seed)
        n_w, m = int(rng.integers(1, 400)), int(rng.integers(1, 2500))
        w = rng.random(n_w) ** int(rng.integers(1, 6))
        w[rng.random(n_w) < 0.2] = 0.0  # particles that can never be drawn
        w[-1] += 1e-12
        w /= w.sum()
        twin = copy.deepcopy(rng)
        got = low_variance_indices(w, m, rng)
        pointers = (twin.random() + np.arange(m)) / m
        cumulative = np.cumsum(w)
        cumulative[-1] = 1.0
        want = np.minimum(np.searchsorted(cumulative, pointers, side="right"), n_w - 1)
        assert np.array_equal(got, want)


def test_kld_sampling_asks_for_more_particles_the_more_bins_the_cloud_covers() -> None:
    counts = kld_count(np.array([2, 10, 50, 200]), 0.05)
    assert np.all(np.diff(counts) > 0)
    assert counts[1] == pytest.approx(9 / 0.1 * (1 - 2 / 81 + math.sqrt(2 / 81) * 2.3263) ** 3, rel=1e-3)


# -- calibration file --------------------------------------------------------------------------


def test_the_calibration_survives_a_round_trip_and_the_write_is_atomic(tmp_path: Path) -> None:
    calib = Calibration(1.031, 0.978, 1.004, 0.004, 0.005, 0.02)
    assert save_calibration(tmp_path / "state", calib)
    assert load_calibration(tmp_path / "state") == calib
    assert [p.name for p in (tmp_path / "state").iterdir()] == [FILE_NAME]  # no temporary left behind
    assert load_calibration(tmp_path / "nothing-yet") is None


@pytest.mark.parametrize("text", ["{not json", '{"left": 1.0}', json.dumps(
    {"version": 1, "left": 7.0, "right": 1.0, "track": 1.0, "sd_left": 0.1, "sd_right": 0.1, "sd_track": 0.1}),
    "\udcff".encode("utf-8", "surrogateescape").decode("latin-1")])
def test_a_corrupt_calibration_file_is_a_warning_and_the_prior(tmp_path: Path, text: str) -> None:
    (tmp_path / FILE_NAME).write_text(text, encoding="latin-1")
    with capture_logs() as logs:
        assert load_calibration(tmp_path) is None
    assert [entry["log_level"] for entry in logs] == ["warning"]
    assert str(tmp_path / FILE_NAME) in logs[0]["path"]


def test_a_state_directory_that_cannot_be_written_is_a_warning_not_a_crash(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    with capture_logs() as logs:
        assert not save_calibration(blocker / "sub", Calibration(1.0, 1.0, 1.0, 0.01, 0.01, 0.01))
    assert logs and logs[0]["log_level"] == "warning"


@pytest.mark.filterwarnings("ignore:invalid value encountered in cast")  # the NaN heading's bin
def test_one_sweep_reads_what_each_sensor_alone_would_and_off_the_grid_is_silent_and_not_free(room_table) -> None:
    rng = np.random.default_rng(8)
    n = 400
    x, y = rng.uniform(-1.0, 7.0, n), rng.uniform(-1.0, 5.0, n)  # some off the grid, some in the table
    th = rng.uniform(-math.pi, math.pi, n)
    x[:3], y[:3], th[:3] = (math.nan, 1e300, 2.0), (1.0, 1.0, -math.inf), (0.0, 0.5, math.nan)
    mounts = np.array([[s.x, s.y, s.theta] for s in CHAIR.sensors])
    heard, free = room_table.sweep(x, y, th, mounts)
    assert heard.shape == (len(mounts), n) and free.shape == (n,)
    c, sn = np.cos(th), np.sin(th)
    for i, (mx, my, mt) in enumerate(mounts):
        alone = room_table.expected(x + mx * c - my * sn, y + mx * sn + my * c, th + mt)
        assert np.array_equal(heard[i], alone)
    assert np.array_equal(free, room_table.is_free(x, y))
    on = (x > 0.05) & (x < 5.95) & (y > 0.05) & (y < 3.95) & ~((x > 3.55) & (x < 4.45) & (y > 2.55) & (y < 3.15))
    assert np.all(free[on]) and not np.any(free[3:][(x[3:] < -0.2) | (y[3:] < -0.2)])
    assert not np.any(free[:3]) and np.all(np.isinf(heard[:, :3]))  # NaN or huge: off the grid, silent
    far = np.full(4, 50.0)
    assert np.all(np.isinf(room_table.expected(far, far, np.array([0.0, 1.0, 2.0, 3.0]))))


# -- the filter --------------------------------------------------------------------------------


def _sweep(surfaces, pose: tuple[float, float, float], rng: np.random.Generator, sigma: float = 0.02) -> list:
    """What the chair's sonars hear at `pose` in the emulator's model (a noisy cone echo each)."""
    out = []
    c, s = math.cos(pose[2]), math.sin(pose[2])
    for m in CHAIR.sensors:
        x, y = pose[0] + m.x * c - m.y * s, pose[1] + m.x * s + m.y * c
        echo = cone_echo(surfaces, x, y, pose[2] + m.theta, m.half_angle, m.max_range, 0.5, True)
        out.append(None if echo is None else echo.range_m + sigma * float(rng.standard_normal()))
    return out


def _drive(pf: ParticleFilter, truth: list[float], steps: int, v: tuple[float, float], rng, surfaces) -> None:
    for _ in range(steps):
        vl, vr = v
        dth = (vr - vl) / CHAIR.drive.track_m
        ds = 0.5 * (vl + vr)
        truth[0] += ds * math.cos(truth[2] + dth / 2)
        truth[1] += ds * math.sin(truth[2] + dth / 2)
        truth[2] += dth
        pf.predict(vl, vr, 1.0)
        pf.update(_sweep(surfaces, tuple(truth), rng))


def _filter(room_table: RayTable, **params: object) -> ParticleFilter:
    return ParticleFilter(PfParams(**params), CHAIR, ROOM, table=room_table)


def test_the_filter_finds_the_chair_from_a_wide_start_and_reports_a_consistent_covariance(room_table) -> None:
    surfaces = build_surfaces([((s[0], s[1]), (s[2], s[3]), "w") for s in ROOM.segments()])
    rng = np.random.default_rng(5)
    pf = _filter(room_table)
    truth = [1.2, 1.0, 0.3]
    pf.reset((1.5, 1.2, 0.4), sd_xy_m=0.4, sd_theta_rad=0.2)
    assert np.sqrt(pf.cov[0, 0]) == pytest.approx(0.4, rel=0.1)  # seeded as wide as it was told
    _drive(pf, truth, 8, (0.2, 0.2), rng, surfaces)
    _drive(pf, truth, 6, (-0.1, 0.1), rng, surfaces)
    err = np.array(pf.pose[:2]) - truth[:2]
    assert math.hypot(*err) < 0.15
    assert abs((pf.pose[2] - truth[2] + math.pi) % (2 * math.pi) - math.pi) < 0.1
    assert math.sqrt(pf.cov[0, 0] + pf.cov[1, 1]) < 0.2  # it became sure
    assert not pf.suspect and pf.confidence() != "suspect"
    assert PfParams().min_particles <= pf.count <= PfParams().max_particles


def test_a_cloud_told_a_start_one_and_a_half_metres_off_turns_suspect(room_table) -> None:
    surfaces = build_surfaces([((s[0], s[1]), (s[2], s[3]), "w") for s in ROOM.segments()])
    rng = np.random.default_rng(6)
    pf = _filter(room_table)
    truth = [1.2, 1.0, 0.0]
    pf.reset((2.26, 2.06, 0.0))  # 1.5 m north-east of the truth, the configured P0
    seen = []
    for _ in range(12):
        _drive(pf, truth, 1, (0.1, 0.1), rng, surfaces)
        seen.append(pf.suspect)
    assert seen[-1] and pf.confidence() == "suspect"
    assert pf.explained_share is not None and pf.explained_share < MIN_EXPLAINED
    pf.reset(tuple(truth))  # a person says where it stands: the watch starts again
    assert not pf.suspect
    _drive(pf, truth, 10, (0.1, 0.1), rng, surfaces)
    assert not pf.suspect
    assert pf.explained_share is not None and pf.explained_share > 0.6


def test_a_parked_filter_does_not_shrink_on_the_same_echoes(room_table) -> None:
    surfaces = build_surfaces([((s[0], s[1]), (s[2], s[3]), "w") for s in ROOM.segments()])
    rng = np.random.default_rng(7)
    pf = _filter(room_table)
    pf.reset((2.0, 2.0, 0.0))
    sweep = _sweep(surfaces, (2.0, 2.0, 0.0), rng)
    pf.update(sweep)  # the first sweep after a reset counts
    cov = pf.cov.copy()
    for _ in range(20):
        pf.predict(0.0, 0.0, 1.0)
        pf.update(sweep)
    assert np.allclose(pf.cov, cov)


def test_the_estimate_is_kept_only_until_the_cloud_changes(room_table) -> None:
    surfaces = build_surfaces([((s[0], s[1]), (s[2], s[3]), "w") for s in ROOM.segments()])
    rng = np.random.default_rng(9)
    pf = _filter(room_table)
    pf.reset((2.0, 2.0, 0.0), sd_xy_m=0.2, sd_theta_rad=0.1)

    def fresh() -> tuple[np.ndarray, np.ndarray, Calibration]:
        """The estimate computed from the cloud as it is now, with nothing kept."""
        pf._changed()
        return pf.pose, pf.cov, pf.calibration

    for step in range(6):
        pose, cov, calib = pf.pose, pf.cov, pf.calibration
        assert pf.pose is not pose and pf.cov is not cov  # copies: a caller cannot write into what is kept
        pose[:] = cov[:] = 0.0
        assert np.array_equal(pf.pose, fresh()[0]) and np.array_equal(pf.cov, fresh()[1])
        assert pf.calibration == fresh()[2] == calib
        before = pf.pose
        pf.predict(0.2, 0.25, 1.0)  # moved: a new estimate
        assert not np.array_equal(pf.pose, before) and np.array_equal(pf.pose, fresh()[0])
        pf.update(_sweep(surfaces, (2.0 + 0.2 * step, 2.0, 0.0), rng))
        assert np.array_equal(pf.pose, fresh()[0]) and np.array_equal(pf.cov, fresh()[1])
        assert pf.calibration == fresh()[2]
    pf.reset((3.0, 1.0, 1.0), sd_xy_m=0.01, sd_theta_rad=0.01)
    assert np.allclose(pf.pose, [3.0, 1.0, 1.0], atol=0.01)
    pf.weights[:] = 0.0  # written from outside: read again from the cloud
    pf.weights[0] = 1.0
    assert np.array_equal(pf.pose, pf.particles[0, :3])


def test_kld_resampling_sizes_the_cloud_by_the_bins_of_the_particles_it_draws(room_table) -> None:
    """The filter bins the cloud once and follows the draw; binning each drawn particle gives the same count."""
    params = PfParams(min_particles=50, max_particles=3000)
    for seed, spread in ((1, 0.03), (2, 0.06), (3, 0.12)):
        pf = ParticleFilter(params.model_copy(update={"seed": seed}), CHAIR, ROOM, table=room_table)
        pf.reset((3.0, 2.0, 0.5), sd_xy_m=spread, sd_theta_rad=spread)
        w = np.random.default_rng(seed).random(pf.count) ** 4
        pf.weights = w / w.sum()
        cloud, weights = pf.particles.copy(), pf.weights.copy()
        rng = copy.deepcopy(pf.rng)  # the filter's own next draws
        drawn = cloud[rng.permutation(low_variance_indices(weights, params.max_particles, rng))]
        bins = np.stack([np.floor(drawn[:, X] / params.kld_bin_xy_m), np.floor(drawn[:, Y] / params.kld_bin_xy_m),
                         np.floor(((drawn[:, TH] + np.pi) % (2 * np.pi)) / params.kld_bin_theta_rad)], axis=1)
        want = params.max_particles
        for size in range(1, params.max_particles + 1):
            seen = len(np.unique(bins[:size], axis=0))
            if size >= max(kld_count(seen, params.kld_error), params.min_particles):
                want = size
                break
        pf._resample()
        assert pf.count == want
        assert params.min_particles <= want < params.max_particles  # neither bound decided it


def test_a_cloud_set_larger_than_the_filter_draws_is_resampled_by_the_same_kld_count(room_table) -> None:
    """KLD-sampling's counts are kept for as many bins as the filter's own largest cloud; a larger cloud
    written from outside covers more bins and is counted as the formula says, not refused."""
    params = PfParams(min_particles=50, max_particles=100)
    pf = ParticleFilter(params, CHAIR, ROOM, table=room_table)
    rng = np.random.default_rng(9)
    pf.particles = np.column_stack([rng.uniform(0.5, 5.5, 400), rng.uniform(0.5, 3.5, 400),
                                    rng.uniform(-3.0, 3.0, 400), np.ones((400, 3))])
    pf.weights = np.full(400, 1.0 / 400)
    cloud, twin = pf.particles.copy(), copy.deepcopy(pf.rng)
    drawn = cloud[twin.permutation(low_variance_indices(pf.weights, params.max_particles, twin))]
    bins = np.stack([np.floor(drawn[:, X] / params.kld_bin_xy_m), np.floor(drawn[:, Y] / params.kld_bin_xy_m),
                     np.floor(((drawn[:, TH] + np.pi) % (2 * np.pi)) / params.kld_bin_theta_rad)], axis=1)
    want = next((size for size in range(1, params.max_particles + 1)
                 if size >= max(kld_count(len(np.unique(bins[:size], axis=0)), params.kld_error), params.min_particles)),
                params.max_particles)
    pf._resample()
    assert pf.count == want


def test_make_estimator_builds_the_filter_with_the_saved_calibration(tmp_path: Path) -> None:
    save_calibration(tmp_path, Calibration(1.02, 0.99, 1.01, 0.004, 0.004, 0.01))
    config = load_config(ROOT / "config" / "wheelchaird.toml")
    config = config.model_copy(update={"localisation": LocalisationSettings(method="pf", state_dir=tmp_path)})
    est = make_estimator(config, CHAIR, ROOM)
    assert est.method == "pf" and isinstance(est, ParticleFilter)
    calib = est.calibration
    assert calib is not None
    assert (calib.left, calib.right, calib.track) == pytest.approx((1.02, 0.99, 1.01), abs=0.002)
    assert calib.sd_left == pytest.approx(0.004, rel=0.15)
    assert est.calibration_state == "loaded"
    assert list(tmp_path.glob("raytable-*.npz"))  # the map table was kept for the next start


def test_the_covariance_is_consistent_over_monte_carlo_runs(room_table) -> None:
    """NEES of the mean over Monte-Carlo runs within a factor of ~3 of the state's dimension (3).

    Here, a clean 2 cm sonar against the filter's assumed 10 cm, the cloud is on the cautious side
    (median about 1.1); on the drift family's noisier runs the median is 3.4 (docs/navigation.md).
    The test catches a cloud that becomes over-confident (a median above 6) or absurdly wide."""
    surfaces = build_surfaces([((s[0], s[1]), (s[2], s[3]), "w") for s in ROOM.segments()])
    nees = []
    for run in range(16):
        rng = np.random.default_rng(100 + run)
        pf = ParticleFilter(PfParams(seed=run), CHAIR, ROOM, table=room_table)
        truth = [1.0 + 0.2 * rng.standard_normal(), 1.0 + 0.2 * rng.standard_normal(), 0.2 * rng.standard_normal()]
        pf.reset((truth[0] + 0.1 * rng.standard_normal(), truth[1] + 0.1 * rng.standard_normal(), truth[2]),
                 sd_xy_m=0.1, sd_theta_rad=0.05)
        _drive(pf, truth, 6, (0.15, 0.18), rng, surfaces)
        for _ in range(4):
            _drive(pf, truth, 1, (0.15, 0.15), rng, surfaces)
            e = pf.pose - np.array(truth)
            e[2] = (e[2] + math.pi) % (2 * math.pi) - math.pi
            nees.append(float(e @ np.linalg.solve(pf.cov, e)))
    assert 0.5 < float(np.median(nees)) < 6.0, np.median(nees)


@pytest.mark.parametrize("damage", ["empty", "truncated", "wrong_shape"])
def test_a_damaged_table_cache_is_built_again_not_a_failed_start(tmp_path: Path, damage: str) -> None:
    geometry = BeamGeometry(0.26, 0.5, 3.0)
    polygons: list[np.ndarray] = []
    RayTable.forget()  # not one an earlier test left in memory: this test's is built and written here
    first = RayTable.load_or_build(ROOM.segments(), polygons, geometry, tmp_path)
    [cached] = list(tmp_path.glob("raytable-*.npz"))
    whole = cached.read_bytes()
    if damage == "empty":
        cached.write_bytes(b"")  # EOFError from np.load
    elif damage == "truncated":
        cached.write_bytes(whole[: len(whole) // 2])  # zipfile.BadZipFile
    else:
        np.savez(cached, ranges_mm=first.ranges_mm[:, :, :3], free=first.free, x0=first.x0, y0=first.y0)
    assert RayTable.load_or_build(ROOM.segments(), polygons, geometry, tmp_path) is first  # kept in memory
    RayTable.forget()  # as a new process would start
    with capture_logs() as logs:
        again = RayTable.load_or_build(ROOM.segments(), polygons, geometry, tmp_path)
    assert any(e["event"] == "raytable_cache_unreadable" for e in logs)
    assert np.array_equal(again.ranges_mm, first.ranges_mm) and np.array_equal(again.free, first.free)
    assert RayTable._load(cached, geometry).ranges_mm.shape == first.ranges_mm.shape  # and written whole again
    assert not list(tmp_path.glob("*.tmp"))


def test_a_non_finite_covariance_is_never_sure(room_table: RayTable) -> None:
    pf = _filter(room_table)
    pf.reset((3.0, 2.0, 0.0), sd_xy_m=0.02, sd_theta_rad=0.01)
    assert pf.confidence() == "sure"
    pf.particles[0, X] = math.nan  # one particle gone bad
    assert not np.all(np.isfinite(pf.cov)) or not np.all(np.isfinite(pf.pose))
    assert pf.confidence() == "unsure"
