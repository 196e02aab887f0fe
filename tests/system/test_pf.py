"""Whole stack with the particle filter: it learns unequal tyres, keeps what it learnt across a restart,
and an unsure chair standing still gathers echoes by a governed turn instead of parking for good."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from tests.system.harness import MAPS, config, cycles, start, with_method
from wheelchaird.gather import GATHER_SPEED_M_S
from wheelchaird.localisation.calibration import FILE_NAME
from wheelchaird.localisation.pf import ParticleFilter


def _tyres(tmp_path: Path, seed: int = 11) -> Path:
    """The open room with the issue's tyres: the left wheel 3 % larger, the right 2 % smaller."""
    path = tmp_path / "tyres.toml"
    path.write_text(f"""
name = "tyres"
map = "{MAPS / 'open-room.toml'}"
start = {{ x = -1.0, y = 0.0, theta = 0.0 }}
goal = {{ x = 5.0, y = 1.5 }}
time_limit = 600.0
seed = {seed}
[noise]
sonar_sigma = 0.02
wheel_radius_error = {{ left = 0.03, right = -0.02 }}
""")
    return path


def test_the_filter_learns_unequal_tyres_and_keeps_them_across_a_restart(tmp_path: Path) -> None:
    state = tmp_path / "state"
    run = start(_tyres(tmp_path), with_method(config(), "pf"), state_dir=state)
    legs = [(-1.0, -1.5), (5.0, -1.5), (-1.0, 1.5), (5.0, 1.5)]
    records = []
    try:
        while len(records) < 400:
            record = cycles(run, 1)[0]
            records.append(record)
            assert record.mode != "fault", record.reason
            if record.mode == "arrived":
                if not legs:
                    break
                assert run.daemon.submit("goto", x=legs[0][0], y=legs[0][1])["ok"]
                legs.pop(0)
        assert not legs and records[-1].mode == "arrived", "four legs across the room"
        assert not run.emulator.collided
        calib = run.daemon.localiser.calibration
        assert calib is not None
        # the tyres' difference (what makes odometry's heading drift) is learnt to 1 %, each tyre to 1.5 %
        assert calib.left - calib.right == pytest.approx(0.03 + 0.02, abs=0.01)
        assert calib.left == pytest.approx(1.03, abs=0.015) and calib.right == pytest.approx(0.98, abs=0.015)
        assert max(calib.sd_left, calib.sd_right) < 0.01  # from the prior's 0.02
        # the estimate stayed with the truth all the way (odometry drifted off)
        worst = max(math.hypot(r.pose[0] - r.truth[0], r.pose[1] - r.truth[1]) for r in records if r.pose)
        odom = records[-1].odom
        assert worst < 0.25 and math.hypot(odom[0] - records[-1].truth[0], odom[1] - records[-1].truth[1]) > 0.5
        # telemetry and status carry it
        assert records[-1].telemetry()["calib"] == pytest.approx(calib.as_dict())
        status = run.daemon.status()
        assert status["method"] == "pf" and status["calibration"]["left"] == pytest.approx(calib.left)
    finally:
        run.finish()
    saved = json.loads((state / FILE_NAME).read_text())
    assert saved["left"] == pytest.approx(calib.left, abs=1e-9) and saved["sd_right"] == pytest.approx(calib.sd_right)
    # the next start reads it back, with its uncertainty
    again = start(_tyres(tmp_path, seed=12), with_method(config(), "pf"), goto=False, state_dir=state)
    try:
        loaded = again.daemon.localiser
        assert isinstance(loaded, ParticleFilter) and loaded.calibration_state == "loaded"
        got = loaded.calibration
        assert got is not None
        assert (got.left, got.right) == pytest.approx((saved["left"], saved["right"]), abs=0.002)
        assert got.sd_left == pytest.approx(max(saved["sd_left"], 0.003), rel=0.2)
    finally:
        again.finish()


def test_a_corrupt_calibration_file_is_a_warning_and_the_chair_starts_from_the_prior(tmp_path: Path) -> None:
    state = tmp_path / "state"
    state.mkdir()
    (state / FILE_NAME).write_text('{"version": 1, "left": "wide"')
    run = start(_tyres(tmp_path), with_method(config(), "pf"), goto=False, state_dir=state)
    try:
        est = run.daemon.localiser
        assert isinstance(est, ParticleFilter) and est.calibration_state == "prior"
        calib = est.calibration
        assert calib is not None and calib.sd_left == pytest.approx(0.02, rel=0.2)
        assert run.daemon.status()["mode"] == "idle"  # started, waiting for a goal
    finally:
        run.finish()


