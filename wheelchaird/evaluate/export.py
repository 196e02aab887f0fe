"""`wheelchair-eval export RUN.jsonl -o RUN.mcap`: a recorded run as MCAP with Foxglove's well-known schemas.

So a run opens in Foxglove (and other MCAP viewers) with nothing to install.
Topics (protobuf, `foxglove.*` schemas; times are the run's `t`):

    /map          SceneUpdate   walls and known polygons (frame `map`), once
    /chair        SceneUpdate   the footprint as a box (frame `base_link`), once
    /tf           FrameTransform  map -> base_link at the estimate, each cycle
    /pose         PoseInFrame   the estimate (EKF or particle filter)
    /odometry     Odometry      the estimate with its covariance (x, y, yaw of the 6x6)
    /odom         PoseInFrame   encoder dead reckoning alone
    /truth        PoseInFrame   the emulator's true pose (emulated runs)
    /goal         PoseInFrame   the goal, when it changes
    /sonar/NAME   LaserScan     each ranger's range, from its mount (frame `base_link`)
    /wheels       JointStates   measured wheel speeds (velocity, m/s) and commanded (`*_cmd`)
    /mode         Log           the mode and its reason, whenever either changes

Needs the `export` extra (mcap, mcap-protobuf-support, foxglove-schemas-protobuf).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from wheelchaird.telemetry import read_telemetry

MAP_FRAME = "map"
BODY_FRAME = "base_link"
_WARN_MODES = {"stopped": "WARNING", "fault": "ERROR"}


class ExportUnavailable(RuntimeError):
    """The export extra is not installed."""


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


def _yaw(msg: Any, theta: float) -> None:
    msg.x, msg.y, msg.z, msg.w = 0.0, 0.0, math.sin(theta / 2.0), math.cos(theta / 2.0)


def _finite(values: Any) -> bool:
    return values is not None and all(v is not None and math.isfinite(v) for v in values)


def export_mcap(
    telemetry: str | os.PathLike[str], output: str | os.PathLike[str], map_path: str | os.PathLike[str] | None = None
) -> dict[str, int]:
    """Write the run as MCAP; returns the message count per topic. The map: `map_path`, else the header's."""
    try:
        from foxglove_schemas_protobuf.Color_pb2 import Color
        from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
        from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
        from foxglove_schemas_protobuf.JointState_pb2 import JointState
        from foxglove_schemas_protobuf.JointStates_pb2 import JointStates
        from foxglove_schemas_protobuf.LaserScan_pb2 import LaserScan
        from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
        from foxglove_schemas_protobuf.Log_pb2 import Log
        from foxglove_schemas_protobuf.Odometry_pb2 import Odometry
        from foxglove_schemas_protobuf.Point3_pb2 import Point3
        from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
        from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
        from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
        from mcap_protobuf.writer import Writer
    except ImportError as err:
        raise ExportUnavailable(
            f"the export extra is missing ({err.name}): pip install 'wheelchaird[export]'"
        ) from None
    from wheelchaird.mapfile import load_map

    run = read_telemetry(telemetry)
    header = run.header
    counts: dict[str, int] = {}
    t0 = float(run.cycles[0]["t"]) if run.cycles else 0.0
    where = map_path if map_path is not None else header.get("map")
    building = load_map(where) if where and Path(where).is_file() else None
    if where and building is None:
        raise FileNotFoundError(f"{where}: the run's map is not there (give --map)")

    def pose_in_frame(t: float, pose: list[float], frame: str = MAP_FRAME) -> PoseInFrame:
        msg = PoseInFrame(frame_id=frame)
        msg.timestamp.FromNanoseconds(_ns(t))
        msg.pose.position.x, msg.pose.position.y = float(pose[0]), float(pose[1])
        _yaw(msg.pose.orientation, float(pose[2]) if len(pose) > 2 else 0.0)
        return msg

    with open(output, "wb") as stream:
        writer = Writer(stream)

        def put(topic: str, message: Any, t: float) -> None:
            writer.write_message(topic, message, log_time=_ns(t), publish_time=_ns(t))
            counts[topic] = counts.get(topic, 0) + 1

        if building is not None:
            scene = SceneUpdate()
            entity = SceneEntity(frame_id=MAP_FRAME, id="map", frame_locked=True)
            entity.timestamp.FromNanoseconds(_ns(t0))
            walls = LinePrimitive(type=LinePrimitive.LINE_LIST, thickness=0.05, color=Color(r=0.1, g=0.1, b=0.1, a=1.0))
            walls.pose.orientation.w = 1.0
            for (ax, ay), (bx, by) in building.walls:
                walls.points.extend([Point3(x=ax, y=ay), Point3(x=bx, y=by)])
            entity.lines.append(walls)
            for polygon in building.polygons:
                loop = LinePrimitive(type=LinePrimitive.LINE_LOOP, thickness=0.03, color=Color(r=0.45, g=0.4, b=0.3, a=1.0))
                loop.pose.orientation.w = 1.0
                loop.points.extend(Point3(x=x, y=y) for x, y in polygon.points)
                entity.lines.append(loop)
            scene.entities.append(entity)
            put("/map", scene, t0)
        fp = header.get("footprint")
        if fp:
            scene = SceneUpdate()
            entity = SceneEntity(frame_id=BODY_FRAME, id="chair", frame_locked=True)
            entity.timestamp.FromNanoseconds(_ns(t0))
            box = CubePrimitive(color=Color(r=0.3, g=0.55, b=0.85, a=0.6))
            box.pose.position.x = fp["length"] / 2.0 - fp["axle_to_back"]
            box.pose.position.z = 0.3
            box.pose.orientation.w = 1.0
            box.size.x, box.size.y, box.size.z = fp["length"], fp["width"], 0.6
            entity.cubes.append(box)
            scene.entities.append(entity)
            put("/chair", scene, t0)
        sensors = header.get("sensors") or []
        last_mode: tuple[str, str | None] | None = None
        last_goal: list[float] | None = None
        for cycle in run.cycles:
            t = float(cycle["t"])
            pose = cycle.get("pose")
            if _finite(pose):
                put("/pose", pose_in_frame(t, pose), t)
                tf = FrameTransform(parent_frame_id=MAP_FRAME, child_frame_id=BODY_FRAME)
                tf.timestamp.FromNanoseconds(_ns(t))
                tf.translation.x, tf.translation.y = float(pose[0]), float(pose[1])
                _yaw(tf.rotation, float(pose[2]))
                put("/tf", tf, t)
                cov = cycle.get("cov")
                odo = Odometry(frame_id=MAP_FRAME, body_frame_id=BODY_FRAME)
                odo.timestamp.FromNanoseconds(_ns(t))
                odo.pose.CopyFrom(pose_in_frame(t, pose).pose)
                full = [0.0] * 36  # row-major 6x6 over (x, y, z, roll, pitch, yaw)
                if cov is not None:
                    index = (0, 1, 5)
                    for i in range(3):
                        for j in range(3):
                            value = cov[i][j]
                            full[index[i] * 6 + index[j]] = float(value) if value is not None else math.nan
                odo.pose_covariance.extend(full)
                odo.velocity_covariance.extend([0.0] * 36)
                put("/odometry", odo, t)
            for topic, key in (("/odom", "odom"), ("/truth", "truth")):
                if _finite(cycle.get(key)):
                    put(topic, pose_in_frame(t, cycle[key]), t)
            goal = cycle.get("goal")
            if goal != last_goal and _finite(goal):
                put("/goal", pose_in_frame(t, [goal[0], goal[1], 0.0]), t)
            last_goal = goal
            for mount, r in zip(sensors, cycle.get("ranges") or []):
                scan = LaserScan(frame_id=BODY_FRAME, start_angle=0.0, end_angle=0.0)
                scan.timestamp.FromNanoseconds(_ns(t))
                scan.pose.position.x, scan.pose.position.y = float(mount["x"]), float(mount["y"])
                _yaw(scan.pose.orientation, float(mount["theta"]))
                scan.ranges.append(float(r) if r is not None else math.inf)  # no echo: out of range
                put(f"/sonar/{mount['name']}", scan, t)
            joints = JointStates()
            joints.timestamp.FromNanoseconds(_ns(t))
            for prefix, key in (("", "wheel"), ("_cmd", "cmd")):
                values = cycle.get(key)
                if _finite(values):
                    joints.joints.extend([JointState(name=f"left_wheel{prefix}", velocity=float(values[0])),
                                          JointState(name=f"right_wheel{prefix}", velocity=float(values[1]))])
            if joints.joints:
                put("/wheels", joints, t)
            mode = (cycle["mode"], cycle.get("reason"))
            if mode != last_mode:
                log = Log(level=getattr(Log, _WARN_MODES.get(mode[0], "INFO")), name="wheelchaird",
                          message=mode[0] + (f": {mode[1]}" if mode[1] else ""))
                log.timestamp.FromNanoseconds(_ns(t))
                put("/mode", log, t)
                last_mode = mode
        if run.end is not None:
            t_end = float(run.end.get("t", t0))
            log = Log(level=Log.INFO if run.end.get("result") == "arrived" else Log.WARNING, name="wheelchaird",
                      message=f"run ended: {run.end.get('result')}" + (f" ({run.end['reason']})" if run.end.get("reason") else ""))
            log.timestamp.FromNanoseconds(_ns(t_end))
            put("/mode", log, t_end)
        writer.finish()
    return counts
