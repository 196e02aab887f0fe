"""The EKF estimator's watch on its own consistency: an estimate the map keeps contradicting is suspect."""

from __future__ import annotations

from pathlib import Path

from wheelchaird.chairconfig import load_chair
from wheelchaird.config import load_config
from wheelchaird.localisation import LocalisationSettings, make_estimator
from wheelchaird.localisation.ekf_estimator import EkfEstimator
from wheelchaird.localisation.watch import MIN_ROWS, WINDOW
from wheelchaird.mapfile import MapModel

ROOT = Path(__file__).resolve().parents[2]
ROOM = MapModel(walls=[((0.0, 0.0), (6.0, 0.0)), ((6.0, 0.0), (6.0, 4.0)), ((6.0, 4.0), (0.0, 4.0)), ((0.0, 4.0), (0.0, 0.0))])


def _estimator() -> EkfEstimator:
    config = load_config(ROOT / "config" / "wheelchaird.toml").model_copy(
        update={"localisation": LocalisationSettings(method="ekf")}
    )
    est = make_estimator(config, load_chair(config.chair), ROOM)
    assert isinstance(est, EkfEstimator)
    return est


def test_an_estimate_the_sonars_agree_with_is_not_suspect() -> None:
    loc = _estimator()
    loc.reset((3.0, 2.0, 0.0))
    # the front sensor (0.8 m ahead of the axle) sees the east wall where the map has it
    n = len(loc.ekf._mounts)
    for _ in range(WINDOW):
        loc.update([None, 2.2] + [None] * (n - 2))
    assert not loc.suspect
    assert loc.confidence() == "sure"


def test_an_estimate_the_map_keeps_contradicting_is_suspect_and_a_new_pose_clears_it() -> None:
    loc = _estimator()
    loc.reset((3.0, 2.0, 0.0))
    n = len(loc.ekf._mounts)
    # the chair is really 1.2 m further east than it believes: the wall reads 1.0 m, not 2.2 m
    for k in range(WINDOW):
        loc.update([None, 1.0, None, 1.0] + [None] * (n - 4))
        assert loc.last_report is not None and "used" not in loc.last_report.outcomes  # every row gated
        if 2 * (k + 1) < MIN_ROWS:
            assert not loc.suspect  # too few rows yet to judge
    assert loc.suspect
    assert loc.confidence() == "suspect"
    loc.reset((4.2, 2.0, 0.0))
    assert not loc.suspect


def test_a_reset_with_stated_sds_is_that_unsure() -> None:
    loc = _estimator()
    loc.reset((3.0, 2.0, 0.0), sd_xy_m=0.5, sd_theta_rad=0.2)
    assert abs(loc.cov[0, 0] - 0.25) < 1e-12 and abs(loc.cov[1, 1] - 0.25) < 1e-12
    assert abs(loc.cov[2, 2] - 0.04) < 1e-12
    assert loc.confidence() == "unsure"
    loc.reset((3.0, 2.0, 0.0))  # the configured P0 again
    assert abs(loc.cov[0, 0] - loc.params.p0[0]) < 1e-12