def _unsure_by_a_wall(tmp_path: Path) -> Path:
    """The open room; the chair's front 0.2 m from the north wall, facing it; the goal 3 m east."""
    path = tmp_path / "unsure.toml"
    path.write_text(f"""
name = "unsure"
map = "{MAPS / 'open-room.toml'}"
start = {{ x = 1.0, y = 2.0, theta = 1.5707963267948966 }}
goal = {{ x = 4.0, y = 2.0 }}
time_limit = 300.0
seed = 5
[noise]
sonar_sigma = 0.02
""")
    return path


@pytest.mark.parametrize("method", ["pf", "ekf"])
def test_an_unsure_chair_standing_still_turns_under_the_governor_until_sure_then_drives(
        tmp_path: Path, method: str) -> None:
    run = start(_unsure_by_a_wall(tmp_path), with_method(config(), method), goto=False)
    try:
        x, y, theta = run.emulator.true_pose()
        # a person says where it stands, but only roughly: 0.7 m and 0.3 rad
        assert run.daemon.submit("pose", x=x, y=y, theta=theta, sd_xy=0.7, sd_theta=0.3)["ok"]
        assert run.daemon.localiser.confidence() == "unsure"
        assert run.daemon.submit("goto", x=4.0, y=2.0)["ok"]
        records = cycles(run, 120)
        gathering = [r for r in records if (r.governor or "").startswith("gather turn")]
        assert gathering, [(r.mode, r.governor) for r in records[:10]]
        for r in gathering:  # a slow turn on the spot, as the governor let it through
            left, right = r.cmd
            assert left == pytest.approx(-right) and abs(left) <= GATHER_SPEED_M_S + 1e-9
        assert not run.emulator.collided
        assert run.emulator.min_clearance() > 0.05
        modes = [r.mode for r in records]
        assert "fault" not in modes
        assert run.daemon.localiser.confidence() == "sure" or "arrived" in modes
        assert "arrived" in modes
    finally:
        run.finish()


def test_no_gather_turn_after_a_fault(tmp_path: Path) -> None:
    """A chair that faulted as lost stays still: the gather turn is for unsure, never for suspect."""
    from tests.system.test_localisation import _wrong_start

    run = start(_wrong_start(tmp_path, 1.5), with_method(config(), "pf"), goto=True)
    try:
        records = cycles(run, 30)
        first = next(i for i, r in enumerate(records) if r.mode == "fault")
        assert all(r.mode == "fault" and r.cmd in (None, [0.0, 0.0]) for r in records[first:])
        assert not any((r.governor or "").startswith("gather") for r in records[first:])
    finally:
        run.finish()


def test_the_daemon_asks_systemd_for_time_while_the_filter_prepares_its_map(tmp_path: Path) -> None:
    from wheelchaird.clock import MonotonicClock
    from wheelchaird.daemon import START_EXTENSION_US, Daemon

    class Recorder:
        def __init__(self) -> None:
            self.sent: list[dict[str, object]] = []

        def notify(self, **fields: object) -> bool:
            self.sent.append(fields)
            return True

    notifier = Recorder()
    cfg = with_method(config(), "pf", state_dir=tmp_path / "state")
    daemon = Daemon(cfg, MonotonicClock(), notifier=notifier)
    assert notifier.sent and notifier.sent[0]["EXTEND_TIMEOUT_USEC"] == START_EXTENSION_US
    assert isinstance(daemon.localiser, ParticleFilter)
    assert list((tmp_path / "state").glob("raytable-*.npz"))  # kept for the next start
    quiet = Recorder()
    Daemon(with_method(config(), "ekf", state_dir=tmp_path / "state"), MonotonicClock(), notifier=quiet)
    assert quiet.sent == []


def test_no_calibration_is_kept_while_the_estimate_is_unsure(tmp_path: Path) -> None:
    """Scale factors learnt against a pose the filter is unsure of must not outlive the run."""
    state = tmp_path / "state"
    run = start(_tyres(tmp_path), with_method(config(), "pf"), state_dir=state, goto=False)
    try:
        daemon = run.daemon
        pose = daemon.localiser.pose
        assert daemon.submit("pose", x=float(pose[0]), y=float(pose[1]), theta=float(pose[2]),
                             sd_xy=1.0, sd_theta=0.5)["ok"]
        cycles(run, 1)
        assert daemon.localiser.confidence() != "sure"
        assert not daemon.save_calibration() and not (state / FILE_NAME).exists()
        assert daemon.submit("pose", x=float(pose[0]), y=float(pose[1]), theta=float(pose[2]),
                             sd_xy=0.02, sd_theta=0.01)["ok"]
        cycles(run, 2)
        assert daemon.localiser.confidence() == "sure"
        assert daemon.save_calibration() and (state / FILE_NAME).exists()
    finally:
        run.finish()
