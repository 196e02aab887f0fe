"""Fixtures of the evaluation tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.evaluate.handmade import room_walls, write_map, write_scenario


@pytest.fixture
def big_room(tmp_path: Path) -> Path:
    """A 20 m x 20 m empty room's scenario (and map beside it)."""
    write_map(tmp_path / "room.toml", room_walls(-10, -10, 10, 10))
    return write_scenario(tmp_path / "room-scenario.toml", "room.toml", (-5.0, 0.0, 0.0), (5.0, 0.0))
