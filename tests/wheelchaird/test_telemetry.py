"""Telemetry writer and reader: the spec's JSON Lines, flushed a line at a time, read back."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wheelchaird.telemetry import (
    MODES,
    RESULTS,
    TelemetrySettings,
    TelemetryWriter,
    read_telemetry,
    to_json_value,
)

ROOT = Path(__file__).resolve().parents[2]

HEADER = {
    "period": 1.0,
    "map": "config/maps/bedroom.toml",
    "scenario": "config/scenarios/fig11.toml",
    "footprint": {"length": 1.1, "width": 0.65, "axle_to_back": 0.3},
    "sensors": [{"name": "left", "x": 0.5, "y": 0.3, "theta": 1.05}],
}


def _cycle(k: int, mode: str = "seek") -> dict:
    return {
        "k": k,
        "t": float(k),
        "mode": mode,
        "pose": np.array([k * 0.1, -5.0, math.pi]),
        "cov": np.eye(3) * 0.01,
        "odom": (k * 0.1, -5.0, math.pi),
        "ranges": [0.82, math.nan, np.float64(2.1)],
        "wheel": [np.float32(0.25), 0.25],
        "cmd": [0.25, 0.25],
        "goal": [2.0, 0.0],
        "compute_ms": 0.21,
        "latency_ms": 41.3,
    }


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_a_run_is_a_start_line_cycle_lines_and_an_end_line(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    with TelemetryWriter(path) as writer:
        writer.start(HEADER)
        for k in range(3):
            writer.cycle(_cycle(k))
        writer.end("arrived", 3.0, "within 0.25 m of the goal")
    lines = _lines(path)
    assert [line["type"] for line in lines] == ["start", "cycle", "cycle", "cycle", "end"]
    assert lines[0]["version"] == 1
    assert lines[0]["footprint"] == HEADER["footprint"]
    assert lines[0]["sensors"] == HEADER["sensors"]
    assert [line["k"] for line in lines[1:4]] == [0, 1, 2]
    assert lines[2]["pose"] == pytest.approx([0.1, -5.0, math.pi])
    assert lines[2]["cov"] == [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]]
    assert lines[-1] == {"type": "end", "result": "arrived", "t": 3.0, "reason": "within 0.25 m of the goal"}


def test_non_finite_numbers_become_null_and_numpy_becomes_plain_json(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    with TelemetryWriter(path) as writer:
        writer.start(HEADER)
        record = _cycle(0)
        record["pose"] = np.array([1.0, np.inf, -np.inf])
        writer.cycle(record)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    cycle = _lines(path)[1]
    assert cycle["ranges"] == [0.82, None, 2.1]
    assert cycle["pose"] == [1.0, None, None]
    assert cycle["wheel"] == [0.25, 0.25]
    assert to_json_value({"n": np.int64(3), "b": np.bool_(True), "p": Path("/a")}) == {"n": 3, "b": True, "p": "/a"}


def test_unwritable_values_raise_and_write_nothing(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    with TelemetryWriter(path) as writer:
        writer.start(HEADER)
        record = _cycle(0)
        record["oops"] = object()
        with pytest.raises(TypeError, match="object"):
            writer.cycle(record)
        writer.cycle(_cycle(1))
    assert [line.get("k") for line in _lines(path)] == [None, 1]


@pytest.mark.parametrize("mode", ["driving", "SEEK", None])
def test_unknown_mode_is_refused(tmp_path: Path, mode: str | None) -> None:
    with TelemetryWriter(tmp_path / "run.jsonl") as writer:
        writer.start(HEADER)
        with pytest.raises(ValueError, match="mode"):
            writer.cycle(_cycle(0, mode=mode))  # type: ignore[arg-type]


def test_every_mode_and_result_of_the_spec_is_accepted(tmp_path: Path) -> None:
    assert MODES == {"idle", "seek", "avoid", "arrived", "manual", "stopped", "fault"}
    assert RESULTS == {"arrived", "timeout", "collision", "fault", "stopped"}
    for result in sorted(RESULTS):
        path = tmp_path / f"{result}.jsonl"
        with TelemetryWriter(path) as writer:
            writer.start(HEADER)
            for k, mode in enumerate(sorted(MODES)):
                writer.cycle(_cycle(k, mode))
            writer.end(result, 7.0, "")
        run = read_telemetry(path)
        assert run.modes == sorted(MODES)
        assert run.end is not None and run.end["result"] == result


def test_unknown_result_is_refused(tmp_path: Path) -> None:
    with TelemetryWriter(tmp_path / "run.jsonl") as writer:
        writer.start(HEADER)
        with pytest.raises(ValueError, match="result"):
            writer.end("crashed", 1.0, "")
        writer.end("fault", 1.0, "pic silent")  # the refused call did not end the run


def test_order_of_calls_is_enforced(tmp_path: Path) -> None:
    with TelemetryWriter(tmp_path / "run.jsonl") as writer:
        with pytest.raises(RuntimeError):
            writer.cycle(_cycle(0))
        with pytest.raises(RuntimeError):
            writer.end("stopped", 0.0, "")
        writer.start(HEADER)
        with pytest.raises(RuntimeError):
            writer.start(HEADER)
        writer.end("stopped", 0.0, "SIGTERM")
        with pytest.raises(RuntimeError):
            writer.cycle(_cycle(1))
    writer.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        writer._write({"type": "x"})


def test_header_cannot_change_type_or_version(tmp_path: Path) -> None:
    with TelemetryWriter(tmp_path / "run.jsonl") as writer:
        with pytest.raises(ValueError, match="version"):
            writer.start({**HEADER, "version": 2})


def test_every_line_is_on_disk_as_soon_as_it_is_written(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    writer = TelemetryWriter(path)
    writer.start(HEADER)
    for k in range(5):
        writer.cycle(_cycle(k))
        run = read_telemetry(path)  # another reader, file still open
        assert len(run.cycles) == k + 1
        assert not run.truncated
    writer.close()


def test_a_killed_writer_loses_at_most_the_cycle_in_flight(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    script = f"""
import os, signal, sys
sys.path.insert(0, {str(ROOT)!r})
from wheelchaird.telemetry import TelemetryWriter
w = TelemetryWriter({str(path)!r})
w.start({{"period": 1.0}})
for k in range(20):
    w.cycle({{"k": k, "t": float(k), "mode": "seek"}})
