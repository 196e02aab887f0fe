"""The localiser's watch on its own consistency: an estimate the map keeps contradicting is suspect."""

from __future__ import annotations

from pathlib import Path

from wheelchaird.config import load_config
from wheelchaird.localiser import MIN_ROWS, WINDOW, Localiser
from wheelchaird.mapfile import MapModel

ROOT = Path(__file__).resolve().parents[2]
ROOM = MapModel(walls=[((0.0, 0.0), (6.0, 0.0)), ((6.0, 0.0), (6.0, 4.0)), ((6.0, 4.0), (0.0, 4.0)), ((0.0, 4.0), (0.0, 0.0))])


def _localiser() -> Localiser:
    config = load_config(ROOT / "config" / "wheelchaird.toml")
    from wheelchaird.chairconfig import load_chair

    return Localiser(config, load_chair(config.chair), ROOM)


def test_an_estimate_the_sonars_agree_with_is_not_suspect() -> None:
    loc = _localiser()
    loc.reset((3.0, 2.0, 0.0))
    # the front sensor (0.8 m ahead of the axle) sees the east wall where the map has it
    n = len(loc.ekf._mounts)
    for _ in range(WINDOW):
        loc.update([None, 2.2] + [None] * (n - 2))
    assert not loc.suspect


def test_an_estimate_the_map_keeps_contradicting_is_suspect_and_a_new_pose_clears_it() -> None:
    loc = _localiser()
    loc.reset((3.0, 2.0, 0.0))
    n = len(loc.ekf._mounts)
    # the chair is really 1.2 m further east than it believes: the wall reads 1.0 m, not 2.2 m
    for k in range(WINDOW):
        rep = loc.update([None, 1.0, None, 1.0] + [None] * (n - 4))
        assert "used" not in rep.outcomes  # every row fails the gate
        if 2 * (k + 1) < MIN_ROWS:
            assert not loc.suspect  # too few rows yet to judge
    assert loc.suspect
    loc.reset((4.2, 2.0, 0.0))
    assert not loc.suspect
