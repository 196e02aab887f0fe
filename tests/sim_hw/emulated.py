"""Shared helpers of the emulator, link and board tests: a room, an emulator on it, registered under a unique name."""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sim_hw.emulator import Emulator
from sim_hw.mapfile import MapSpec
from sim_hw.scenario import NoiseSpec, load_chair
from sim_hw.world import World

ROOT = Path(__file__).resolve().parents[2]
CHAIR_PATH = ROOT / "config" / "chair.toml"

_names = itertools.count()

# A 10 m x 10 m room around the origin.
ROOM_WALLS = (
    ((-5.0, -5.0), (5.0, -5.0)),
    ((5.0, -5.0), (5.0, 5.0)),
    ((5.0, 5.0), (-5.0, 5.0)),
    ((-5.0, 5.0), (-5.0, -5.0)),
)


def room_world(start: tuple[float, float, float] = (0.0, 0.0, 0.0), walls: Any = ROOM_WALLS, seed: int = 0) -> World:
    chair = load_chair(CHAIR_PATH)
    return World(MapSpec(name="room", walls=walls), chair, NoiseSpec(sonar_sigma=0.0), (), start, seed)


@contextmanager
def running_emulator(world: World | None = None, **kwargs: Any) -> Iterator[tuple[Emulator, str]]:
    """An emulator registered under a fresh name; yields (emulator, name) and unregisters at the end."""
    world = world or room_world()
    kwargs.setdefault("sensor_count", world.sensor_count)
    emulator = Emulator(world, **kwargs)
    name = f"test-{next(_names)}"
    emulator.register(name)
    try:
        yield emulator, name
    finally:
        emulator.close()


def url(board: str, name: str) -> str:
    return f"sim://{board}?emulator={name}"


def write_scenario(directory: Path, events: str = "", *, start: str = "{ x = 0.0, y = 0.0, theta = 0.0 }",
                   seed: int = 1, extra: str = "") -> Path:
    """A scenario file (and its map: the 10 m room) in `directory`; `events` is TOML of [[events]] tables."""
    (directory / "room.toml").write_text(
        'name = "room"\nwalls = [\n'
        + "".join(f"  [[{a[0]}, {a[1]}], [{b[0]}, {b[1]}]],\n" for a, b in ROOM_WALLS)
        + "]\n"
    )
    path = directory / "scenario.toml"
    path.write_text(
        f'name = "test"\nmap = "room.toml"\nstart = {start}\ngoal = {{ x = 2.0, y = 0.0 }}\n'
        f"time_limit = 60.0\nseed = {seed}\n{extra}\n[noise]\nsonar_sigma = 0.0\n\n{events}"
    )
    return path
