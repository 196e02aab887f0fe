"""wheelchair-eval export: a real emulated run to MCAP, read back with the mcap reader, message by message."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from tests.system.harness import bench_scenario, config
from wheelchaird.emulate import run_scenario
from wheelchaird.evaluate.cli import main
from wheelchaird.telemetry import TelemetryWriter, TelemetrySettings, read_telemetry


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bench scenario driven to its goal in lock-step, recorded as the daemon records."""
    tmp = tmp_path_factory.mktemp("export")
    path = tmp / "run.jsonl"
    writer = TelemetryWriter.from_settings(TelemetrySettings(path=str(path)))
    import io

    outcome = run_scenario(config(), bench_scenario(tmp, goal_x=2.0), telemetry=writer, out=io.StringIO())
    writer.close()
    assert outcome.result == "arrived"
    return path


def _messages(path: Path) -> dict[str, list[tuple[str, int, object]]]:
    topics: dict[str, list[tuple[str, int, object]]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert channel.message_encoding == "protobuf"
            topics.setdefault(channel.topic, []).append((schema.name, message.log_time, decoded))
    return topics


def test_export_writes_every_topic_with_foxgloves_schemas(recorded: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run.mcap"
    assert main(["export", str(recorded), "-o", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    run = read_telemetry(recorded)
    topics = _messages(out)
    schemas = {topic: {m[0] for m in msgs} for topic, msgs in topics.items()}
    assert schemas["/pose"] == {"foxglove.PoseInFrame"}
    assert schemas["/odometry"] == {"foxglove.Odometry"}
    assert schemas["/tf"] == {"foxglove.FrameTransform"}
    assert schemas["/map"] == {"foxglove.SceneUpdate"} and schemas["/chair"] == {"foxglove.SceneUpdate"}
    assert schemas["/wheels"] == {"foxglove.JointStates"} and schemas["/mode"] == {"foxglove.Log"}
    names = [s["name"] for s in run.header["sensors"]]
    assert {f"/sonar/{n}" for n in names} <= set(topics)
    # one pose per cycle, at the cycle's time, equal to the recorded estimate
    cycles = [c for c in run.cycles if c.get("pose")]
    poses = topics["/pose"]
    assert len(poses) == len(cycles)
    for cycle, (_, log_time, msg) in zip(cycles, poses):
        assert log_time == round(cycle["t"] * 1e9)
        assert msg.pose.position.x == pytest.approx(cycle["pose"][0])
        assert msg.pose.position.y == pytest.approx(cycle["pose"][1])
        assert 2 * math.atan2(msg.pose.orientation.z, msg.pose.orientation.w) == pytest.approx(cycle["pose"][2])
    # the covariance: x, y, yaw of the 6x6
    last_cov = cycles[-1]["cov"]
    odo = topics["/odometry"][-1][2]
    assert odo.pose_covariance[0] == pytest.approx(last_cov[0][0])
    assert odo.pose_covariance[1] == pytest.approx(last_cov[0][1])
    assert odo.pose_covariance[5 * 6 + 5] == pytest.approx(last_cov[2][2])
    assert len(odo.pose_covariance) == 36
    # the map: every wall as a pair of points
    (map_update,) = [m[2] for m in topics["/map"]]
    walls = map_update.entities[0].lines[0]
    from wheelchaird.mapfile import load_map

    assert len(walls.points) == 2 * len(load_map(run.header["map"]).walls)
    assert map_update.entities[0].frame_id == "map"
    box = topics["/chair"][0][2].entities[0].cubes[0]
    assert box.size.x == run.header["footprint"]["length"] and box.size.y == run.header["footprint"]["width"]
    # ranges: each sensor's own, no echo as +inf
    front = names.index("front")
    scans = [m[2] for m in topics[f"/sonar/{names[front]}"]]
    for cycle, scan in zip(run.cycles, scans):
        r = cycle["ranges"][front]
        assert scan.ranges[0] == (pytest.approx(r) if r is not None else math.inf)
    # wheels: measured and commanded
    joints = topics["/wheels"][len(topics["/wheels"]) // 2][2].joints
    assert {j.name for j in joints} >= {"left_wheel", "right_wheel"}
    # the mode log: each change, then the end; the run arrived
    modes = [m[2].message for m in topics["/mode"]]
    assert modes[0].startswith("idle") or modes[0].startswith("seek")
    assert any(m.startswith("arrived") for m in modes) and modes[-1] == "run ended: arrived"
    assert len(modes) <= 1 + sum(1 for a, b in zip(run.cycles, run.cycles[1:]) if (a["mode"], a.get("reason")) != (b["mode"], b.get("reason"))) + 1


def test_export_of_a_bad_file_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps({"type": "cycle"}) + "\n")
    assert main(["export", str(bad), "-o", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("wheelchair-eval export:") and str(bad) in err and err.count("\n") == 1
