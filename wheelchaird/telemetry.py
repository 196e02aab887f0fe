"""Telemetry: one JSON Lines file a run (shared spec v1), flushed line by line, and its reader.

The file is what the daemon did, cycle by cycle, for whoever evaluates a run
(`/work/shared/spec/scenario-and-telemetry.md`): a `start` line (version 1,
period, map, footprint, sensors, ...), one `cycle` line a control cycle, an
`end` line when the run ends. Field names are the spec's; a record may carry
more fields, and `read_telemetry` keeps whatever it finds.

Writing:
- every line is flushed to the OS as soon as it is written, so a crash of the
  daemon loses at most the cycle in flight (`fsync=True` also survives a power
  cut, at the price of a disk sync a cycle);
- numpy arrays and scalars, tuples and paths are turned into JSON values;
- JSON has no NaN or infinity: a non-finite float is written as `null` (a
  range with no echo is `null` too, so readers treat both as "no value");
- `mode` and `result` must be words of the spec's vocabularies (`MODES`,
  `RESULTS`); anything else is a `ValueError`, not a silently odd file;
- an existing file is never overwritten: it is renamed to `FILE.1` (and
  `FILE.1` to `FILE.2`, ...; `keep_previous` of them are kept), so the record
  of the run before a crash and restart survives the restart;
- a file that would grow beyond `max_bytes` (50 MB by default; a cycle line is
  about 1 kB, some 85 MB a day at one cycle a second) is rotated the same way
  mid-run: the new FILE starts with the run's `start` line again, with
  `"part": 2, 3, ...` added, so each file reads on its own; the `end` line is
  in the last part. Disk use is at most about (keep_previous + 1) x max_bytes;
- disk trouble (full, gone) raises `OSError` from the call that hit it: the
  daemon decides (log `telemetry_failed` once and drive on without it: the
  record is not a safety function).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

VERSION = 1
MODES = frozenset({"idle", "seek", "avoid", "arrived", "manual", "stopped", "fault"})
RESULTS = frozenset({"arrived", "timeout", "collision", "fault", "stopped"})


class TelemetrySettings(BaseModel):
    """The `[telemetry]` table of the daemon's config."""

    model_config = ConfigDict(extra="forbid")

    path: str | None = Field(
        default=None, description="JSON Lines file to write; none: no telemetry"
    )
    every_n: int = Field(default=1, ge=1, description="write one cycle line every n cycles")
    fsync: bool = Field(default=False, description="fsync after every line (survives power loss)")
    keep_previous: int = Field(
        default=3, ge=0, description="older files kept as FILE.1 .. FILE.n; 0: overwrite"
    )
    max_bytes: int = Field(
        default=50_000_000, ge=0, description="rotate a file growing beyond this mid-run (bytes); 0: never"
    )


