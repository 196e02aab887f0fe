"""Whole stack: a chair told a wrong start pose finds the map contradicting it, stops, and drives on
only after it is told where it stands."""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_protocol.registers import Mode
from tests.system.harness import MAPS, config, cycles, start, with_method

METHODS = pytest.mark.parametrize("method", ["ekf", "pf"])


def _wrong_start(tmp_path: Path, dx: float) -> Path:
    # the open room (walls 2 m to the west, 6 m east, 3 m north and south); the daemon is told
    # the chair stands dx further east than it does, with the usual P0 (0.1 m SD): confidently wrong
    path = tmp_path / "wrong-start.toml"
    path.write_text(f"""
name = "wrong-start"
map = "{MAPS / 'open-room.toml'}"
start = {{ x = -1.0, y = 0.0, theta = 3.141592653589793 }}
goal = {{ x = -0.2, y = 2.0 }}
time_limit = 120.0
seed = 3
[noise]
sonar_sigma = 0.005
initial_pose_error = {{ x = {dx}, y = 0.0, theta = 0.0 }}
""")
    return path


@METHODS
def test_a_confidently_wrong_estimate_stops_the_chair_until_a_pose_is_given(tmp_path: Path, method: str) -> None:
    run = start(_wrong_start(tmp_path, 1.5), with_method(config(), method), goto=True)
    try:
        records = cycles(run, 15)
        lost = [r for r in records if r.mode == "fault"]
        assert lost, [(r.mode, r.reason) for r in records]
        assert (lost[0].reason or "").startswith("localisation lost")
        assert run.daemon.status()["localisation"] == "suspect"
        after = cycles(run, 3)
        assert all(r.cmd in (None, [0.0, 0.0]) for r in after)
        assert run.emulator.cb405.mode == Mode.STOP
        # a resume alone is refused: the estimate is still the wrong one
        refused = run.daemon.submit("resume")
        assert not refused["ok"] and "localisation lost" in refused["error"]
        # told where it stands, it resumes and arrives
        x, y, theta = run.emulator.true_pose()
        assert run.daemon.submit("pose", x=x, y=y, theta=theta)["ok"]
        assert run.daemon.submit("resume")["ok"]
        assert "arrived" in [r.mode for r in cycles(run, 60)]
        assert not run.emulator.collided
    finally:
        run.finish()


@METHODS
def test_a_small_start_error_is_corrected_not_called_lost(tmp_path: Path, method: str) -> None:
    run = start(_wrong_start(tmp_path, 0.15), with_method(config(), method), goto=True)
    try:
        modes = [r.mode for r in cycles(run, 60)]
        assert "fault" not in modes and "arrived" in modes
    finally:
        run.finish()
