"""The emulator's reader of map files (walls and known furniture), and the one error its loaders raise.

Format: ../shared/spec/scenario-and-telemetry.md, "Map". Fields this reader
does not know are ignored (the spec lets files carry more), but one that is a
near miss of a field the file left out (`sed = 101` where `seed` is missing,
`goal_tolerence` for `goal_tolerance`) is a misspelling and an error naming it. Everything is
validated before anything is returned: a bad file raises `ScenarioError`
naming the file, the field (dotted path, e.g. ``polygons[1].points``) and
what was wrong, and nothing half-loaded escapes.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError

Xy = tuple[float, float]


class ScenarioError(ValueError):
    """A chair, map or scenario file that cannot be used: names the file, the field and the problem."""

    def __init__(self, path: Path | str, field: str, problem: str) -> None:
        self.path = str(path)
        self.field = field
        self.problem = problem
        where = f"{self.path}: {field}" if field else self.path
        super().__init__(f"{where}: {problem}")


class FileModel(BaseModel):
    """Base of every file model: immutable, unknown fields ignored, no NaN or infinity anywhere."""

    model_config = ConfigDict(extra="ignore", frozen=True, allow_inf_nan=False)


class MapPolygon(FileModel):
    """A known piece of furniture: a closed polygon whose edges act as walls."""

    name: str
    points: tuple[Xy, ...]


class MapSpec(FileModel):
    """What the building is: straight walls and known polygons, in world metres."""

    name: str
    walls: tuple[tuple[Xy, Xy], ...] = ()
    polygons: tuple[MapPolygon, ...] = Field(default=())


def dotted(loc: tuple[int | str, ...], tags: frozenset[str] = frozenset()) -> str:
    """A pydantic error location as the field path a reader types: ``events[2].duration``.

    `tags` are the names of tagged-union members, which pydantic puts in the
    location (``events.2.joystick.duration``) but the file does not have.
    """
    out = ""
    for i, part in enumerate(loc):
        if part in tags and i > 0 and isinstance(loc[i - 1], int):
            continue
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out


def read_toml(path: Path) -> dict[str, Any]:
    """The parsed TOML document at `path`, or ScenarioError if it is missing or not TOML."""
    try:
        with path.open("rb") as handle:
            return tomllib.load(handle)
    except FileNotFoundError:
        raise ScenarioError(path, "", "no such file") from None
    except OSError as err:
        raise ScenarioError(path, "", f"cannot be read ({err.strerror})") from None
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(path, "", f"not valid TOML: {err}") from None
    except UnicodeDecodeError as err:  # tomllib decodes the whole file before parsing it
        raise ScenarioError(path, "", f"not valid UTF-8 (TOML must be): byte {err.start}: {err.reason}") from None
    except RecursionError:
        raise ScenarioError(path, "", "not valid TOML: nested too deeply") from None


M = TypeVar("M", bound=BaseModel)


def misspelt_field(model: type[BaseModel], data: Any, prefix: str = "") -> tuple[str, str] | None:
    """(the unknown key, the field it misspells) for the first key of `data` (and of its tables,
    recursively) that is not a field of `model` but close to one the data leaves out, or None."""
    if not isinstance(data, dict):
        return None
    fields = model.model_fields
    for key, value in data.items():
        if not isinstance(key, str):
            continue
        if key in fields:
            sub = fields[key].annotation
            if isinstance(sub, type) and issubclass(sub, BaseModel):
                found = misspelt_field(sub, value, f"{prefix}{key}.")
                if found is not None:
                    return found
            continue
        missing = [name for name in fields if name not in data]
        close = difflib.get_close_matches(key, missing, n=1, cutoff=0.75)
        if close:
            return prefix + key, prefix + close[0]
    return None


def _shown(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def validate_file(model: type[M], data: dict[str, Any], path: Path, tags: frozenset[str] = frozenset()) -> M:
    """`data` validated as `model`; a misspelt field or the first pydantic complaint becomes one ScenarioError."""
    typo = misspelt_field(model, data)
    if typo is not None:
        raise ScenarioError(path, typo[0], f"unknown field (did you mean {typo[1].rsplit('.', 1)[-1]!r}?)")
    try:
        return model.model_validate(data)
    except ValidationError as err:
        problems = err.errors(include_url=False)
        first = problems[0]
        more = f" (and {len(problems) - 1} more problem(s))" if len(problems) > 1 else ""
        field = dotted(tuple(first["loc"]), tags)
        got = "" if first["type"] == "missing" else f" (got {_shown(first.get('input'))})"
        raise ScenarioError(path, field, f"{first['msg'].lower()}{got}{more}") from None


def polygon_problem(points: tuple[Xy, ...] | list[Xy]) -> str | None:
    """Why these points are not a usable polygon (fewer than 3, zero area), or None."""
    if len(points) < 3:
        return f"a polygon needs at least 3 points, got {len(points)}"
    area2 = 0.0
    for (x1, y1), (x2, y2) in zip(points, list(points[1:]) + [points[0]], strict=True):
        area2 += x1 * y2 - x2 * y1
    if abs(area2) < 1e-9:
        return "the polygon has zero area (its points are collinear or repeated)"
    return None


def check_map(spec: MapSpec, path: Path) -> None:
    """The sense checks a schema cannot express: walls of some length, real polygons."""
    for i, (a, b) in enumerate(spec.walls):
        if math.dist(a, b) < 1e-6:
            raise ScenarioError(path, f"walls[{i}]", "a wall's two ends are the same point")
    for i, polygon in enumerate(spec.polygons):
        problem = polygon_problem(polygon.points)
        if problem:
            raise ScenarioError(path, f"polygons[{i}].points", problem)
    if not spec.walls and not spec.polygons:
        raise ScenarioError(path, "walls", "the map has no walls and no polygons")


def load_map(path: Path | str) -> MapSpec:
    """The validated map at `path`; ScenarioError on any problem."""
    path = Path(path)
    spec = validate_file(MapSpec, read_toml(path), path)
    check_map(spec, path)
    return spec