def to_json_value(value: Any) -> Any:
    """A plain JSON value for `value`: numpy to lists/numbers, non-finite floats to None."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, np.bool_):
        return int(value)
    if isinstance(value, (float, np.floating)):
        number = float(value)
        return number if math.isfinite(number) else None
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        return [to_json_value(item) for item in value.tolist()]
    if isinstance(value, Mapping):
        return {str(key): to_json_value(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json_value(item) for item in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"telemetry: cannot write a {type(value).__name__} as JSON: {value!r}")


def _default(value: Any) -> Any:
    return to_json_value(value)


_SCALARS = frozenset({str, int, float, bool, type(None)})


def _plain_keys(value: Any) -> bool:
    """Whether every mapping in `value` is a plain dict with str keys (and every sequence a plain
    list or tuple): then `json.dumps` writes it as `to_json_value` would have it written."""
    kind = type(value)
    if kind is dict:
        for key in value:
            if type(key) is not str:
                return False
        items = value.values()
    elif kind is list or kind is tuple:
        items = value
    else:
        return not isinstance(value, (Mapping, list, tuple))
    for item in items:
        kind = type(item)
        if kind in _SCALARS:
            continue
        if kind is dict or kind is list or kind is tuple:
            if not _plain_keys(item):
                return False
        elif isinstance(item, (Mapping, list, tuple)):
            return False  # a subclass: json.dumps would not ask `to_json_value` about it
    return True


def _dumps(obj: Mapping[str, Any]) -> str:
    """One JSON line. The common record (plain dicts with str keys, lists, finite floats, numpy
    values) goes straight to `json.dumps`, numpy values through `to_json_value` one by one; a
    record with a NaN or an infinity (json refuses it) or anything unusual is converted as a
    whole first. The text is the same either way (tests/wheelchaird/test_telemetry_equivalence.py)."""
    if _plain_keys(obj):
        try:
            return _ENCODE_NUMPY(obj)
        except ValueError:  # a non-finite float: written as null below
            pass
    return _ENCODE(to_json_value(obj))


# `json.dumps(obj, allow_nan=False, separators=(",", ":")[, default=_default])` without building the
# encoder again on every call (json.dumps does exactly this with any argument not its default).
_ENCODE = json.JSONEncoder(allow_nan=False, separators=(",", ":")).encode
_ENCODE_NUMPY = json.JSONEncoder(allow_nan=False, separators=(",", ":"), default=_default).encode


def _rotate(path: Path, keep_previous: int) -> None:
    if not path.exists() or keep_previous == 0:
        return
    for n in range(keep_previous - 1, 0, -1):
        older = path.with_name(f"{path.name}.{n}")
        if older.exists():
            os.replace(older, path.with_name(f"{path.name}.{n + 1}"))
    os.replace(path, path.with_name(f"{path.name}.1"))


class TelemetryWriter:
    """Writes one run: `start(header)`, `cycle(record)` each cycle, `end(...)`, `close()`."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        every_n: int = 1,
        fsync: bool = False,
        keep_previous: int = 3,
        max_bytes: int = 0,
    ) -> None:
        if every_n < 1:
            raise ValueError(f"telemetry: every_n must be >= 1, got {every_n}")
        if max_bytes < 0:
            raise ValueError(f"telemetry: max_bytes must be >= 0, got {max_bytes}")
        self.path = Path(path)
        self.every_n = every_n
        self.fsync = fsync
        self.keep_previous = keep_previous
        self.max_bytes = max_bytes
        _rotate(self.path, keep_previous)
        self._file: IO[str] | None = open(self.path, "w", encoding="utf-8")  # noqa: SIM115
        self._bytes = 0  # in the current file
        self._header: str | None = None  # the start line as written, for the next part
        self.part = 1
        self._started = False
        self._ended = False
        self._cycles_seen = 0
        self.lines_written = 0

    @classmethod
    def from_settings(cls, settings: TelemetrySettings) -> TelemetryWriter | None:
        """A writer for `settings`, or None when no telemetry path is configured."""
        if settings.path is None:
            return None
        return cls(
            settings.path,
            every_n=settings.every_n,
            fsync=settings.fsync,
            keep_previous=settings.keep_previous,
            max_bytes=settings.max_bytes,
        )

    def _write(self, obj: Mapping[str, Any]) -> None:
        if self._file is None:
            raise RuntimeError(f"telemetry {self.path}: writer is closed")
        line = _dumps(obj) + "\n"  # serialise first: a bad record writes nothing
        size = len(line) if line.isascii() else len(line.encode("utf-8"))  # (json writes ASCII: \u escapes)
        if self.max_bytes and self._header is not None and self._bytes + size > self.max_bytes:
            self._next_part()
        self._put(line, size)

    def _put(self, line: str, size: int) -> None:
        assert self._file is not None
        self._file.write(line)
        self._file.flush()
        if self.fsync:
            os.fsync(self._file.fileno())
        self._bytes += size
        self.lines_written += 1

    def _next_part(self) -> None:
        """The file is full: rotate it like an earlier run's and go on in a new one, header first."""
        assert self._file is not None and self._header is not None
        self._file.close()
        self._file = None
        _rotate(self.path, self.keep_previous)
        self._file = open(self.path, "w", encoding="utf-8")  # noqa: SIM115
        self._bytes = 0
        self.part += 1
        header = json.loads(self._header)
        header["part"] = self.part
        line = _dumps(header) + "\n"
        self._put(line, len(line.encode("utf-8")))

    def start(self, header: Mapping[str, Any]) -> None:
        """The first line: `{"type": "start", "version": 1, **header}`."""
        if self._started:
            raise RuntimeError(f"telemetry {self.path}: start() called twice")
        for key, fixed in (("type", "start"), ("version", VERSION)):
            if key in header and header[key] != fixed:
                raise ValueError(f"telemetry header: {key} must be {fixed!r}, got {header[key]!r}")
        self._write({"type": "start", "version": VERSION, **header})
        self._header = _dumps({"type": "start", "version": VERSION, **header})
        self._started = True

    def cycle(self, record: Mapping[str, Any]) -> bool:
        """One cycle line (every `every_n`-th call); returns whether it was written."""
        if not self._started or self._ended:
            raise RuntimeError(f"telemetry {self.path}: cycle() outside start() .. end()")
        mode = record.get("mode")
        if mode not in MODES:
            raise ValueError(f"telemetry cycle: mode {mode!r} is not one of {sorted(MODES)}")
        if "type" in record and record["type"] != "cycle":
            raise ValueError(f"telemetry cycle: type must be 'cycle', got {record['type']!r}")
        index = self._cycles_seen
        self._cycles_seen += 1
        if index % self.every_n:
            return False
        self._write({"type": "cycle", **record})
        return True

    def end(self, result: str, t: float, reason: str = "", **extra: Any) -> None:
        """The last line: `{"type": "end", "result": ..., "t": ..., "reason": ...}`."""
        if result not in RESULTS:
            raise ValueError(f"telemetry end: result {result!r} is not one of {sorted(RESULTS)}")
        if not self._started:
            raise RuntimeError(f"telemetry {self.path}: end() before start()")
        if self._ended:
            raise RuntimeError(f"telemetry {self.path}: end() called twice")
        if "type" in extra:
            raise ValueError("telemetry end: type is always 'end'")
        self._write({"type": "end", "result": result, "t": t, "reason": reason, **extra})
        self._ended = True

    @property
    def ended(self) -> bool:
        return self._ended

    def close(self) -> None:
        """Close the file (idempotent). A run closed without `end()` simply has no end line."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TelemetryWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


@dataclass
class TelemetryRun:
    """A telemetry file read back: the header, the cycle records, the end line (if any)."""

    path: Path
    header: dict[str, Any]
    cycles: list[dict[str, Any]] = field(default_factory=list)
    end: dict[str, Any] | None = None
    truncated: bool = False  # the last line was cut short (a crash mid-write)

    def column(self, name: str) -> np.ndarray:
        """`name` across all cycles as a float array; null (or missing) becomes NaN."""
        rows = [_nan_for_none(record.get(name)) for record in self.cycles]
        return np.asarray(rows, dtype=float)

    @property
    def modes(self) -> list[str]:
        return [record["mode"] for record in self.cycles]


def _nan_for_none(value: Any) -> Any:
    if value is None:
        return math.nan
    if isinstance(value, list):
        return [_nan_for_none(item) for item in value]
    return value


def _parse_lines(path: Path, lines: Iterable[bytes], complete_last: bool) -> TelemetryRun:
    records: list[tuple[int, dict[str, Any]]] = []
    truncated = False
    numbered = list(enumerate(lines, start=1))
    for number, text in numbered:
        if not text.strip():
            continue
        try:
            obj = json.loads(text)
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            if number == numbered[-1][0] and not complete_last:
                truncated = True  # the line in flight when the writer died
                break
            raise ValueError(f"{path}:{number}: not JSON ({err})") from err
        if not isinstance(obj, dict) or "type" not in obj:
            raise ValueError(f"{path}:{number}: expected an object with a 'type' field")
        records.append((number, obj))
    if not records:
        raise ValueError(f"{path}: empty telemetry file (no start line)")
    number, header = records[0]
    if header["type"] != "start":
        raise ValueError(f"{path}:{number}: first line must be type 'start', got {header['type']!r}")
    if header.get("version") != VERSION:
        raise ValueError(f"{path}:{number}: telemetry version {header.get('version')!r}, expected {VERSION}")
    run = TelemetryRun(path=path, header=header, truncated=truncated)
    for number, obj in records[1:]:
        if run.end is not None:
            raise ValueError(f"{path}:{number}: line after the end line")
        if obj["type"] == "cycle":
            if obj.get("mode") not in MODES:
                raise ValueError(f"{path}:{number}: unknown mode {obj.get('mode')!r}")
            run.cycles.append(obj)
        elif obj["type"] == "end":
            if obj.get("result") not in RESULTS:
                raise ValueError(f"{path}:{number}: unknown result {obj.get('result')!r}")
            run.end = obj
        elif obj["type"] == "start":
            raise ValueError(f"{path}:{number}: a second start line")
        # other types: a newer writer's extension; readers ignore what they do not know
    return run


def read_telemetry(path: str | os.PathLike[str]) -> TelemetryRun:
    """Parse a telemetry file; a last line cut short by a crash is dropped (`truncated=True`)."""
    path = Path(path)
    data = path.read_bytes()
    return _parse_lines(path, data.split(b"\n"), complete_last=data.endswith(b"\n") or not data)
