"""The chair file: the shipped one loads, and bad ones fail naming file and field."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from wheelchaird.chairconfig import load_chair
from wheelchaird.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
CHAIR = ROOT / "config" / "chair.toml"


def test_shipped_chair_loads() -> None:
    chair = load_chair(CHAIR)
    assert [s.name for s in chair.sensors] == ["left", "front", "right", "rear", "front-left", "front-right"]
    assert chair.drive.track_m == 0.56
    assert chair.counts_per_m == pytest.approx(4096 / (2 * math.pi * 0.15875))
    assert chair.sensor_index("front") == 1


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("track_m = 0.56", "track_m = -0.56", "drive.track_m"),
        ("half_angle = 0.26\nmax_range = 3.0\n\n[[sensors]]\nname = \"front\"", "half_angle = 2.0\nmax_range = 3.0\n\n[[sensors]]\nname = \"front\"", "sensors.0.half_angle"),
        ("accel_limit_m_s2 = 0.25", "", "limits.accel_limit_m_s2"),
        ('name = "front"', 'name = "left"', "sensors"),
    ],
)
def test_bad_chair_names_file_and_field(tmp_path: Path, old: str, new: str, field: str) -> None:
    text = CHAIR.read_text()
    assert old in text
    p = tmp_path / "chair.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as info:
        load_chair(p)
    assert str(p) in str(info.value) and field in str(info.value)


def test_missing_chair_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="file not found"):
        load_chair(tmp_path / "none.toml")