w._file.write('{{"type": "cycle", "k": 20, "t": 2')   # the cycle in flight, half written
w._file.flush()
os.kill(os.getpid(), signal.SIGKILL)
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL
    run = read_telemetry(path)
    assert run.truncated
    assert [record["k"] for record in run.cycles] == list(range(20))
    assert run.end is None


def test_every_n_writes_one_cycle_in_n(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    with TelemetryWriter(path, every_n=3) as writer:
        writer.start(HEADER)
        written = [writer.cycle(_cycle(k)) for k in range(7)]
        writer.end("stopped", 7.0, "")
    assert written == [True, False, False, True, False, False, True]
    assert [record["k"] for record in read_telemetry(path).cycles] == [0, 3, 6]


def test_an_existing_file_is_kept_not_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    for run_number in range(4):
        with TelemetryWriter(path, keep_previous=2) as writer:
            writer.start({**HEADER, "run": run_number})
    assert read_telemetry(path).header["run"] == 3
    assert read_telemetry(tmp_path / "run.jsonl.1").header["run"] == 2
    assert read_telemetry(tmp_path / "run.jsonl.2").header["run"] == 1
    assert not (tmp_path / "run.jsonl.3").exists()
    with TelemetryWriter(path, keep_previous=0) as writer:
        writer.start({**HEADER, "run": 4})
    assert read_telemetry(tmp_path / "run.jsonl.1").header["run"] == 2


def test_from_settings(tmp_path: Path) -> None:
    assert TelemetryWriter.from_settings(TelemetrySettings()) is None
    settings = TelemetrySettings.model_validate({"path": str(tmp_path / "t.jsonl"), "every_n": 2})
    writer = TelemetryWriter.from_settings(settings)
    assert writer is not None and writer.every_n == 2
    writer.close()
    with pytest.raises(ValueError, match="every_n"):
        TelemetrySettings.model_validate({"every_n": 0})
    with pytest.raises(ValueError, match="pth"):
        TelemetrySettings.model_validate({"pth": "x"})


def test_reader_columns_turn_null_into_nan(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    with TelemetryWriter(path) as writer:
        writer.start(HEADER)
        for k in range(4):
            writer.cycle(_cycle(k))
    run = read_telemetry(path)
    poses = run.column("pose")
    assert poses.shape == (4, 3)
    assert poses[:, 0] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    ranges = run.column("ranges")
    assert np.isnan(ranges[:, 1]).all() and ranges[:, 0] == pytest.approx([0.82] * 4)


def test_reader_keeps_unknown_fields_and_ignores_unknown_line_types(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    path.write_text(
        '{"type":"start","version":1,"period":1.0,"future":1}\n'
        '{"type":"cycle","k":0,"t":0.0,"mode":"idle","extra":[1,2]}\n'
        '{"type":"annotation","text":"door"}\n'
        '{"type":"end","result":"stopped","t":1.0,"reason":"SIGTERM"}\n'
    )
    run = read_telemetry(path)
    assert run.header["future"] == 1
    assert run.cycles[0]["extra"] == [1, 2]
    assert run.end == {"type": "end", "result": "stopped", "t": 1.0, "reason": "SIGTERM"}


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("", "empty"),
        ('{"type":"cycle","k":0,"t":0,"mode":"idle"}\n', "first line"),
        ('{"type":"start","version":2}\n', "version"),
        ('{"type":"start","version":1}\nnot json\n{"type":"end","result":"stopped","t":0}\n', ":2: not JSON"),
        ('{"type":"start","version":1}\n{"type":"cycle","mode":"flying"}\n', ":2: unknown mode"),
        ('{"type":"start","version":1}\n{"type":"end","result":"won","t":0}\n', ":2: unknown result"),
        ('{"type":"start","version":1}\n[1, 2]\n', ":2: expected an object"),
        ('{"type":"start","version":1}\n{"type":"start","version":1}\n', "second start"),
        ('{"type":"start","version":1}\n{"type":"end","result":"stopped","t":0}\n'
         '{"type":"cycle","k":1,"t":1,"mode":"idle"}\n', "after the end"),
    ],
)
def test_reader_names_the_file_and_line_of_a_bad_file(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "bad.jsonl"
    path.write_text(text)
    with pytest.raises(ValueError, match=problem) as err:
        read_telemetry(path)
    assert str(path) in str(err.value)


def test_a_complete_last_line_without_newline_is_not_truncation(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    path.write_text('{"type":"start","version":1}\n{"type":"cycle","k":0,"t":0,"mode":"idle"}')
    run = read_telemetry(path)
    assert len(run.cycles) == 1 and not run.truncated


def test_a_line_cut_inside_a_multibyte_character_is_truncation(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    path.write_bytes(b'{"type":"start","version":1}\n{"type":"cycle","mode":"idle","note":"\xc3')
    run = read_telemetry(path)
    assert run.truncated and run.cycles == []
    assert os.path.getsize(path) > 0


def test_end_may_carry_more_fields_but_not_another_type(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    with TelemetryWriter(path) as writer:
        writer.start(HEADER)
        with pytest.raises(ValueError, match="type"):
            writer.end("arrived", 1.0, "", type="cycle")
        writer.end("arrived", 1.0, "", distance_m=0.12)
    assert read_telemetry(path).end == {"type": "end", "result": "arrived", "t": 1.0, "reason": "", "distance_m": 0.12}


def test_a_file_rotates_by_size_mid_run_and_each_part_reads_on_its_own(tmp_path: Path) -> None:
    """Issue 12 item 10: a chair on all day wrote tens of MB a day into one file, rotated only at start."""
    path = tmp_path / "telemetry.jsonl"
    with TelemetryWriter(path, keep_previous=2, max_bytes=4000) as writer:
        writer.start(HEADER)
        for k in range(40):  # about 340 B a line: 13 600 B, four parts
            writer.cycle(_cycle(k))
        writer.end("arrived", 40.0)
    assert writer.part == 4
    sizes = [p.stat().st_size for p in (path, path.with_name("telemetry.jsonl.1"), path.with_name("telemetry.jsonl.2"))]
    assert all(size <= 4000 for size in sizes), sizes
    assert not path.with_name("telemetry.jsonl.3").exists()  # keep_previous bounds the disk
    last, before = read_telemetry(path), read_telemetry(path.with_name("telemetry.jsonl.1"))
    assert last.header["part"] == 4 and before.header["part"] == 3
    assert last.header["footprint"] == HEADER["footprint"]
    assert last.end is not None and last.end["result"] == "arrived" and before.end is None
    assert before.cycles[-1]["k"] + 1 == last.cycles[0]["k"]  # no cycle lost between parts
    assert last.cycles[-1]["k"] == 39


def test_the_default_rotates_at_50_mb() -> None:
    assert TelemetrySettings().max_bytes == 50_000_000
    with pytest.raises(ValueError, match="max_bytes"):
        TelemetrySettings.model_validate({"max_bytes": -1})
