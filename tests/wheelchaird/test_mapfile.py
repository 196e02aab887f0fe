"""The daemon's map loader: segments, free-space queries, errors naming the file and field."""

from __future__ import annotations

from pathlib import Path

import pytest

from wheelchaird.errors import ConfigError
from wheelchaird.mapfile import load_map

ROOM = """
name = "room"
walls = [
  [[0.0, 0.0], [6.0, 0.0]],
  [[6.0, 0.0], [6.0, 4.0]],
  [[6.0, 4.0], [0.0, 4.0]],
  [[0.0, 4.0], [0.0, 0.0]],
]
future_field = "ignored"
[[polygons]]
name = "bed"
points = [[4.0, 1.0], [5.5, 1.0], [5.5, 3.0], [4.0, 3.0]]
"""


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "map.toml"
    p.write_text(text)
    return p


def test_segments_are_walls_then_polygon_edges(tmp_path: Path) -> None:
    m = load_map(_write(tmp_path, ROOM))
    seg = m.segments()
    assert seg.shape == (8, 4)
    assert seg[0].tolist() == [0.0, 0.0, 6.0, 0.0]
    assert seg[-1].tolist() == [4.0, 3.0, 4.0, 1.0]  # the polygon is closed


def test_contains_free(tmp_path: Path) -> None:
    m = load_map(_write(tmp_path, ROOM))
    assert m.contains_free(2.0, 2.0, 0.4)
    assert not m.contains_free(5.0, 2.0, 0.0)  # inside the bed
    assert not m.contains_free(3.8, 2.0, 0.4)  # too close to the bed
    assert not m.contains_free(0.2, 2.0, 0.4)  # too close to a wall
    assert not m.contains_free(-1.0, 2.0, 0.0)  # outside the map
    assert not m.contains_free(float("nan"), 2.0, 0.0)


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("[[0.0, 0.0], [6.0, 0.0]]", "[[0.0, 0.0], [0.0, 0.0]]", "walls"),
        ("[[0.0, 0.0], [6.0, 0.0]]", "[[0.0, 0.0]]", "walls.0"),
        ("[5.5, 3.0], [4.0, 3.0]]", "]", "polygons.0.points"),
        ('name = "bed"', "name = 3", "polygons.0.name"),
    ],
)
def test_bad_maps_name_file_and_field(tmp_path: Path, old: str, new: str, field: str) -> None:
    p = _write(tmp_path, ROOM.replace(old, new, 1))
    with pytest.raises(ConfigError) as info:
        load_map(p)
    assert str(p) in str(info.value) and field in str(info.value)
